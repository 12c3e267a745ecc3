"""Stable-Baselines3 DQN on one ego of the v2xr scene, with the joint action (one Discrete index over
every peer slot's option), then the trained policy, random joint actions and Where2comm as the ego on
the same test episodes.

    python examples/sb3_dqn_ego.py                            # 20,000 steps
    python examples/sb3_dqn_ego.py --quick                    # a smoke run: 64 steps, 1 test episode

``actions="joint"`` turns the compact action (MultiDiscrete([O] * P), one option per slot) into one
Discrete(O^P) (256 on v2xr: 4 options on 4 slots), the index's base-O digits being the slots'
options (``hydracollab_env.decision.options.joint_to_options``), so value-based methods that need a
Discrete action (DQN, QR-DQN) run on it unchanged. The maps are pooled as in ``sb3_ppo_ego.py``
(its ``PooledMaps``). Differences are paired over the same test episodes and egos.
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
from sb3_ppo_ego import (  # this folder's PPO example: the shared pieces
    GID,
    TINY,
    PooledMaps,
    mean_rewards,
    print_paired,
)
from stable_baselines3 import DQN

import hydracollab_env  # noqa: F401  (registers hydracollab/V2XR-v1)
from baselines import make_for
from hydracollab_env.evaluation import replay_overrides


def make_model(env, seed: int = 0, steps: int = 20_000, lr: float = 1e-3) -> DQN:
    """SB3's DQN with its defaults but the maps pooled (``PooledMaps``), a learning rate `lr`, learning
    from the first 100 steps and exploring over the first tenth of `steps`."""
    kwargs = {"features_extractor_class": PooledMaps}
    return DQN(
        "MultiInputPolicy", env, learning_rate=lr, learning_starts=min(100, steps // 2), buffer_size=min(50_000, steps),
        exploration_fraction=0.1, train_freq=4, policy_kwargs=kwargs, seed=seed, verbose=0,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=None, help="DQN env steps (default 20,000; --quick 64)")
    ap.add_argument(
        "--episodes", type=int, default=None, help="test episodes of the comparison (default: the split's 8; --quick 1)"
    )
    ap.add_argument("--seed", type=int, default=0, help="DQN's seed and the training env's")
    ap.add_argument("--lr", type=float, default=1e-3, help="DQN's learning rate (SB3's default: 1e-4)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (under a minute): tiny scene banks (2 episodes of 6 frames), 64 steps, 1 test episode",
    )
    args = ap.parse_args()
    tiny = TINY if args.quick else ()
    args.steps = args.steps or (64 if args.quick else 20_000)
    args.episodes = args.episodes or (1 if args.quick else 8)
    if not 1 <= args.episodes <= (TINY[1] if args.quick else 8):
        ap.error(f"--episodes: the test split has {TINY[1] if args.quick else 8} episodes, got {args.episodes}")

    env = gymnasium.make(GID, actions="joint", **replay_overrides("train", *tiny))  # the ego drawn per episode
    env.reset(seed=args.seed)
    model = make_model(env, args.seed, args.steps, args.lr)
    model.learn(total_timesteps=args.steps, progress_bar=False)

    egos = list(env.unwrapped.core.possible_agents)
    rng = np.random.default_rng(args.seed)
    rule = make_for(env.unwrapped.core, "where2comm")  # the registry's Where2comm, lambda 0.3, for the ego
    results = {
        "DQN (joint)": mean_rewards(
            lambda e, o: model.predict(o, deterministic=True)[0], "joint", args.episodes, egos, tiny
        ),
        "random joint": mean_rewards(lambda e, o: rng.integers(e.action_space.n), "joint", args.episodes, egos, tiny),
        "Where2comm": mean_rewards(lambda e, o: rule.act_one(o), "cells", args.episodes, egos, tiny),
    }
    print_paired(results)


if __name__ == "__main__":
    main()
