#!/usr/bin/env python
"""Benchmark: env steps/s with random actions (replay and live) against raw
highway-env road steps/s (``road.act(); road.step(dt)``) on the same traffic, in
one run.

Replay is measured twice: "warm" after one untimed pass over the test split, so
each frame's action-independent state is memoised (what training epochs and
policy sweeps over a bank see), and "cold" with the memo off (each frame's state
rebuilt each step from the perception stored beside the bank,
``hydracollab_env/sensing/perception_store.py``: its splat entries, comm geometry,
ground truth and own-sensor AP; ``perception_store_mb`` is that file's size).

Live mode and the raw road step run the same scenes of the test split, one
episode each in turn, so they see the same traffic and the same machine load;
only step() is timed (a live reset rebuilds highway-env's road: reported apart).
The first run in a fresh checkout also compiles the numba kernels (a few
seconds, before any timing; cached afterwards).

Batched measures (``--batched-envs`` B scenes, replay cold, random actions; frames/s
summed over the B sub-envs): the vector env (``batched_steps_per_s``, and the process's
resident memory while it runs, ``batched_rss_mb``), the native torchrl env on the same
B (``torchrl_steps_per_s``), torchrl's ``PettingZooWrapper`` on one env
(``pettingzoo_wrapper_steps_per_s``), and a short PPO run of ``scripts/train.py``'s
learner, collection plus update, no evaluation (``train_frames_per_s``, its defaults).
``peer_credit_steps_per_s``: the vector env again with ``reward.peer_credit`` (every receiver's
leave-one-out counterfactuals; with random actions every peer sends something, the costliest case);
``option_credit_steps_per_s``: with ``reward.option_credit`` (every option of every slot: what
``train.py --credit options`` collects with); ``channel_option_credit_steps_per_s``: the same on a
shared 3 Mbps channel, each option through the channel's cut. ``shared_channel_steps_per_s``: on one shared 6 Mbps
channel per scene; ``link_effects_steps_per_s``: independent links with packet loss (0.5 at 100 m),
two frames of latency and 0.2 m / 0.2 deg pose noise (``hydracollab_env/comm/link.py``).
``gymnasium_make_vec_steps_per_s`` / ``gymnasium_sync_vec_steps_per_s``: the Gymnasium single-ego
view, 8 scenes, through ``gymnasium.make_vec`` (the batched core) and through Gymnasium's
``SyncVectorEnv`` of 8 ``gymnasium.make`` copies. ``gymnasium_options_steps_per_s``: one
``gymnasium.make(id, actions="options")`` ego env with random options (the others Where2comm);
``sb3_ppo_options_steps_per_s``: Stable-Baselines3's PPO learning on it as ``examples/sb3_ppo_ego.py``
does (its defaults, the maps pooled 4 x 4; rollout plus update, env steps/s), and
``sb3_ppo_flatten_steps_per_s`` with SB3's default extractor (all 61,440 map cells into the MLP);
both need ``pip install -e ".[rl]"`` (NaN without it).

``--agent-sweep`` measures only how the cost grows with the crowd: ms per agent-frame of the
vector env (B = 4 scenes, replay cold, random actions; plain and with ``reward.option_credit``)
at 5, 8, 16 and 32 agents (2 roadside units, the rest connected vehicles) with ``comm.max_peers``
= 6 slots, on ``--scenario`` (default there: ``v2xr_dense``, one shared 6 Mbps channel), each
on a 2-episode test bank of its own (its road steps paid once, when the bank is built, untimed);
the resident memory of the process while the 32-agent env runs; and each count's cost over the
5-agent one, in the same run.

    python scripts/bench.py --seconds 10
    python scripts/bench.py --seconds 5 --json
    python scripts/bench.py --agent-sweep --seconds 10
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np
from cli import (
    SCENARIO_HELP,
    add_progress_argument,
    add_set_argument,
    count,
    finite_at_least,
    merge_overrides,
    parse_overrides,
    refuse_owned,
    seed_value,
    set_overrides,
)

import hydracollab_env as hc
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.sensing.perception_store import PerceptionStore
from hydracollab_env.world.scene import LiveScene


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
    env = hc.parallel_env(scenario, **with_set({"scene": {"mode": "live", "split": "test"}}))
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


ROOT = Path(__file__).resolve().parents[1]
COLD = {"scene": {"mode": "replay", "split": "test", "replay_cache_frames": 0}}
SET_ITEMS: list = []  # the --set items, laid over every measured env's overrides (main fills it)


def with_set(overrides: dict) -> dict:
    """A measured env's `overrides` with the ``--set`` ones laid over them."""
    return merge_overrides(overrides, parse_overrides(SET_ITEMS))


def rss_mb() -> float:
    """Resident memory of this process now (MB)."""
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    return kb / 1024


SHARED = {"mode": "shared", "rate_mbps": 6.0}
LINK = {"loss": 0.5, "latency_frames": 2, "pose_noise_m": 0.2, "pose_noise_deg": 0.2}
BATCHED_CASES = {  # the vector env's measures beyond the plain one: result key -> its config overrides
    "peer_credit_steps_per_s": {"reward": {"peer_credit": True}},
    "option_credit_steps_per_s": {"reward": {"option_credit": True}},
    "channel_option_credit_steps_per_s": {"channel": {**SHARED, "rate_mbps": 3.0}, "reward": {"option_credit": True}},
    "shared_channel_steps_per_s": {"channel": SHARED},
    "link_effects_steps_per_s": {"channel": LINK},
    "v2_steps_per_s": {"version": 2},  # world version 2: pose drift (the link path), free space, the dataset value
    "v2_option_credit_steps_per_s": {"version": 2, "reward": {"option_credit": True}},
}


def batched_actions(shape_request: tuple, shape_regions: tuple, rng) -> tuple:
    return rng.integers(0, 2, shape_request).astype(np.int8), rng.integers(0, 3, shape_regions)


def batched_steps_per_s(
    scenario: str, num_envs: int, seconds: float, seed: int, overrides: dict | None = None
) -> tuple[float, float]:
    """(frames/s summed over the sub-envs, RSS MB) of the vector env, replay cold, random actions
    (`overrides`: config sections, e.g. a reward credit's counterfactual passes or a channel)."""
    venv = hc.vector_env(scenario, num_envs, **with_set(merge_overrides(COLD, overrides or {})))
    venv.reset(seed=seed, options={"episode": [b % venv.n_episodes for b in range(num_envs)]})
    rng = np.random.default_rng(seed)
    shapes = venv.action_space["request"].shape, venv.action_space["regions"].shape
    req, reg = batched_actions(*shapes, rng)
    venv.step({"request": req, "regions": reg})  # untimed: first touches
    busy, frames = 0.0, 0
    while busy < seconds:
        req, reg = batched_actions(*shapes, rng)
        t0 = time.perf_counter()
        venv.step({"request": req, "regions": reg})
        busy += time.perf_counter() - t0
        frames += num_envs
    return frames / busy, rss_mb()


SWEEP_AGENTS = (5, 8, 16, 32)
SWEEP_ENVS = 4
AGENT_SWEEP_KEYS = {  # --set keys the agent sweep owns (its table's rows and heading)
    k: "--agent-sweep (its own 5 / 8 / 16 / 32 agents, K = 6, option credit off and on)"
    for k in ("agents.n_cav", "agents.n_rsu", "agents.n_uav", "comm.max_peers", "reward.option_credit")
}


def sweep_overrides(n_agents: int) -> dict:
    """The agent sweep's config at `n_agents` (2 RSUs, the rest CAVs, 6 slots, a 2-episode test bank)."""
    return {
        "agents": {"n_cav": n_agents - 2, "n_rsu": 2},
        "comm": {"max_peers": 6},
        "scene": {"bank_episodes": {"train": 1, "test": 2}},
    }


def agent_sweep(scenario: str, seconds: float, seed: int) -> dict:
    """ms per agent-frame at each of :data:`SWEEP_AGENTS` (plain and with option credit), the RSS (MB)
    while the largest runs, and each count's cost over the smallest's."""
    res: dict = {"scenario": scenario, "batched_envs": SWEEP_ENVS, "max_peers": 6, "agents": list(SWEEP_AGENTS)}
    for credit, over in (("cold", {}), ("option_credit", {"reward": {"option_credit": True}})):
        ms = []
        for n in SWEEP_AGENTS:
            frames_s, rss = batched_steps_per_s(scenario, SWEEP_ENVS, seconds, seed, {**sweep_overrides(n), **over})
            ms.append(1000.0 / (frames_s * n))
            if n == SWEEP_AGENTS[-1]:
                res[f"{credit}_rss_mb_at_{n}"] = rss
        res[f"{credit}_ms_per_agent_frame"] = ms
        res[f"{credit}_ratio_to_{SWEEP_AGENTS[0]}"] = [m / ms[0] for m in ms]
    return res


def print_sweep(res: dict) -> None:
    """The agent sweep as a table."""
    print(f"agent sweep on {res['scenario']}: B = {res['batched_envs']}, K = {res['max_peers']}, replay cold")
    print(f"{'agents':>8}{'ms/agent-frame':>16}{'x 5 agents':>12}{'+ option credit':>17}{'x 5 agents':>12}")
    for k, n in enumerate(res["agents"]):
        print(
            f"{n:>8}{res['cold_ms_per_agent_frame'][k]:>16.2f}{res['cold_ratio_to_5'][k]:>12.2f}"
            f"{res['option_credit_ms_per_agent_frame'][k]:>17.2f}{res['option_credit_ratio_to_5'][k]:>12.2f}"
        )
    n = res["agents"][-1]
    rss, rss_credit = res[f"cold_rss_mb_at_{n}"], res[f"option_credit_rss_mb_at_{n}"]
    print(f"RSS at {n} agents: {rss:.0f} MB, with option credit {rss_credit:.0f} MB")


def torchrl_steps_per_s(scenario: str, num_envs: int, seconds: float, seed: int) -> float:
    """Frames/s of the native torchrl env (same B, replay cold, random actions, torchrl's partial resets)."""
    import torch

    from hydracollab_env.envs.torchrl_env import GROUP as G

    env = hc.torchrl_env(scenario, num_envs, seed=seed, **with_set(COLD))
    td = env.reset()
    rng = np.random.default_rng(seed)
    spec = env.full_action_spec[G, "action"]
    shapes = spec["request"].shape, spec["regions"].shape
    busy, frames = 0.0, 0
    while busy < seconds:
        req, reg = batched_actions(*shapes, rng)
        td[G, "action", "request"] = torch.from_numpy(req)
        td[G, "action", "regions"] = torch.from_numpy(reg)
        t0 = time.perf_counter()
        _, td = env.step_and_maybe_reset(td)
        busy += time.perf_counter() - t0
        frames += num_envs
    return frames / busy


def gymnasium_vec_steps_per_s(scenario: str, num_envs: int, seconds: float, seed: int, sync: bool) -> float:
    """Scene-frames/s of ``gymnasium.make_vec`` (the batched core, one ego a scene) or, with `sync`, of
    Gymnasium's ``SyncVectorEnv`` of `num_envs` ``gymnasium.make`` copies (replay cold, random ego
    actions, the others Where2comm)."""
    import gymnasium
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    gid = next(g for g, s in hc.GYMNASIUM_IDS.items() if s == scenario)
    over = with_set(COLD)
    if sync:
        envs = SyncVectorEnv(
            [lambda: gymnasium.make(gid, **over) for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP
        )
    else:
        envs = gymnasium.make_vec(gid, num_envs=num_envs, **over)
    envs.reset(seed=seed)
    envs.action_space.seed(seed)
    acts = [envs.action_space.sample() for _ in range(4)]
    for k in range(2):  # warm-up
        envs.step(acts[k])
    busy, frames, k = 0.0, 0, 0
    while busy < seconds:
        t0 = time.perf_counter()
        envs.step(acts[k % 4])
        busy += time.perf_counter() - t0
        frames, k = frames + num_envs, k + 1
    return frames / busy


def gymnasium_options_steps_per_s(scenario: str, seconds: float, seed: int) -> float:
    """Steps/s of one ``gymnasium.make(id, actions="options")`` ego env (replay cold, random options)."""
    import gymnasium

    gid = next(g for g, s in hc.GYMNASIUM_IDS.items() if s == scenario)
    env = gymnasium.make(gid, actions="options", **with_set(COLD))
    env.reset(seed=seed)
    env.action_space.seed(seed)
    busy, frames = 0.0, 0
    while busy < seconds:
        a = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
        busy += time.perf_counter() - t0
        frames += 1
    return frames / busy


def sb3_ppo_steps_per_s(scenario: str, seconds: float, seed: int, pooled: bool) -> float:
    """Env steps/s of SB3's PPO learning (rollouts of 256 steps plus its update, its defaults otherwise)
    on the options ego env: ``examples/sb3_ppo_ego.py``'s model (`pooled`) or SB3's default extractor;
    the first rollout and update (warm-up) are not counted. NaN without stable-baselines3."""
    try:
        import gymnasium
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        return float("nan")
    import importlib.util

    spec = importlib.util.spec_from_file_location("sb3_ppo_ego", ROOT / "examples" / "sb3_ppo_ego.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    gid = next(g for g, s in hc.GYMNASIUM_IDS.items() if s == scenario)
    env = gymnasium.make(gid, actions="options", **with_set(COLD))
    n_steps = 256
    if pooled:
        model = example.make_model(env, seed, n_steps=n_steps)
    else:
        model = PPO("MultiInputPolicy", env, n_steps=n_steps, seed=seed, verbose=0)
    model.learn(n_steps)  # warm-up
    busy, steps = 0.0, 0
    while busy < seconds:
        t0 = time.perf_counter()
        model.learn(n_steps, reset_num_timesteps=False)
        busy += time.perf_counter() - t0
        steps += n_steps
    return steps / busy


def pettingzoo_wrapper_steps_per_s(scenario: str, seconds: float, seed: int) -> float:
    """Frames/s of torchrl's PettingZooWrapper on one env (replay cold, random actions from its spec)."""
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.libs.pettingzoo import MarlGroupMapType

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(
            env=hc.parallel_env(scenario, **with_set(COLD)),
            group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
            use_mask=False,
            seed=seed,
        )
    td = env.reset()
    busy, frames = 0.0, 0
    while busy < seconds:
        td = env.rand_action(td)
        t0 = time.perf_counter()
        _, td = env.step_and_maybe_reset(td)
        busy += time.perf_counter() - t0
        frames += 1
    return frames / busy


def train_frames_per_s(scenario: str, seconds: float, seed: int) -> float:
    """Frames/s of train.py's learner (its defaults; the test split's bank, already built): collection
    plus PPO update, no evaluation; the first iteration (warm-up) is not counted."""
    import torch
    from train import build_learner, check_args

    args = check_args(["--scenario", scenario, "--seed", str(seed)] + [f"--set={s}" for s in SET_ITEMS])
    torch.set_num_threads(max(1, min(args.threads, os.cpu_count() or 1)))
    torch.manual_seed(seed)
    learner = build_learner(args, "test", args.gamma[0])
    busy, frames, t_iter = 0.0, 0, time.perf_counter()
    for k, batch in enumerate(learner.collector(args, 10**9)):
        batch, _ = learner.update(batch, args)
        now = time.perf_counter()
        if k:
            busy, frames = busy + now - t_iter, frames + batch.numel()
        t_iter = now
        if busy >= seconds:
            break
    return frames / busy


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item (merged with each measure's own settings) checked
    before any measurement (exit 2 naming it)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=finite_at_least(0.01), default=10.0, help="time per measurement (s)")
    ap.add_argument("--scenario", default=None, help=SCENARIO_HELP + " (default: v2xr; v2xr_dense with --agent-sweep)")
    ap.add_argument("--agent-sweep", action="store_true", help="only the cost per agent-frame at 5 to 32 agents")
    ap.add_argument("--seed", type=seed_value, default=0, help="seed of the episodes and the random actions")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--batched-envs", type=count(1), default=16, help="sub-envs B of the batched measures")
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if args.seconds > 3600:  # a measure is a rate: an hour each is already 12 hours of bench
        ap.error(f"--seconds {args.seconds:g}: expected 0.01..3600")
    if args.batched_envs > 256:  # B scenes' maps are ~1 MB a scene-frame on v2xr: 256 is a few GB
        ap.error(f"--batched-envs {args.batched_envs}: expected 1..256")
    if args.scenario is None:
        args.scenario = "v2xr_dense" if args.agent_sweep else "v2xr"
    set_overrides(ap, args.set, args.scenario)  # a bad item stops here, before any measurement
    cases = [COLD, *({**COLD, **o} for o in BATCHED_CASES.values())]
    if args.agent_sweep:  # the sweep sets the crowd itself: a --set of its keys would report another one
        refuse_owned(ap, args.set, AGENT_SWEEP_KEYS)
        credit = {"reward": {"option_credit": True}}
        cases = [merge_overrides(COLD, {**sweep_overrides(n), **c}) for n in SWEEP_AGENTS for c in ({}, credit)]
    for over in cases:  # and merged with each measure's own
        set_overrides(ap, args.set, args.scenario, base=over)
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    SET_ITEMS.extend(args.set)
    if args.agent_sweep:
        res = agent_sweep(args.scenario, args.seconds, args.seed)
        print(json.dumps(res)) if args.json else print_sweep(res)
        return
    replay_env = hc.parallel_env(args.scenario, **with_set({"scene": {"mode": "replay", "split": "test"}}))
    rng = np.random.default_rng(args.seed)
    for k in range(replay_env.n_episodes):  # builds / loads the bank and fills the memo, untimed
        replay_env.reset(seed=args.seed, options={"episode": k})
        while replay_env.agents:
            replay_env.step(random_actions(replay_env, rng))
    replay = env_steps_per_s(replay_env, args.seconds, args.seed)
    cold_env = hc.parallel_env(args.scenario, **with_set(COLD))
    cold = env_steps_per_s(cold_env, args.seconds, args.seed)
    store = PerceptionStore.path_for(cold_env.config, "test")
    res = {
        "scenario": args.scenario,
        "replay_steps_per_s": replay,
        "replay_cold_steps_per_s": cold,
        "perception_store_mb": store.stat().st_size / 1e6 if store.exists() else float("nan"),
    }
    del replay_env, cold_env  # the memo's frames out of the way of the live measurement
    res.update(live_vs_road(args.scenario, args.seconds, args.seed))
    batched, rss = batched_steps_per_s(args.scenario, args.batched_envs, args.seconds, args.seed)
    res.update(batched_envs=args.batched_envs, batched_steps_per_s=batched, batched_rss_mb=rss)
    for key, over in BATCHED_CASES.items():
        res[key] = batched_steps_per_s(args.scenario, args.batched_envs, args.seconds, args.seed, over)[0]
    res.update(
        torchrl_steps_per_s=torchrl_steps_per_s(args.scenario, args.batched_envs, args.seconds, args.seed),
        pettingzoo_wrapper_steps_per_s=pettingzoo_wrapper_steps_per_s(args.scenario, args.seconds, args.seed),
        gymnasium_make_vec_steps_per_s=gymnasium_vec_steps_per_s(args.scenario, 8, args.seconds, args.seed, False),
        gymnasium_sync_vec_steps_per_s=gymnasium_vec_steps_per_s(args.scenario, 8, args.seconds, args.seed, True),
        train_frames_per_s=train_frames_per_s(args.scenario, args.seconds, args.seed),
        gymnasium_options_steps_per_s=gymnasium_options_steps_per_s(args.scenario, args.seconds, args.seed),
        sb3_ppo_options_steps_per_s=sb3_ppo_steps_per_s(args.scenario, args.seconds, args.seed, pooled=True),
        sb3_ppo_flatten_steps_per_s=sb3_ppo_steps_per_s(args.scenario, args.seconds, args.seed, pooled=False),
    )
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
    rows += (
        (f"vector env, B = {res['batched_envs']}, replay (cold)", "batched_steps_per_s"),
        (f"vector env + peer credit, B = {res['batched_envs']}", "peer_credit_steps_per_s"),
        (f"vector env + option credit, B = {res['batched_envs']}", "option_credit_steps_per_s"),
        (f"vector env + option credit, 3 Mbps, B = {res['batched_envs']}", "channel_option_credit_steps_per_s"),
        (f"vector env, shared 6 Mbps, B = {res['batched_envs']}", "shared_channel_steps_per_s"),
        (f"vector env + link effects, B = {res['batched_envs']}", "link_effects_steps_per_s"),
        (f"vector env, world v2, B = {res['batched_envs']}", "v2_steps_per_s"),
        (f"vector env, world v2 + option credit, B = {res['batched_envs']}", "v2_option_credit_steps_per_s"),
        (f"torchrl_env, B = {res['batched_envs']}, replay (cold)", "torchrl_steps_per_s"),
        ("PettingZooWrapper, one env, replay (cold)", "pettingzoo_wrapper_steps_per_s"),
        ("gymnasium.make_vec, B = 8, one ego a scene", "gymnasium_make_vec_steps_per_s"),
        ("SyncVectorEnv of 8 gymnasium.make", "gymnasium_sync_vec_steps_per_s"),
        ("train.py learner (collect + PPO update)", "train_frames_per_s"),
        ("gymnasium.make, actions=options, random", "gymnasium_options_steps_per_s"),
        ("SB3 PPO on it, maps pooled (example)", "sb3_ppo_options_steps_per_s"),
        ("SB3 PPO on it, SB3's default extractor", "sb3_ppo_flatten_steps_per_s"),
    )
    for name, key in rows:
        print(f"{name:<42}{res[key]:>10.1f}{1000 / res[key]:>10.2f}")
    cold = res["replay_cold_steps_per_s"]
    print(
        f"batched / single cold: {res['batched_steps_per_s'] / cold:.2f}x, torchrl / batched: "
        f"{res['torchrl_steps_per_s'] / res['batched_steps_per_s']:.2f}x, train / single cold: "
        f"{res['train_frames_per_s'] / cold:.2f}x; batched RSS {res['batched_rss_mb']:.0f} MB; peer credit costs "
        f"{res['batched_steps_per_s'] / res['peer_credit_steps_per_s']:.2f}x a batched step; a shared channel "
        f"{res['batched_steps_per_s'] / res['shared_channel_steps_per_s']:.2f}x, link effects "
        f"{res['batched_steps_per_s'] / res['link_effects_steps_per_s']:.2f}x, world v2 "
        f"{res['batched_steps_per_s'] / res['v2_steps_per_s']:.2f}x (its option credit "
        f"{res['option_credit_steps_per_s'] / res['v2_option_credit_steps_per_s']:.2f}x v1's); "
        "make_vec / SyncVectorEnv: "
        f"{res['gymnasium_make_vec_steps_per_s'] / res['gymnasium_sync_vec_steps_per_s']:.2f}x"
    )
    print(
        f"live step cost / raw road step cost: {res['live_cost_ratio']:.2f}x  "
        f"({res['vehicles']:.0f} vehicles on average, same {res['episodes']} scenes in turn)"
    )
    print(
        f"live reset (highway-env reset + scene setup, not in the step cost): {res['live_reset_ms']:.0f} ms per episode"
    )
    print(f"stored perception of the test split's bank: {res['perception_store_mb']:.1f} MB on disk")


if __name__ == "__main__":
    main()
