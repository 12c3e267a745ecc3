#!/usr/bin/env python
"""Benchmark: env steps/s with random actions (replay and live) against raw
highway-env road steps/s (``road.act(); road.step(dt)``) on the same traffic, in
one run.

Replay is measured twice: "warm" after one untimed pass over the test split, so
each frame's action-independent perception is memoised (what training epochs and
policy sweeps over a bank see), and "cold" with the memo off (every frame's
sensing, rasterising and decoding paid each step, as in live mode).

Live mode and the raw road step run the same scenes of the test split, one
episode each in turn, so they see the same traffic and the same machine load;
only step() is timed (a live reset rebuilds highway-env's road: reported apart).
The first run in a fresh checkout also compiles the numba kernels (a few
seconds, before any timing; cached afterwards).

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
        out[a] = {
            "request": rng.integers(0, 2, sp["request"].shape).astype(np.int8),
            "regions": rng.integers(0, 3, sp["regions"].shape),
        }
    return out


def run_episode(env, k: int, rng, seed: int) -> tuple[int, float, float]:
    """Episode k of the env's split with random actions -> (steps, seconds in step(), seconds in reset())."""
    t0 = time.perf_counter()
    env.reset(seed=seed, options={"episode": k % env.n_episodes})
    t_reset, busy, steps = time.perf_counter() - t0, 0.0, 0
    while env.agents:
        actions = random_actions(env, rng)
        t0 = time.perf_counter()
        env.step(actions)
        busy += time.perf_counter() - t0
        steps += 1
    return steps, busy, t_reset


def env_steps_per_s(env, seconds: float, seed: int) -> float:
    """Env steps/s with random actions over whole episodes (the test split in turn);
    only step() is timed, resets are not."""
    rng = np.random.default_rng(seed)
    steps, busy, k = 0, 0.0, 0
    while busy < seconds:
        n, t, _ = run_episode(env, k, rng, seed)
        steps, busy, k = steps + n, busy + t, k + 1
    return steps / busy


def live_vs_road(scenario: str, seconds: float, seed: int) -> dict:
    """Live env steps and raw highway-env road steps (``road.act(); road.step(dt)``) on
    the same scenes, episode by episode in turn, so both see the same traffic and the
    same machine load. Times step() only; live resets are reported apart."""
    env = hc.parallel_env(scenario, scene={"mode": "live", "split": "test"})
    cfg = env.config
    scene = LiveScene(cfg)
    rng = np.random.default_rng(seed)
    t_live = t_road = t_reset = 0.0
    n_live = n_road = k = vehicles = 0
    while t_live + t_road < 2 * seconds:
        n, t, r = run_episode(env, k, rng, seed)
        n_live, t_live, t_reset = n_live + n, t_live + t, t_reset + r
        scene.reset(cfg.scene.split_seed_start() + k % env.n_episodes)
        vehicles += len(scene.road.vehicles)
        for _ in range(cfg.episode.max_cycles):
            t0 = time.perf_counter()
            scene.road.act()
            scene.road.step(cfg.scene.frame_dt_s)
            t_road += time.perf_counter() - t0
            n_road += 1
        k += 1
    return {
        "live_steps_per_s": n_live / t_live,
        "highway_road_steps_per_s": n_road / t_road,
        "live_cost_ratio": (t_live / n_live) / (t_road / n_road),
        "live_reset_ms": 1000 * t_reset / k,
        "episodes": k,
        "vehicles": vehicles / k,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="time per measurement (s)")
    ap.add_argument("--scenario", default="v2xr", help="scenario preset")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episodes and the random actions")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args()
    replay_env = hc.parallel_env(args.scenario, scene={"mode": "replay", "split": "test"})
    rng = np.random.default_rng(args.seed)
    for k in range(replay_env.n_episodes):  # builds / loads the bank and fills the memo, untimed
        replay_env.reset(seed=args.seed, options={"episode": k})
        while replay_env.agents:
            replay_env.step(random_actions(replay_env, rng))
    replay = env_steps_per_s(replay_env, args.seconds, args.seed)
    cold_env = hc.parallel_env(args.scenario, scene={"mode": "replay", "split": "test", "replay_cache_frames": 0})
    cold = env_steps_per_s(cold_env, args.seconds, args.seed)
    del replay_env, cold_env  # the memo's frames out of the way of the live measurement
    res = {
        "scenario": args.scenario,
        "replay_steps_per_s": replay,
        "replay_cold_steps_per_s": cold,
        **live_vs_road(args.scenario, args.seconds, args.seed),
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
    print(
        f"live step cost / raw road step cost: {res['live_cost_ratio']:.2f}x  "
        f"({res['vehicles']:.0f} vehicles on average, same {res['episodes']} scenes in turn)"
    )
    print(
        f"live reset (highway-env reset + scene setup, not in the step cost): {res['live_reset_ms']:.0f} ms per episode"
    )


if __name__ == "__main__":
    main()
