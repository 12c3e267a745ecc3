#!/usr/bin/env python
"""Fuzz the environment: many steps of adversarial actions across presets, modes and budgets,
checking every invariant after every step.

For each preset x mode (replay, live) x budget, episodes run with one action kind each
(valid kinds step; invalid kinds must raise ``ActionError`` and change nothing, the env
then steps a valid action whose result must equal an untouched twin's). Invariants:

- observations lie in their spaces; rewards and every info value are finite;
- ``ap``, ``ap_local`` in [0, 1]; ``bytes = bytes_inter + bytes_late <= bytes_requested``,
  ``bytes <= budget`` when one is set; ``comm_log2`` is log2(bytes) (0 for none);
- ``reward = reward_ap + reward_baseline + reward_bytes``;
- an invalid action leaves the env exactly as it was (the next valid step equals a twin's).

    python scripts/fuzz.py --steps 13000          # the full figure (several minutes on 2 cores)
    python scripts/fuzz.py --steps 600 --json     # a quick pass, machine-readable
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
import warnings

import numpy as np
from tqdm.auto import tqdm

import hydracollab_env as hc

VALID_KINDS = ("nothing", "everything", "random", "all_late", "all_inter", "bool_arrays", "nested_lists")
INVALID_KINDS = ("out_of_range", "wrong_shape", "float_values", "missing_key")
BUDGETS = (None, 0.0, 256.0, 1e4, 1e5, 1e6)


def valid_action(env, agent: str, kind: str, rng) -> dict:
    sp = env.action_space(agent)
    req_shape, reg_shape = sp["request"].shape, sp["regions"].shape
    if kind == "nothing":
        return {"request": np.zeros(req_shape, np.int8), "regions": np.zeros(reg_shape, np.int64)}
    if kind == "everything":
        return {"request": np.ones(req_shape, np.int8), "regions": np.full(reg_shape, 2)}
    if kind == "all_late":
        return {"request": np.ones(req_shape, np.int8), "regions": np.ones(reg_shape, np.int64)}
    if kind == "all_inter":
        return {"request": rng.integers(0, 2, req_shape).astype(np.int8), "regions": np.full(reg_shape, 2)}
    act = {"request": rng.integers(0, 2, req_shape).astype(np.int8), "regions": rng.integers(0, 3, reg_shape)}
    if kind == "bool_arrays":
        act["request"] = act["request"].astype(bool)
    if kind == "nested_lists":
        act = {k: v.tolist() for k, v in act.items()}
    return act


def invalid_action(env, agent: str, kind: str, rng) -> dict:
    act = valid_action(env, agent, "random", rng)
    if kind == "out_of_range":
        act["regions"] = act["regions"].copy()
        act["regions"].flat[int(rng.integers(act["regions"].size))] = 3
    elif kind == "wrong_shape":
        act["request"] = act["request"][:-1]
    elif kind == "float_values":
        act["regions"] = act["regions"].astype(float) + 0.5
    else:
        del act["regions"]
    return act


def violations(env, obs: dict, rewards: dict, infos: dict) -> list:
    """The invariants a step broke (empty when all hold)."""
    out = []
    budget = env.config.comm.budget_bytes
    for agent, info in infos.items():
        if not env.observation_space(agent).contains(obs[agent]):
            out.append(f"{agent}: observation outside its space")
        if not all(math.isfinite(v) for v in info.values()) or not math.isfinite(rewards[agent]):
            out.append(f"{agent}: non-finite reward or info")
        if not (0 <= info["ap"] <= 1 and 0 <= info["ap_local"] <= 1):
            out.append(f"{agent}: AP outside [0, 1]")
        if abs(info["bytes"] - info["bytes_inter"] - info["bytes_late"]) > 1e-6:
            out.append(f"{agent}: bytes != inter + late")
        if info["bytes"] > info["bytes_requested"] + 1e-6:
            out.append(f"{agent}: more bytes delivered than requested")
        if budget is not None and info["bytes"] > budget + 1e-6:
            out.append(f"{agent}: {info['bytes']} bytes over the budget {budget}")
        want_log2 = math.log2(info["bytes"]) if info["bytes"] > 0 else 0.0
        if abs(info["comm_log2"] - want_log2) > 1e-9:
            out.append(f"{agent}: comm_log2 is not log2(bytes)")
        terms = info["reward_ap"] + info["reward_baseline"] + info["reward_bytes"]
        if abs(rewards[agent] - terms) > 1e-9:
            out.append(f"{agent}: reward is not the sum of its terms")
    return out


def same_step(a: tuple, b: tuple) -> bool:
    (oa, ra, _, _, ia), (ob, rb, _, _, ib) = a, b
    return (
        ra == rb
        and ia == ib
        and all(np.array_equal(oa[g][k], ob[g][k]) for g in oa for k in oa[g])
        and set(oa) == set(ob)
    )


def run(steps: int, seed: int, presets: tuple, progress: bool = True) -> dict:
    """Fuzz `steps` env steps in all; returns the counts and the first violations."""
    cells = list(itertools.product(presets, ("replay", "live"), BUDGETS))
    kinds = VALID_KINDS + INVALID_KINDS
    rng = np.random.default_rng(seed)
    envs: dict = {}
    counts = {"steps": 0, "invalid_refused": 0, "violations": 0, "by_preset": {p: 0 for p in presets}}
    found: list = []
    bar = tqdm(total=steps, desc="fuzz", unit="step", disable=not progress)
    for n in itertools.count():
        if counts["steps"] >= steps:
            break
        preset, mode, budget = cells[n % len(cells)]
        kind = kinds[n % len(kinds)]  # 11 kinds, 36 cells: coprime, so every pair comes within 396 episodes
        key = (preset, mode, budget)
        if key not in envs:
            over = {"scene": {"mode": mode, "split": "test"}, "comm": {"budget_bytes": budget}}
            envs[key] = (hc.parallel_env(preset, **over), hc.parallel_env(preset, **over))
        env, twin = envs[key]
        episode, ep_seed = int(rng.integers(env.n_episodes)), int(rng.integers(2**31))
        env.reset(seed=ep_seed, options={"episode": episode})
        twin.reset(seed=ep_seed, options={"episode": episode})
        length = 5 if mode == "live" else 12  # live steps cost highway-env's road step: shorter episodes
        for _ in range(length):
            if not env.agents or counts["steps"] >= steps:
                break
            if kind in INVALID_KINDS:
                bad = {a: valid_action(env, a, "random", rng) for a in env.agents}
                victim = env.agents[int(rng.integers(len(env.agents)))]
                bad[victim] = invalid_action(env, victim, kind, rng)
                try:
                    env.step(bad)
                    found.append(f"{key} {kind}: an invalid action was accepted")
                except hc.ActionError:
                    counts["invalid_refused"] += 1
                acts = {a: valid_action(env, a, "random", rng) for a in env.agents}
            else:
                acts = {a: valid_action(env, a, kind, rng) for a in env.agents}
            out, ref = env.step(acts), twin.step(acts)
            broken = violations(env, out[0], out[1], out[4])
            if not same_step(out, ref):
                broken.append("the step differs from an untouched twin's")
            if broken:
                counts["violations"] += len(broken)
                found += [f"{key} {kind}: {b}" for b in broken[:3]]
            counts["steps"] += 1
            counts["by_preset"][preset] += 1
            bar.update(1)
    bar.close()
    counts["violation_examples"] = found[:20]
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=13_000, help="env steps in all")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episode draws and the actions")
    ap.add_argument("--presets", default="v2xr,v2x_radar,uav", help="comma-separated presets")
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # highway-env / gymnasium chatter
        res = run(args.steps, args.seed, tuple(args.presets.split(",")))
    res["seconds"] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(
            f"{res['steps']} steps ({res['by_preset']}), {res['invalid_refused']} invalid actions refused, "
            f"{res['violations']} violations, {res['seconds']} s"
        )
        for line in res["violation_examples"]:
            print("  ", line)
    return 1 if res["violations"] else 0


if __name__ == "__main__":
    sys.exit(main())
