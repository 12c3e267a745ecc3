"""Stable-Baselines3 PPO on one ego of the v2xr scene, with the compact action (one option per peer
slot), then the trained policy, random options and Where2comm as the ego on the same test episodes.

    python examples/sb3_ppo_ego.py                            # 20,000 steps (docs/rl_libraries.md gives the time)
    python examples/sb3_ppo_ego.py --quick                    # a smoke run: 64 steps, 1 test episode

The ego's observation is the paper's (confidence maps, peer mask, types, budget); its action is
``MultiDiscrete([T + 1] * P)``: per peer a feature type on the adaptive masks, or nothing. The other
agents act by Where2comm (the Gymnasium ids' default). SB3's ``MultiInputPolicy`` takes the Dict
observation; ``PooledMaps`` average-pools the maps 4 x 4 before its MLP (SB3's default extractor
flattens 61,440 map cells into the first layer, and its update then costs more than the env), and
the rollouts are 256 steps at a learning rate of 1e-3 (SB3's 2048 and 3e-4 learn nothing in 20,000
steps here).

Every method plays every test episode once per ego (same seeds: same frames, same egos), so the
differences are paired; the interval resamples the episodes (``hydracollab_env.bootstrap``).
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import hydracollab_env  # noqa: F401  (registers hydracollab/V2XR-v1)
from baselines import make_for
from hydracollab_env.bootstrap import draws, interval, resampled_means
from hydracollab_env.evaluation import replay_overrides

GID = "hydracollab/V2XR-v1"
MAPS = ("own", "peers")  # the observation's confidence maps (..., H, W)
TINY = (6, 2)  # --quick: episodes of 6 frames, banks of 2 episodes (replay_overrides)


class PooledMaps(BaseFeaturesExtractor):
    """The confidence maps average-pooled `pool` x `pool`, flattened beside the small keys."""

    def __init__(self, observation_space: gymnasium.spaces.Dict, pool: int = 4):
        n = 0
        for k, sp in observation_space.spaces.items():
            size = int(np.prod(sp.shape))
            n += size // pool**2 if k in MAPS else size
        super().__init__(observation_space, features_dim=n)
        self.pool = pool

    def forward(self, obs: dict) -> torch.Tensor:
        parts = []
        for k in sorted(obs):
            x = obs[k]
            if k in MAPS:
                h, w = x.shape[-2:]
                x = torch.nn.functional.avg_pool2d(x.reshape(-1, 1, h, w), self.pool).reshape(x.shape[0], -1)
            parts.append(x.reshape(x.shape[0], -1).float())
        return torch.cat(parts, dim=1)


def make_model(env, seed: int = 0, n_steps: int = 256, lr: float = 1e-3) -> PPO:
    """SB3's PPO with its defaults but a rollout of `n_steps` and learning rate `lr`, the maps pooled
    (``PooledMaps``). With SB3's own 2048 and 3e-4, 20,000 steps are ten updates and PPO ends where
    random options are (docs/rl_libraries.md); 256 and 1e-3 give 78 updates."""
    kwargs = {"features_extractor_class": PooledMaps}
    return PPO("MultiInputPolicy", env, n_steps=n_steps, learning_rate=lr, policy_kwargs=kwargs, seed=seed, verbose=0)


def mean_rewards(act, actions: str, episodes: int, egos: list, tiny: tuple = ()) -> np.ndarray:
    """(episodes,) mean reward per ego-frame of `act(env, obs) -> action` on the first test episodes,
    every ego in turn (reset seed = the episode)."""
    out = np.zeros(episodes)
    for ego in egos:
        env = gymnasium.make(GID, actions=actions, ego=ego, **replay_overrides("test", *tiny))
        for k in range(episodes):
            obs, _ = env.reset(seed=k, options={"episode": k})
            total, frames, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(act(env, obs))
                total, frames, done = total + reward, frames + 1, terminated or truncated
            out[k] += total / frames / len(egos)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=None, help="PPO env steps (default 20,000; --quick 64)")
    ap.add_argument(
        "--episodes", type=int, default=None, help="test episodes of the comparison (default: the split's 8; --quick 1)"
    )
    ap.add_argument("--seed", type=int, default=0, help="PPO's seed and the training env's")
    ap.add_argument("--n-steps", type=int, default=256, help="PPO's rollout length (SB3's default: 2048)")
    ap.add_argument("--lr", type=float, default=1e-3, help="PPO's learning rate (SB3's default: 3e-4)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=("a smoke run (under a minute): tiny scene banks (2 episodes of 6 frames), 64 steps, 1 test episode"),
    )
    args = ap.parse_args()
    tiny = TINY if args.quick else ()
    args.steps = args.steps or (64 if args.quick else 20_000)
    args.episodes = args.episodes or (1 if args.quick else 8)
    if not 1 <= args.episodes <= (TINY[1] if args.quick else 8):
        ap.error(f"--episodes: the test split has {TINY[1] if args.quick else 8} episodes, got {args.episodes}")

    env = gymnasium.make(
        GID, actions="options", **replay_overrides("train", *tiny)
    )  # the train split, the ego drawn per episode
    env.reset(seed=args.seed)
    model = make_model(env, args.seed, n_steps=min(args.n_steps, max(64, args.steps)), lr=args.lr)
    model.learn(total_timesteps=args.steps, progress_bar=False)

    egos = list(env.unwrapped.core.possible_agents)
    rng = np.random.default_rng(args.seed)
    rule = make_for(env.unwrapped.core, "where2comm")  # the registry's Where2comm, lambda 0.3, for the ego

    results = {
        "PPO (options)": mean_rewards(
            lambda e, o: model.predict(o, deterministic=True)[0], "options", args.episodes, egos, tiny
        ),
        "random options": mean_rewards(
            lambda e, o: rng.integers(0, e.action_space.nvec), "options", args.episodes, egos, tiny
        ),
        "Where2comm": mean_rewards(lambda e, o: rule.act_one(o), "cells", args.episodes, egos, tiny),
    }
    print_paired(results)


def print_paired(results: dict) -> None:
    """Each policy's mean reward and its paired difference from the first (95 % interval, the same resamples
    of the episodes for every difference)."""
    first, *_ = results
    mine = results[first]
    counts = draws(("all",) * len(mine))
    print(f"{'ego policy':<16}{'mean reward':>12}   difference from {first.split()[0]} [95 % CI]")
    for name, r in results.items():
        lo, hi = interval(resampled_means(mine - r, counts))
        diff = "" if name == first else f"{np.mean(mine - r):+.4f} [{lo:+.4f}, {hi:+.4f}]"
        print(f"{name:<16}{r.mean():>12.4f}   {diff}")


if __name__ == "__main__":
    main()
