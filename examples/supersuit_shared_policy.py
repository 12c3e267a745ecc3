"""PettingZoo -> SuperSuit -> Stable-Baselines3: one PPO policy shared by every agent of the scene.

    python examples/supersuit_shared_policy.py                 # 10,000 agent-steps
    python examples/supersuit_shared_policy.py --quick          # a smoke run: 64 agent-steps

``parallel_env(flat=True, actions="options")`` gives every agent a Box observation (the paper's
observation keys flattened, ``decision/layout.py``) and the compact action, one option per peer
slot. SuperSuit's ``flatten_v0`` / ``dtype_v0`` / ``normalize_obs_v0`` take the flat env as it is;
``pettingzoo_env_to_vec_env_v1`` makes each agent one sub-env of a vector env and
``concat_vec_envs_v1`` hands it to SB3, so the one policy acts for all agents (parameter sharing).
"""

from __future__ import annotations

import argparse

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import hydracollab_env as hc
from hydracollab_env.evaluation import replay_overrides

TINY = (6, 2)  # --quick: episodes of 6 frames, banks of 2 episodes (replay_overrides)


def shared_vec_env(n_scenes: int = 1, **overrides):
    """`n_scenes` copies of the v2xr scene, every agent of each one sub-env of an SB3 vector env."""
    env = hc.parallel_env("v2xr", flat=True, actions="options", **overrides)
    env = ss.dtype_v0(env, np.float32)
    env = ss.normalize_obs_v0(env, env_min=0.0, env_max=1.0)  # already in [0, 1]: shown, not needed
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, n_scenes, num_cpus=0, base_class="stable_baselines3")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help=("agent-steps of PPO, 5 agents a scene-frame (default 10,000; --quick 64)"),
    )
    ap.add_argument("--seed", type=int, default=0, help="PPO's seed")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=("a smoke run (under a minute): tiny scene banks (2 episodes of 6 frames), 64 agent-steps"),
    )
    args = ap.parse_args()
    args.steps = args.steps or (64 if args.quick else 10_000)
    vec = shared_vec_env(**replay_overrides("train", *(TINY if args.quick else ())))
    n_steps = max(64, min(2048, args.steps) // vec.num_envs)
    # SuperSuit 3.11's ConcatVecEnv has no seed(), which PPO(seed=) and vec.reset(seed=) call: seed
    # torch and numpy here, and the scenes through the ConcatVecEnv's own reset
    set_random_seed(args.seed)
    vec.venv.reset(seed=args.seed)
    model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=64, verbose=0)
    model.learn(total_timesteps=args.steps)
    obs = vec.reset()
    rewards = []
    for _ in range(20):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, _, _ = vec.step(action)
        rewards.append(reward)
    print(f"{vec.num_envs} agents, one shared policy: mean reward {np.mean(rewards):.4f} over 20 frames")
    vec.close()


if __name__ == "__main__":
    main()
