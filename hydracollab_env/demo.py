"""One replayed v2xr test episode with a simple request rule, against no communication.

    python -m hydracollab_env.demo [--episode 0] [--out demo.png] [--threshold 0.3]

The rule (Where2comm-style, :func:`masks.where2comm_mask`): from every peer in
range ask for its lidar features in the cells where the peer's smoothed lidar
confidence is at least the threshold, and nothing elsewhere. Prints per-agent
AP@0.5 / AP@0.7 over the episode, bytes received per frame and Comm (log2), and
writes a PNG of the middle frame.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from . import parallel_env
from .masks import INTERMEDIATE, where2comm_mask
from .metrics import APAccumulator, comm_log2


def lidar_rule(obs: dict, feature_types: tuple, threshold: float) -> dict:
    t = feature_types.index("lidar")
    n_p, n_t = obs["peers"].shape[:2]
    req = np.zeros((n_p, n_t), dtype=np.int8)
    req[:, t] = obs["peer_mask"]
    regions = np.where(where2comm_mask(obs["peers"][:, t], threshold), INTERMEDIATE, 0).astype(np.int64)
    regions *= obs["peer_mask"][:, None, None]
    return {"request": req.ravel(), "regions": regions}


def no_comm(obs: dict) -> dict:
    n_p, n_t, h, w = obs["peers"].shape
    return {"request": np.zeros(n_p * n_t, dtype=np.int8), "regions": np.zeros((n_p, h, w), dtype=np.int64)}


def run(policy: str, episode: int, threshold: float, png: str | None) -> dict:
    env = parallel_env("v2xr", render_mode="rgb_array" if png else None, scene={"mode": "replay", "split": "test"})
    obs, _ = env.reset(options={"episode": episode})
    acc = {a: APAccumulator() for a in env.possible_agents}
    n_bytes = {a: [] for a in env.possible_agents}
    step = 0
    while env.agents:
        if policy == "rule":
            actions = {a: lidar_rule(obs[a], env.config.feature_types, threshold) for a in env.agents}
        else:
            actions = {a: no_comm(obs[a]) for a in env.agents}
        obs, _, _, _, info = env.step(actions)
        for a in info:
            acc[a].add(env.last_detections[a], env.last_gt[a])
            n_bytes[a].append(info[a]["bytes"])
        step += 1
        if png and step == env.config.episode.max_cycles // 2:
            import matplotlib.image

            Path(png).parent.mkdir(parents=True, exist_ok=True)
            matplotlib.image.imsave(png, env.render())
    return {a: (acc[a].ap(), float(np.mean(n_bytes[a]))) for a in env.possible_agents}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episode", type=int, default=0, help="test-split episode to replay")
    ap.add_argument("--threshold", type=float, default=0.3, help="confidence threshold lambda of the rule")
    ap.add_argument("--out", default="demo.png", help="PNG of the middle frame (rule policy)")
    args = ap.parse_args()
    rows = {
        "no communication": run("none", args.episode, args.threshold, None),
        "lidar rule": run("rule", args.episode, args.threshold, args.out),
    }
    print(f"v2xr test episode {args.episode}: AP per agent over the episode, bytes received per frame")
    print(f"{'policy':<18}{'agent':<8}{'AP@0.5':>8}{'AP@0.7':>8}{'bytes/frame':>14}{'Comm(log2)':>12}")
    for name, res in rows.items():
        for agent, (ap_, b) in res.items():
            print(f"{name:<18}{agent:<8}{ap_[0.5]:>8.3f}{ap_[0.7]:>8.3f}{b:>14.0f}{comm_log2(b):>12.2f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
