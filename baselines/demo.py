"""One replayed v2xr test episode with a fixed lidar gate, against no communication.

    python -m baselines.demo [--episode 0] [--out demo.png] [--threshold 0.3]

Both policies come from the registry (``baselines.make_for``) and run through
``evaluation.evaluate``: ``no_comm``, and ``fixed_gate`` with ``type=lidar``
(Where2comm-style: from every peer in range ask for its lidar features in the cells
where the peer's smoothed lidar confidence is at least the threshold, nothing
elsewhere). Prints per-agent AP@0.5 / AP@0.7 over the episode, bytes received per
frame and Comm (log2), and writes a PNG of the gate's middle frame.

This module is an entry point (the scripts' layer): it imports ``baselines``, and
nothing in the environment imports it.
"""

from __future__ import annotations

import argparse

import baselines
from hydracollab_env import parallel_env
from hydracollab_env.atomic import atomic_write
from hydracollab_env.evaluation import EvalResult, evaluate
from hydracollab_env.reward.metrics import comm_log2


def run(policy: str, episode: int, png: str | None, **params) -> EvalResult:
    """`policy` (a registry name with `params`) on test episode `episode`; a PNG of its middle frame."""
    env = parallel_env("v2xr", render_mode="rgb_array" if png else None, scene={"mode": "replay", "split": "test"})
    middle = env.config.episode.max_cycles // 2

    def snapshot(env, frames: int) -> None:
        if png and frames == middle:
            import matplotlib.image

            with atomic_write(png, suffix=".png") as tmp:
                matplotlib.image.imsave(tmp, env.render())

    return evaluate(env, baselines.make_for(env, policy, **params), [episode], on_step=snapshot)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episode", type=int, default=0, help="test-split episode to replay")
    ap.add_argument("--threshold", type=float, default=0.3, help="confidence threshold lambda of the lidar gate")
    ap.add_argument("--out", default="demo.png", help="PNG of the middle frame (lidar gate)")
    args = ap.parse_args()
    rows = {
        "no communication": run("no_comm", args.episode, None),
        "lidar gate": run("fixed_gate", args.episode, args.out, type="lidar", threshold=args.threshold),
    }
    print(f"v2xr test episode {args.episode}: AP per agent over the episode, bytes received per frame")
    print(f"{'policy':<18}{'agent':<8}{'AP@0.5':>8}{'AP@0.7':>8}{'bytes/frame':>14}{'Comm(log2)':>12}")
    for name, res in rows.items():
        for agent, r in res.per_agent.items():
            ap_, b = r["ap"], r["bytes_per_frame"]
            print(f"{name:<18}{agent:<8}{ap_[0.5]:>8.3f}{ap_[0.7]:>8.3f}{b:>14.0f}{comm_log2(b):>12.2f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
