#!/usr/bin/env python
"""Benchmark: env steps/s with random actions (replay and live) against raw
highway-env road steps/s (``road.act(); road.step(dt)``) on the same traffic, in
one run.

Replay is measured twice: "warm" after one untimed pass over the test split, so
each frame's action-independent perception is memoised (what training epochs and
policy sweeps over a bank see), and "cold" with the memo off (every frame's
sensing, rasterising and decoding paid each step, as in live mode).

    python scripts/bench.py --seconds 10
    python scripts/bench.py --seconds 5 --json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import hydracollab_env as hc
from hydracollab_env.scene import LiveScene


def random_actions(env, rng) -> dict:
    out = {}
    for a in env.agents:
        sp = env.action_space(a)
        out[a] = {"request": rng.integers(0, 2, sp["request"].shape).astype(np.int8), "regions": rng.integers(0, 3, sp["regions"].shape)}
    return out


def env_steps_per_s(env, seconds: float, seed: int) -> tuple[float, float]:
    """(steps/s, seconds per step spent outside action sampling)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps, busy = 0, 0.0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        if not env.agents:
            t0 = time.perf_counter()
            env.reset()
            busy += time.perf_counter() - t0
        actions = random_actions(env, rng)
        t0 = time.perf_counter()
        env.step(actions)
        busy += time.perf_counter() - t0
        steps += 1
    return steps / busy, busy / steps


def road_steps_per_s(scenario: str, seconds: float, seed: int, overrides: dict) -> float:
    cfg = hc.make_config(scenario, **overrides)
    scene = LiveScene(cfg)
    steps, busy = 0, 0.0
    episode = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        scene.reset(cfg.scene.split_seed_start() + episode)
        episode += 1
        for _ in range(cfg.episode.max_cycles):
            t0 = time.perf_counter()
            scene.road.act()
            scene.road.step(cfg.scene.frame_dt_s)
            busy += time.perf_counter() - t0
            steps += 1
    return steps / busy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="time per measurement (s)")
    ap.add_argument("--scenario", default="v2xr", help="scenario preset")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episodes and the random actions")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args()
    over = {"scene": {"split": "test"}}
    replay_env = hc.parallel_env(args.scenario, scene={"mode": "replay", "split": "test"})
    rng = np.random.default_rng(args.seed)
    for k in range(replay_env.n_episodes):  # builds / loads the bank and fills the memo, untimed
        replay_env.reset(seed=args.seed, options={"episode": k})
        while replay_env.agents:
            replay_env.step(random_actions(replay_env, rng))
    replay, _ = env_steps_per_s(replay_env, args.seconds, args.seed)
    cold_env = hc.parallel_env(args.scenario, scene={"mode": "replay", "split": "test", "replay_cache_frames": 0})
    cold, _ = env_steps_per_s(cold_env, args.seconds, args.seed)
    live, _ = env_steps_per_s(hc.parallel_env(args.scenario, scene={"mode": "live", "split": "test"}), args.seconds, args.seed)
    road = road_steps_per_s(args.scenario, args.seconds, args.seed, over)
    res = {
        "scenario": args.scenario,
        "replay_steps_per_s": replay,
        "replay_cold_steps_per_s": cold,
        "live_steps_per_s": live,
        "highway_road_steps_per_s": road,
        "live_cost_ratio": road / live,  # live step time / raw road step time
        "vehicles": hc.make_config(args.scenario).scene.vehicles_count + 1,
    }
    if args.json:
        print(json.dumps(res))
        return
    print(f"{'measure':<42}{'steps/s':>10}{'ms/step':>10}")
    rows = (
        ("env, replay (warm memo), random actions", "replay_steps_per_s"),
        ("env, replay (cold), random actions", "replay_cold_steps_per_s"),
        ("env, live, random actions", "live_steps_per_s"),
        ("highway-env road step (raw)", "highway_road_steps_per_s"),
    )
    for name, key in rows:
        print(f"{name:<42}{res[key]:>10.1f}{1000 / res[key]:>10.2f}")
    print(f"live step cost / raw road step cost: {res['live_cost_ratio']:.2f}x  ({res['vehicles']} vehicles)")


if __name__ == "__main__":
    main()
