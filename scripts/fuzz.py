#!/usr/bin/env python
"""Fuzz the environment: many steps of adversarial actions across presets, modes and budgets,
checking every invariant after every step.

For each preset x mode (replay, live) x budget, episodes run with one action kind each
(valid kinds step; invalid kinds must raise ``ActionError`` and change nothing, the env
then steps a valid action whose result must equal an untouched twin's), and with one medium
and link of :data:`LINKS` each (shared channels from 0.01 to 27 Mbps, multicast on and off,
both schedulers, packet loss up to 0.99, latency up to 5 frames, compensated or not and
age-weighted, pose noise, the team reward, option credit). A share of the steps
(``--batched``) runs the vector env and the native torchrl env over the same grid. Invariants:

- observations lie in their spaces; rewards and every info value are finite;
- ``ap``, ``ap_local`` in [0, 1]; ``bytes = bytes_inter + bytes_late <= bytes_requested``;
  ``comm_log2`` is log2(bytes) (0 for none);
- ``reward = reward_ap + reward_baseline + reward_bytes``;
- ``bytes + bytes_lost <= budget`` (the budget bounds what is sent, lost or not);
- shared channel, per scene: air bytes <= capacity, ``channel_load`` = air / capacity, and the
  air bytes <= the bytes received + lost with multicast, = them without;
- an invalid action leaves the env exactly as it was (the next valid step equals a twin's).

    python scripts/fuzz.py --steps 40000          # ~20 steps/s on this 2-core machine: about half an hour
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
from cli import add_progress_argument, add_set_argument, count, merge_overrides, seed_value, set_overrides

import hydracollab_env as hc
from hydracollab_env.progress import progress_bar
from hydracollab_env.scenarios import PRESETS

VALID_KINDS = ("nothing", "everything", "random", "all_late", "all_inter", "bool_arrays", "nested_lists")
INVALID_KINDS = ("out_of_range", "wrong_shape", "float_values", "missing_key")
BUDGETS = (None, 0.0, 256.0, 1e4, 1e5, 1e6)
SHARED = {"mode": "shared"}
LINKS = (  # (name, config overrides): the media and link effects the grid cycles through
    ("exact", {}),
    ("shared 0.01 Mbps", {"channel": {**SHARED, "rate_mbps": 0.01}}),
    ("shared 0.5 Mbps unicast fair",
     {"channel": {**SHARED, "rate_mbps": 0.5, "multicast": False, "scheduler": "fair"}}),
    ("shared 3 Mbps fair", {"channel": {**SHARED, "rate_mbps": 3.0, "scheduler": "fair"}}),
    ("shared 27 Mbps unicast", {"channel": {**SHARED, "rate_mbps": 27.0, "multicast": False}}),
    ("loss 0.99", {"channel": {"loss": 0.99}}),
    ("latency 5", {"channel": {"latency_frames": 5}}),
    ("latency 2 uncompensated", {"channel": {"latency_frames": 2}, "fusion": {"compensation": "none"}}),
    ("latency 1 age-weighted option credit",
     {"channel": {"latency_frames": 1}, "fusion": {"age_weight": 0.07}, "reward": {"option_credit": True}}),
    ("pose 0.2 m / 0.2 deg", {"channel": {"pose_noise_m": 0.2, "pose_noise_deg": 0.2}}),
    ("shared 6 Mbps team", {"channel": {**SHARED, "rate_mbps": 6.0}, "reward": {"team": True}}),
    ("option credit", {"reward": {"option_credit": True}}),
    ("shared 1 Mbps option credit team",
     {"channel": {**SHARED, "rate_mbps": 1.0}, "reward": {"option_credit": True, "team": True}}),
    ("shared 2 Mbps loss 0.5 latency 2 pose", {"channel": {**SHARED, "rate_mbps": 2.0, "loss": 0.5, "latency_frames": 2,
                                                           "pose_noise_m": 0.2, "pose_noise_deg": 0.2}}),
    ("independent loss 0.5 latency 3 pose", {"channel": {"loss": 0.5, "latency_frames": 3, "pose_noise_m": 0.4}}),
)  # fmt: skip
ENV_CACHE = 24  # env pairs kept alive (the grid has more cells than memory wants envs)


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


def scene_violations(config, infos: list, names: list | None = None) -> list:
    """The budget and channel invariants one scene's step broke: `infos` the scene's per-agent info
    dicts (`names` label them; default ``agent k``)."""
    out = []
    budget = config.comm.budget_bytes
    for k, info in enumerate(infos):
        lost = info.get("bytes_lost", 0.0)
        if budget is not None and info["bytes"] + lost > budget + 1e-6:
            who = names[k] if names else f"agent {k}"
            out.append(f"{who}: {info['bytes']} received + {lost} lost over the budget {budget}")
    ch = config.channel
    if ch.mode != "shared":
        return out
    air = sum(float(i["air_bytes"]) for i in infos)
    got = sum(float(i["bytes"]) + float(i.get("bytes_lost", 0.0)) for i in infos)
    if air > ch.capacity_bytes * (1 + 1e-9) + 1e-6:
        out.append(f"air bytes {air} over the capacity {ch.capacity_bytes}")
    if any(abs(float(i["channel_load"]) - air / ch.capacity_bytes) > 1e-6 for i in infos):
        out.append(f"channel_load is not air / capacity ({air} / {ch.capacity_bytes})")
    if ch.multicast and air > got + 1e-6:
        out.append(f"multicast air bytes {air} above the bytes received + lost {got}")
    if not ch.multicast and abs(air - got) > 1e-6 * max(1.0, got):
        out.append(f"unicast air bytes {air} differ from the bytes received + lost {got}")
    return out


def finite(v) -> bool:
    return bool(np.isfinite(np.asarray(v, dtype=np.float64)).all())


def violations(env, obs: dict, rewards: dict, infos: dict) -> list:
    """The invariants a step broke (empty when all hold)."""
    out = scene_violations(env.config, list(infos.values()), list(infos))
    for agent, info in infos.items():
        if not env.observation_space(agent).contains(obs[agent]):
            out.append(f"{agent}: observation outside its space")
        if not all(finite(v) for v in info.values()) or not math.isfinite(rewards[agent]):
            out.append(f"{agent}: non-finite reward or info")
        if not (0 <= info["ap"] <= 1 and 0 <= info["ap_local"] <= 1):
            out.append(f"{agent}: AP outside [0, 1]")
        if abs(info["bytes"] - info["bytes_inter"] - info["bytes_late"]) > 1e-6:
            out.append(f"{agent}: bytes != inter + late")
        if info["bytes"] > info["bytes_requested"] + 1e-6:
            out.append(f"{agent}: more bytes delivered than requested")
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
        and set(ia) == set(ib)
        and all(set(ia[g]) == set(ib[g]) and all(np.array_equal(ia[g][k], ib[g][k]) for k in ia[g]) for g in ia)
        and all(np.array_equal(oa[g][k], ob[g][k]) for g in oa for k in oa[g])
        and set(oa) == set(ob)
    )


def overrides_of(mode: str, budget, link: dict, base: dict | None = None) -> dict:
    """A grid cell's overrides (mode, budget, link effect) laid over `base` (the ``--set`` ones)."""
    over = {"scene": {"mode": mode, "split": "test"}, "comm": {"budget_bytes": budget}}
    for sec, vals in link.items():
        over[sec] = {**over.get(sec, {}), **vals}
    return merge_overrides(base or {}, over)


def grid_point(n: int, n_cells: int, n_links: int, n_kinds: int) -> tuple[int, int, int]:
    """Episode n's (cell, link, kind) indices. Cell, link and kind all turn with every episode (a short run
    meets every link and kind), and the link is shifted by one each pass over the cells, so the first
    n_cells x n_links episodes hold every (cell, link) pair once; the kind is shifted by one each pass
    over the pairs, so a whole grid (n_cells x n_links x n_kinds episodes) holds every triple exactly once
    (the old ``n % len`` of each reached a third of the pairs: 36 cells and 15 links share a factor of 3)."""
    pairs = n_cells * n_links
    c, q = n % n_cells, (n // n_cells) % n_links
    return c, (c + q) % n_links, (n % pairs + n // pairs) % n_kinds


def run(
    steps: int, seed: int, presets: tuple, progress: bool = True, batched: float = 0.1, base: dict | None = None
) -> dict:
    """Fuzz `steps` env steps in all (a `batched` share of them in the vector and torchrl envs), every
    env's config laid over `base`; returns the counts and the first violations."""
    cells = list(itertools.product(presets, ("replay", "live"), BUDGETS))
    kinds = VALID_KINDS + INVALID_KINDS
    rng = np.random.default_rng(seed)
    envs: dict = {}
    counts = {
        "steps": 0,
        "batched_steps": 0,
        "invalid_refused": 0,
        "violations": 0,
        "by_preset": {p: 0 for p in presets},
        "by_link": {name: 0 for name, _ in LINKS},
    }
    found: list = []
    bar = progress_bar(total=steps, desc="fuzz", unit="step", progress=progress)
    single_steps = steps - int(round(batched * steps))
    for n in itertools.count():
        if counts["steps"] >= single_steps:
            break
        c, li, k = grid_point(n, len(cells), len(LINKS), len(kinds))
        preset, mode, budget = cells[c]
        kind = kinds[k]
        link_name, link = LINKS[li]
        key = (preset, mode, budget, link_name)
        if key not in envs:
            if len(envs) >= ENV_CACHE:
                envs.pop(next(iter(envs)))
            over = overrides_of(mode, budget, link, base)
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
            counts["by_link"][link_name] += 1
            bar.update(1)
    envs.clear()
    run_batched(steps - counts["steps"], presets, rng, counts, found, bar, base)
    bar.close()
    counts["violation_examples"] = found[:20]
    return counts


def run_batched(steps: int, presets: tuple, rng, counts: dict, found: list, bar, base: dict | None = None) -> None:
    """`steps` frames (all sub-envs together) of random valid actions in the vector env (B = 2, replay)
    and the native torchrl env, over the presets, budgets and links; every scene's invariants checked."""
    import torch
    from torchrl.envs.utils import step_mdp

    cells = list(itertools.product(presets, BUDGETS, range(len(LINKS))))
    for n in itertools.count():
        if steps <= 0:
            return
        preset, budget, li = cells[(n * 7) % len(cells)]
        link_name, link = LINKS[li]
        over = overrides_of("replay", budget, link, base)
        if n % 2 == 0:
            venv = hc.vector_env(preset, num_envs=2, **over)
            venv.reset(seed=int(rng.integers(2**31)))
            for _ in range(6):
                if steps <= 0:
                    break
                _, rewards, _, _, infos = venv.step(venv.action_space.sample())
                problems = [] if finite(rewards) else ["non-finite rewards"]
                for b in range(venv.num_envs):
                    scene = [
                        {k: v[b, a] for k, v in infos.items() if not k.startswith("_")} for a in range(venv.n_agents)
                    ]
                    problems += [f"env {b}: {p}" for p in scene_violations(venv.config, scene)]
                    problems += [f"env {b}: non-finite info" for i in scene if not all(finite(v) for v in i.values())]
                    terms = [i["reward_ap"] + i["reward_baseline"] + i["reward_bytes"] for i in scene]
                    if not np.allclose(rewards[b], terms, atol=1e-9):
                        problems.append(f"env {b}: reward is not the sum of its terms")
                record(problems, ("vector", preset, budget, link_name), counts, found, venv.num_envs, bar)
                steps -= venv.num_envs
        else:
            from hydracollab_env.envs.torchrl_env import GROUP as G

            tenv = hc.torchrl_env(preset, num_envs=2, seed=int(rng.integers(2**31)), **over)
            td = tenv.reset()
            spec = tenv.full_observation_spec
            for _ in range(6):
                if steps <= 0:
                    break
                td = tenv.step(td.update(tenv.full_action_spec.rand()))
                nxt = td["next"]
                problems = [] if spec.is_in(nxt.select(*spec.keys(True, True))) else ["observation outside its spec"]
                if not torch.isfinite(nxt[G, "reward"]).all():
                    problems.append("non-finite rewards")
                info = nxt[G, "info"]
                for b in range(2):
                    scene = [{k: info[k][b, a].numpy() for k in info.keys()} for a in range(len(tenv.possible_agents))]
                    problems += [f"env {b}: {p}" for p in scene_violations(tenv.core.config, scene)]
                record(problems, ("torchrl", preset, budget, link_name), counts, found, 2, bar)
                steps -= 2
                td = step_mdp(td)
            tenv.close()


def record(problems: list, key: tuple, counts: dict, found: list, frames: int, bar) -> None:
    if problems:
        counts["violations"] += len(problems)
        found += [f"{key}: {p}" for p in problems[:3]]
    counts["steps"] += frames
    counts["batched_steps"] += frames
    counts["by_preset"][key[1]] += frames
    counts["by_link"][key[3]] += frames
    bar.update(frames)


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked, merged with every grid cell's settings,
    before any work (exit 2 naming it); ``args.presets_list`` and ``args.base`` added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=count(1), default=13_000, help="env steps in all")
    ap.add_argument("--seed", type=seed_value, default=0, help="seed of the episode draws and the actions")
    ap.add_argument("--presets", default="v2xr,v2x_radar,uav", help="comma-separated presets")
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    ap.add_argument("--batched", type=float, default=0.1, help="share of the steps in the vector and torchrl envs")
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if not 0 <= args.batched <= 1:
        ap.error(f"--batched: expected a share in [0, 1], got {args.batched}")
    presets = tuple(args.presets.split(","))
    unknown = sorted(set(presets) - set(PRESETS))
    if unknown or not presets:
        ap.error(f"--presets: unknown {unknown}; expected some of {PRESETS}")
    base = set_overrides(ap, args.set, presets)  # under every grid cell's own settings
    for preset, mode, budget, (_, link) in itertools.product(presets, ("replay", "live"), BUDGETS, LINKS):
        set_overrides(ap, [], preset, base=overrides_of(mode, budget, link, base))  # each cell, before any work
    args.presets_list, args.base = presets, base
    return args


def main(argv: list | None = None) -> int:
    args = check_args(argv)
    presets, base = args.presets_list, args.base
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # highway-env / gymnasium chatter
        res = run(args.steps, args.seed, presets, batched=args.batched, base=base)
    res["seconds"] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(
            f"{res['steps']} steps ({res['by_preset']}; {res['batched_steps']} in the vector and torchrl envs), "
            f"{res['invalid_refused']} invalid actions refused, {res['violations']} violations, {res['seconds']} s\n"
            f"   per link: {res['by_link']}"
        )
        for line in res["violation_examples"]:
            print("  ", line)
    return 1 if res["violations"] else 0


if __name__ == "__main__":
    sys.exit(main())
