"""Your own policy: a class with ``reset(seed)`` and ``act(observations) -> actions``, registered by
name, evaluated beside Where2comm on the same test episodes with a paired interval.

    python examples/custom_policy.py                  # the v2xr test split (8 episodes)
    python examples/custom_policy.py --quick          # a smoke run: 1 episode of a tiny bank

The observation and action are the env's (``hydracollab_env/decision/layout.py``; docs/policies.md,
"Your own policy"); ``baselines.protocol`` has the helpers the shipped rules use. Registered, the
policy is a name in this process; every script takes the class by its module path:
``PYTHONPATH=examples python scripts/pareto.py --policies where2comm,custom_policy:AskLidar``.
"""

from __future__ import annotations

import argparse

import numpy as np

import baselines
import hydracollab_env as hc
from baselines.protocol import action
from hydracollab_env.bootstrap import PairedBootstrap, fmt_interval
from hydracollab_env.evaluation import evaluate, replay_overrides

TINY = (6, 2)  # --quick: episodes of 6 frames, banks of 2 episodes (replay_overrides)


class AskLidar:
    """Ask every live peer for its lidar boxes, everywhere (late collaboration)."""

    def __init__(self, feature_types=("lidar", "radar", "lidar+radar"), seed=None):
        self.lidar = tuple(feature_types).index("lidar")

    def reset(self, seed=None):
        pass

    def act(self, observations):
        out = {}
        for agent, obs in observations.items():
            p, t, h, w = obs["peers"].shape
            request = np.zeros((p, t), bool)
            request[:, self.lidar] = True
            out[agent] = action(request, np.ones((p, h, w), np.int64), obs["peer_mask"])
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=None, help="test episodes (default: the split's 8; --quick 1)")
    ap.add_argument(
        "--quick",
        action="store_true",
        help=("a smoke run (under a minute): tiny scene banks (2 episodes of 6 frames), 1 episode"),
    )
    args = ap.parse_args()
    args.episodes = args.episodes or (1 if args.quick else 8)
    if not 1 <= args.episodes <= (TINY[1] if args.quick else 8):
        ap.error(f"--episodes: the test split has {TINY[1] if args.quick else 8} episodes, got {args.episodes}")
    baselines.register("ask_lidar", AskLidar)
    env = hc.parallel_env("v2xr", **replay_overrides("test", *(TINY if args.quick else ())))
    results = {
        name: evaluate(env, baselines.make_for(env, name), args.episodes) for name in ("ask_lidar", "where2comm")
    }
    boot = PairedBootstrap()  # the same resamples of the episodes for both: a paired difference
    samples = {name: boot.samples(r.episode_frames) for name, r in results.items()}
    head = "ap@0.7"
    print(f"{'policy':<12}{'AP@0.7':>8}{'kB/frame':>10}")
    for name, r in results.items():
        print(f"{name:<12}{r.ap[0.7]:>8.4f}{r.bytes_per_frame / 1e3:>10.1f}")
    diff = samples["ask_lidar"][head] - samples["where2comm"][head]
    lo, hi = boot.interval(diff)
    print(f"ask_lidar - where2comm, AP@0.7: {results['ask_lidar'].ap[0.7] - results['where2comm'].ap[0.7]:+.4f} "
          f"{fmt_interval(lo, hi, signed=True, digits=4)} (95 %, paired over {args.episodes} episodes)")  # fmt: skip


if __name__ == "__main__":
    main()
