#!/usr/bin/env python
"""The paper's experiments on every preset's test split: Markdown tables and PNGs.

    python scripts/paper_tables.py --quick --out out/paper     # < 10 min on 2 cores
    python scripts/paper_tables.py --out out/paper_full        # every test episode, finer sweeps

Writes into --out:

- rows.csv: every evaluated point (table, preset, setting, policy, param, the
  headline AP, all APs and selection rates as JSON, bytes, Comm); one row per
  point, the file rewritten atomically as each finishes; rerunning resumes;
- tables.md: the claims per preset (each of the paper's headline claims, the numbers, holds or
  fails; the front claims read HydraCollab's AP at x % of Where2comm's bytes off its own lambda
  sweep, linear in AP over log-bytes, against Where2comm at lambda = 0.3);
  Tables I-III (method comparison per preset, with Lowerbound =
  no_comm and Upperbound = everything everywhere), Table IV (heterogeneous: each
  agent restricted to lidar-only, then radar-only, in turn; the ego's AP@0.7),
  Table V (sensor gating x adaptive collaboration, and the gate-type rows with
  selection rates, and what the gate chose per weather, peer distance band and agent kind),
  the weather table (fixed gates under clear / rain / fog), the conditions table (fixed
  lidar, radar and lidar+radar on the adaptive masks per weather and lidar condition, under
  the trained and the matched fusion calibration), and
  the gate's computation (parameters, FLOPs, CPU time per frame);
- gate_v2xr.png (paper Fig. 7): one v2xr frame: the ego's and a peer's confidence maps per
  type, the learned gate's choice per peer, the ego's fused detections with it and with each
  fixed gate;
- lambda_<preset>.png: the lambda sweep (paper Fig. 6): headline AP and Comm
  (log2) against lambda for the adaptive rule, Where2comm and the learned gate
  (its cells come from the adaptive masks at that lambda).

``--ray local|auto|ADDRESS`` runs one Ray task per job (``scripts/task_runner.py``): the same
rows and numbers as the serial run, in the same order.

The headline AP is AP@0.7 (IoU) on the V2X presets and the distance-matched mAP
on ``uav``. The learned gate appears wherever a checkpoint is shipped under
``agents/checkpoints/<preset>/``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from cli import (
    add_bootstrap_argument,
    add_progress_argument,
    add_set_argument,
    bootstrap_of,
    count,
    merge_overrides,
    read_rows,
    set_overrides,
)
from run_folder import claim, record_run
from task_runner import RAY_HELP, ray_address, row_writer, run_tasks

import baselines
from baselines.hydracollab_rule import preset_params
from baselines.protocol import LAMBDAS_FULL, LAMBDAS_QUICK
from hydracollab_env.atomic import atomic_write, atomic_write_text
from hydracollab_env.bootstrap import EpisodeFrames, fmt_interval, joint_verdict, verdict
from hydracollab_env.config import WEATHERS
from hydracollab_env.decision.layout import peer_mask
from hydracollab_env.evaluation import distance_band, evaluate, replay_overrides
from hydracollab_env.experiments.fronts import ap_at_bytes
from hydracollab_env.experiments.rows import INTERVAL_NOTE, LABELS, RowSamples, gate_label, param_key, short
from hydracollab_env.experiments.runner import cached_env
from hydracollab_env.reward.metrics import metric_names
from hydracollab_env.scenarios import PAPER_PRESETS, make_config
from hydracollab_env.world.weather import episode_weather

COLUMNS = [
    "table",
    "preset",
    "setting",
    "policy",
    "param",
    "headline",
    "aps",
    "bytes_per_frame",
    "comm_log2",
    "selection",
    "frames",
    "selection_context",
]
CONTEXTS = ("weather", "distance_band", "peer_kind", "receiver_kind")  # the gate's selection tables
EGO = "cav_0"  # the receiver of the heterogeneous table
HETERO_PRESETS = ("v2xr", "v2x_radar")
WEATHER_PRESET = "v2xr"
FIGURE_PRESET, FIGURE_FILE = "v2xr", "gate_v2xr.png"  # Fig. 7


@dataclass(frozen=True)
class Job:
    """One evaluation: `policy(params)` on `preset` with config `overrides`, AP pooled over `receivers`."""

    table: str
    preset: str
    setting: str  # a label of the overrides, part of the row key
    policy: str
    params: dict = field(default_factory=dict)
    overrides: dict = field(default_factory=dict)
    receivers: tuple | None = None

    @property
    def key(self) -> tuple:
        return (self.table, self.preset, self.setting, self.policy, param_key(self.params))


def checkpoints(preset: str) -> list:
    """The preset's shipped paper gates (types on the adaptive masks, no link inputs; independent links):
    the gates the paper's tables are about. Gates that pick the collaboration mode join pareto.py's sweeps."""
    from agents import checkpoint as ckpt

    names = [p["checkpoint"] for p in baselines.policy_class("csa_gate").pareto_points((), True, scenario=preset)]
    cfgs = {n: ckpt.load(n)[0].cfg for n in names}
    return [n for n in names if cfgs[n].options == "types" and not cfgs[n].link]


def gate_lambda(preset: str) -> float:
    """The lambda the preset's default learned gate was trained with (0.3 without a shipped gate): Table V
    and the gate-type rows run every row at it, so the gate's rivals share its cells."""
    from agents import checkpoint as ckpt

    names = checkpoints(preset)
    return float(ckpt.load(names[0])[1].get("threshold", 0.3)) if names else 0.3


def rule(preset: str, threshold: float = 0.3, **kw) -> dict:
    """The adaptive rule's parameters on `preset` (its gate top-k)."""
    return {"threshold": threshold, **preset_params(preset), **kw}


def jobs_of(presets: list, quick: bool) -> list:
    jobs = []
    lambdas = LAMBDAS_QUICK if quick else LAMBDAS_FULL
    for pre in presets:
        cfg = make_config(pre)
        gates = [("csa_gate", {"checkpoint": c}) for c in checkpoints(pre)]
        methods = [
            ("no_comm", {}),
            ("late_only", {}),
            ("who2com", {}),
            ("when2com", {}),
            ("where2comm", {"threshold": 0.3}),
            ("hydracollab_rule", rule(pre)),
        ]
        jobs += [Job("methods", pre, "-", n, p) for n, p in methods + gates + [("upper_bound", {})]]
        # Table V: sensor gating = the learned gate (the preset's default), every row at the gate's own
        # lambda (as the paper runs its ablation at one lambda); the crisp rule's gate follows as a
        # labelled extra row pair
        lam = gate_lambda(pre)
        learned = [("csa_gate", {"checkpoint": c, "threshold": lam}) for c in checkpoints(pre)[:1]]
        for adaptive in (False, True):
            jobs.append(Job("ablation", pre, "-", "hydracollab_rule", rule(pre, lam, gate=False, adaptive=adaptive)))
        for name, params in learned:
            for cells in ("where2comm", "adaptive"):
                jobs.append(Job("ablation", pre, "-", name, {**params, "cells": cells}))
        for adaptive in (False, True):
            jobs.append(Job("ablation", pre, "-", "hydracollab_rule", rule(pre, lam, gate=True, adaptive=adaptive)))
        adaptive = {"cells": "adaptive", "threshold": lam}  # the same cells as the rule and the learned gate
        gate_types = (
            [("fixed_gate", {"type": t, "threshold": lam}) for t in cfg.feature_types]
            + [("random_gate", {"threshold": lam})]
            + [("fixed_gate", {"type": t, **adaptive}) for t in cfg.feature_types]
            + [("random_gate", adaptive), ("hydracollab_rule", rule(pre, lam))]
            + [(n, {**p, "threshold": lam}) for n, p in gates]
            + [("type_oracle", {"gamma": 1.0, "threshold": lam})]
        )
        jobs += [Job("gate_type", pre, "-", n, p) for n, p in gate_types]
        for swept in lambdas:  # not `lam`: the conditions jobs below run at the gate's lambda
            jobs.append(Job("lambda", pre, "-", "hydracollab_rule", rule(pre, swept)))
            jobs.append(Job("lambda", pre, "-", "where2comm", {"threshold": swept}))
            jobs += [Job("lambda", pre, "-", n, {**p, "threshold": swept}) for n, p in gates[:1]]
        if pre in HETERO_PRESETS:
            hetero = [("hydracollab_rule", rule(pre))] + ([] if quick else gates[:1])
            for name, params in hetero:
                jobs.append(Job("hetero", pre, "all full", name, params, receivers=(EGO,)))
                for agent in cfg.agents.names:
                    for sensor in ("lidar", "radar"):
                        over = {"agents": {"per_agent_suites": {agent: [sensor]}}}
                        jobs.append(Job("hetero", pre, f"{agent} {sensor}-only", name, params, over, (EGO,)))
        if pre == WEATHER_PRESET:
            jobs += condition_jobs(pre, cfg, lam)
            for w in WEATHERS:
                for name, params in [("fixed_gate", {"type": t}) for t in cfg.feature_types] + [
                    ("hydracollab_rule", rule(pre))
                ]:
                    jobs.append(Job("weather", pre, w, name, params, {"scene": {"weather": w}}))
    return jobs


CONDITION_WEATHERS = ("clear", "fog", "snow")  # V2X-R's conditions
LIDAR_CONDITIONS = {"healthy": 0.0, "degraded": 1.0}  # every agent's lidar cover clean, or soiled / iced


def condition_setting(calibration: str, weather: str, lidar: str) -> str:
    return f"{calibration} {weather} {lidar}"


def condition_jobs(pre: str, cfg, lam: float) -> list:
    """Fixed single-sensor and fused gates on the adaptive masks at the gate's lambda, one weather and one
    lidar condition at a time, under the fusion a deployed detector has (``bev.calibration = "trained"``)
    and under the oracle fusion that knows both (``"matched"``)."""
    jobs = []
    for cal in ("trained", "matched"):
        for w in CONDITION_WEATHERS:
            for lidar, prob in LIDAR_CONDITIONS.items():
                over = {
                    "bev": {"calibration": cal},
                    "scene": {"weather": w},
                    "sensors": {"lidar": {"degraded_prob": prob}},
                }
                for t in cfg.feature_types:
                    params = {"type": t, "cells": "adaptive", "threshold": lam}
                    jobs.append(Job("conditions", pre, condition_setting(cal, w, lidar), "fixed_gate", params, over))
    return jobs


class Envs:
    """The replay env of a preset and a job's overrides laid over the run's `base` (``experiments.runner``:
    one per settings in a process, built on first use)."""

    def __init__(self, base: dict):
        self.base = base

    def get(self, preset: str, overrides: dict):
        return cached_env(preset, merge_overrides(self.base, overrides))


def job_row(task: dict) -> tuple[dict, EpisodeFrames]:
    """One job (``task``: job, base overrides, episodes) -> its rows.csv row and pooled frames."""
    return run_job(Envs(task["base"]), task["job"], task["episodes"])


def run_job(envs: Envs, job: Job, episodes: int) -> tuple[dict, EpisodeFrames]:
    env = envs.get(job.preset, job.overrides)
    n = min(episodes, env.n_episodes)
    r = evaluate(
        env,
        baselines.make_for(env, job.policy, **job.params),
        n,
        receivers=list(job.receivers) if job.receivers else None,
    )
    table, preset, setting, policy, param = job.key
    row = {
        "table": table, "preset": preset, "setting": setting, "policy": policy, "param": param,
        "headline": f"{r.headline:.6f}", "aps": json.dumps({k: round(v, 6) for k, v in r.named.items()}),
        "bytes_per_frame": f"{r.bytes_per_frame:.6f}", "comm_log2": f"{r.comm_log2:.6f}",
        "selection": json.dumps({k: round(v, 6) for k, v in r.selection.items()}), "frames": str(r.frames),
        "selection_context": json.dumps(
            {c: {v: {o: round(x, 6) for o, x in opts.items()} for v, opts in r.selection_by(c).items()}
             for c in CONTEXTS}
        ),
    }  # fmt: skip
    return row, r.episode_frames


def frames_path(out: Path, row: dict) -> Path:
    """Where a row's pooled frames (its bootstrap input) are kept."""
    key = "\x1f".join(row[k] for k in COLUMNS[:5])
    return out / "frames" / f"{row['table']}__{row['preset']}__{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"


def mean_distance_to_ego(env, episodes: int) -> dict:
    """Mean distance (m) of each agent to the ego over the episodes' frames."""
    ego = env.possible_agents.index(EGO)
    sums, n = np.zeros(len(env.possible_agents)), 0
    silent = baselines.make_for(env, "no_comm")
    for k in range(min(episodes, env.n_episodes)):
        obs, _ = env.reset(seed=k, options={"episode": k})
        while env.agents:
            pose = env.frame.agent_pose[:, :2]
            sums += np.hypot(*(pose - pose[ego]).T)
            n += 1
            obs, *_ = env.step(silent.act(obs))
    return {a: float(sums[i] / max(n, 1)) for i, a in enumerate(env.possible_agents)}


def option_gains(envs: Envs, preset: str, calibration: str, episodes: int) -> dict:
    """Per live-slot decision, every type's counterfactual gain (``reward.option_credit``: the
    receiver's frame headline AP with that slot sending that type on its adaptive-mask cells at the
    gate's lambda, minus with nothing from it; the other slots as the fixed fused gate has them),
    pooled by context: {(weather,) or (weather, distance band): (decisions, mean gain per type (T,),
    share of decisions where each type gains strictly more than every other (T,))}."""
    lam = gate_lambda(preset)
    env = envs.get(
        preset,
        {"bev": {"calibration": calibration}, "reward": {"option_credit": True, "iou": 0.7, "option_threshold": lam}},
    )
    u = env.unwrapped
    types = list(u.config.feature_types)
    fused = fused_type(types)
    policy = baselines.make_for(env, "fixed_gate", type=fused, cells="adaptive", threshold=lam)
    gains: dict = {}
    for k in range(min(episodes, env.n_episodes)):
        obs, _ = env.reset(seed=k, options={"episode": k})
        weather = episode_weather(u.config.scene, u.frame_state.frame.episode_seed)
        while env.agents:
            live = {a: peer_mask(obs[a]) for a in env.agents}
            state = u.frame_state
            pose = state.frame.agent_pose
            obs, _, _, _, info = env.step(policy.act(obs))
            for i, a in enumerate(u.possible_agents):
                for p in np.nonzero(live[a])[0]:
                    j = state.geometry.slots[i][p]
                    band = distance_band(float(np.hypot(*(pose[i, :2] - pose[j, :2]))))
                    g = info[a]["option_gain"][p, : len(types)]
                    for key in ((weather,), (weather, band)):
                        gains.setdefault(key, []).append(g)
    out = {}
    for key, g in gains.items():
        g = np.asarray(g)
        others = np.stack([np.delete(g, k, axis=1).max(axis=1) for k in range(len(types))], axis=1)
        out[key] = (len(g), g.mean(axis=0), (g > others).mean(axis=0))
    return out


def gate_computation(envs: Envs, presets: list) -> list:
    """(preset, T, P, H, W, top-k, params, MFLOPs per frame, ms per frame) of the CSA gate."""
    import torch

    from agents.csa_gate import CSAGate, GateConfig, example_inputs, flops_per_frame, parameter_count

    out = []
    for pre in presets:
        env = envs.get(pre, {})
        gc = GateConfig.for_env(env)
        model = CSAGate(gc).eval()
        n_agents = len(env.possible_agents)
        x = example_inputs(gc, n_agents)
        with torch.no_grad():
            model(*x)
            t0 = time.perf_counter()
            for _ in range(10):
                model(*x)
            ms = (time.perf_counter() - t0) / 10 * 1e3
        out.append(
            (
                pre,
                gc.n_types,
                gc.n_peers,
                gc.height,
                gc.width,
                gc.top_k,
                parameter_count(model),
                flops_per_frame(model, n_agents) / 1e6,
                ms,
            )
        )
    return out


# ---------------------------------------------------------------- tables


def _label(r: dict) -> str:
    return LABELS.get(r["policy"], r["policy"])


def _sel(r: dict) -> dict:
    return json.loads(r["selection"])


def _aps(r: dict) -> dict:
    return json.loads(r["aps"])


def _head(preset: str) -> str:
    return make_config(preset).headline_metric.upper().replace("MAP", "mAP")


def ci_of(samples: RowSamples | None, r: dict) -> str:
    """The row's headline AP's 95 % interval ("-" without its frames)."""
    return "-" if samples is None else samples.ci(r, make_config(r["preset"]).headline_metric)


def methods_table(rows: list, preset: str, number: str, samples: RowSamples | None = None) -> list:
    names = metric_names(make_config(preset).metric)
    out = [
        f"### Table {number}: {preset} method comparison",
        "",
        "| Method | param | "
        + " | ".join(n.upper().replace("MAP", "mAP") for n in names)
        + f" | {_head(preset)} 95 % CI | bytes/frame | Comm (log2) |",
        "|---|---|" + "---|" * (len(names) + 3),
    ]
    for r in rows:
        aps = _aps(r)
        out.append(
            f"| {_label(r)} | {short(r['param'])} | "
            + " | ".join(f"{aps[n]:.3f}" for n in names)
            + f" | {ci_of(samples, r)} | {float(r['bytes_per_frame']):.0f} | {float(r['comm_log2']):.2f} |"
        )
    return out + [""]


def hetero_table(rows: list, preset: str, distance: dict) -> list:
    out = [f"### Table IV: {preset} heterogeneous suites (ego {EGO}'s AP@0.7; each agent restricted in turn)", ""]
    policies = list(dict.fromkeys((r["policy"], r["param"]) for r in rows))
    out += [
        "| restricted agent | suite | distance to ego (m) | "
        + " | ".join(f"{p} {short(q)}" for p, q in policies)
        + " | bytes/frame (first) |",
        "|---|---|---|" + "---|" * (len(policies) + 1),
    ]
    settings = list(dict.fromkeys(r["setting"] for r in rows))
    for s in settings:
        cells = {(r["policy"], r["param"]): r for r in rows if r["setting"] == s}
        agent, suite = (s.split(" ", 1) + [""])[:2] if s != "all full" else ("-", "all full")
        dist = f"{distance[agent]:.1f}" if agent in distance else "-"
        vals = " | ".join(f"{float(cells[p]['headline']):.3f}" if p in cells else "-" for p in policies)
        first = cells.get(policies[0])
        out.append(
            f"| {agent} | {suite} | {dist} | {vals} | {float(first['bytes_per_frame']):.0f} |"
            if first
            else f"| {agent} | {suite} | {dist} | {vals} | - |"
        )
    return out + [""]


def ablation_table(rows: list, gate_rows: list, preset: str, samples: RowSamples | None = None) -> list:
    """Table V and the gate-type rows; each row's headline AP with its 95 % interval and its paired
    difference (with interval) from Table V's baseline / from the best fixed gate on the adaptive masks."""
    h = _head(preset)
    judge = Judge(preset, samples)

    def minus(r: dict, ref: dict | None) -> str:
        if ref is None:
            return "-"
        point = float(r["headline"]) - float(ref["headline"])
        ci, _ = judge.judge(point, judge.draws([r, ref], lambda x, y: x["ap"] - y["ap"]))
        return f"{point:+.4f}{ci}"

    out = [
        f"### Table V: {preset} ablation (lambda = {gate_lambda(preset)} for every row: the learned gate's)",
        "",
        "Sensor gating is the learned gate (the preset's default shipped gate); without it, every peer's",
        "fused type (Where2comm's choice). The crisp rule's gate is the extra pair at the end.",
        "",
        f"| sensor gating | adaptive collaboration | {h} | 95 % CI | - baseline (95 % CI) | Comm (log2) |",
        "|---|---|---|---|---|---|",
    ]
    base = rows[0] if rows else None  # the first row: no gating, no adaptive collaboration
    for r in rows:
        prm = dict(p.split("=", 1) for p in r["param"].split(","))
        if r["policy"] == "csa_gate":
            gate, adaptive = "yes (learned gate)", "yes" if prm.get("cells") == "adaptive" else "no"
        else:
            on = prm.get("gate", "True") == "True"
            gate = "yes (crisp rule, extra)" if on else "no"
            adaptive = "yes" if prm.get("adaptive", "True") == "True" else "no"
        out.append(
            f"| {gate} | {adaptive} | {float(r['headline']):.3f} | {ci_of(samples, r)} | "
            f"{'-' if r is base else minus(r, base)} | {float(r['comm_log2']):.2f} |"
        )
    types = list(make_config(preset).feature_types)
    out += [
        "",
        "Gate types (fixed and random gates take Where2comm's cells, or the adaptive masks where stated, "
        "as the rule and the learned gate do):",
        "",
    ]
    fixed = [r for r in gate_rows if r["policy"] == "fixed_gate" and _param(r).get("cells") == "adaptive"]
    best_fixed = max(fixed, key=lambda r: float(r["headline"])) if fixed else None
    ref = f"best fixed gate on the adaptive masks ({gate_label(best_fixed['param'])})" if best_fixed else "-"
    out += [
        f"| gate | {h} | 95 % CI | - {ref} (95 % CI) | Comm (log2) | " + " | ".join(f"sel {t}" for t in types) + " |",
        "|---|---|---|---|---|" + "---|" * len(types),
    ]
    for r in gate_rows:
        label = {
            "fixed_gate": f"fixed: {gate_label(r['param'])}",
            "random_gate": gate_label(r["param"]),
            "type_oracle": f"type_oracle {short(r['param'])} (privileged: per-frame best type, adaptive masks)",
        }.get(r["policy"], f"{r['policy']} {short(r['param'])}")
        sel = _sel(r)
        out.append(
            f"| {label} | {float(r['headline']):.3f} | {ci_of(samples, r)} | "
            f"{'-' if r is best_fixed else minus(r, best_fixed)} | {float(r['comm_log2']):.2f} | "
            + " | ".join(f"{sel[t]:.2f}" for t in types)
            + " |"
        )
    return out + [""]


def weather_table(rows: list, preset: str) -> list:
    out = [f"### Weather: {preset} AP@0.7 per gate (fixed gates by Where2comm's cells, lambda = 0.3)", ""]
    gates = list(dict.fromkeys((r["policy"], r["param"]) for r in rows))
    out += [
        "| weather | "
        + " | ".join(
            f"{p.replace('fixed_gate', 'fixed')} {q.replace('type=', '')}".replace(
                "hydracollab_rule threshold=0.3", "hydracollab_rule"
            )
            for p, q in gates
        )
        + " | best fixed gate |",
        "|---|" + "---|" * (len(gates) + 1),
    ]
    for w in WEATHERS:
        cells = {(r["policy"], r["param"]): r for r in rows if r["setting"] == w}
        if not cells:
            continue
        fixed = {q.replace("type=", ""): float(r["headline"]) for (p, q), r in cells.items() if p == "fixed_gate"}
        best = max(fixed, key=fixed.get) if fixed else "-"
        out.append(
            f"| {w} | "
            + " | ".join(f"{float(cells[g]['headline']):.3f}" if g in cells else "-" for g in gates)
            + f" | {best} |"
        )
    return out + [""]


def fused_type(types: list) -> str:
    """The feature type fusing the most sensors (lidar+radar; the first camera on uav)."""
    return max(types, key=lambda t: len(t.split("+")))


def conditions_table(rows: list, preset: str) -> list:
    """Fixed lidar, radar and lidar+radar on the same (adaptive-mask) cells per weather and lidar
    condition, under both calibrations of the fusion; the margin of the best single sensor over the fused."""
    if not rows:
        return []
    types = list(make_config(preset).feature_types)
    fused = fused_type(types)
    out = [
        f"### Conditions: {preset} fixed gates on the adaptive masks, one weather and one lidar condition at a time",
        "",
        "`trained`: the fusion weights each view by the precision a detector trained on the preset's mix has "
        "learned (healthy sensors); `matched`: by the episode's true weather and lidar condition (an oracle).",
        "",
        "| calibration | weather | lidars | " + " | ".join(f"{_head(preset)} {t}" for t in types)
        + f" | best single - {fused} |",
        "|---|---|---|" + "---|" * (len(types) + 1),
    ]  # fmt: skip
    for setting in dict.fromkeys(r["setting"] for r in rows):
        cells = {_param(r)["type"]: float(r["headline"]) for r in rows if r["setting"] == setting}
        single = max(v for t, v in cells.items() if t != fused)
        cal, weather, lidar = setting.split(" ")
        out.append(
            f"| {cal} | {weather} | {lidar} | "
            + " | ".join(f"{cells[t]:.3f}" if t in cells else "-" for t in types)
            + f" | {single - cells.get(fused, np.nan):+.3f} |"
        )
    return out + [""]


def option_gain_table(gains: dict, preset: str) -> list:
    """The per-decision gains of :func:`option_gains`, per calibration and context."""
    if not gains:
        return []
    types = list(make_config(preset).feature_types)
    fused = fused_type(types)
    out = [
        f"### Per decision: {preset} gain of each type from one peer slot (frame AP@0.7 with it minus without it)",
        "",
        f"The other slots send {fused} on the adaptive masks; every live slot of every receiver-frame is one "
        "decision; 'best' is the share of decisions where that type gains strictly more than every other.",
        "",
        "| calibration | context | decisions | " + " | ".join(f"gain {t}" for t in types)
        + f" | best single - {fused} | " + " | ".join(f"best {t}" for t in types) + " |",
        "|---|---|---|" + "---|" * (2 * len(types) + 1),
    ]  # fmt: skip
    for cal, by_context in gains.items():
        for key in sorted(by_context, key=lambda k: (k[0], len(k), k)):
            n, mean, best = by_context[key]
            single = max(mean[k] for k, t in enumerate(types) if t != fused)
            out.append(
                f"| {cal} | {' / '.join(key)} | {n} | "
                + " | ".join(f"{v:.4f}" for v in mean)
                + f" | {single - mean[types.index(fused)]:+.4f} | "
                + " | ".join(f"{v:.2f}" for v in best)
                + " |"
            )
    return out + [""]


def _param(r: dict) -> dict:
    return dict(p.split("=", 1) for p in r["param"].split(",") if "=" in p)


def find(rows: list, table: str, policy: str, **params) -> dict | None:
    """The row of `table` and `policy` whose parameters are exactly `params` (compared as strings)."""
    want = {k: str(v) for k, v in params.items()}
    for r in rows:
        if r["table"] == table and r["policy"] == policy and _param(r) == want:
            return r
    return None


MIN_DECISIONS = 100  # a per-decision context claim needs at least this many decisions behind it
FRONT_SHARE = {"v2xr": 0.41, "v2x_radar": 0.264, "uav": 0.88}  # the paper's "at x % of Where2comm's bytes"


class Judge:
    """Reads a claim's statistic off the rows: its point value and, where every row it needs has its
    frames (``samples``, a :class:`~hydracollab_env.experiments.rows.RowSamples`), its paired bootstrap
    draws and verdict."""

    def __init__(self, preset: str, samples: RowSamples | None):
        self.head = make_config(preset).headline_metric
        self.samples = samples

    def draws(self, rows: list, fn) -> np.ndarray | None:
        """``fn(*per_row)`` over the rows' samples ({"ap": (B,), "bytes": (B,)} each) -> (B,), or None."""
        if self.samples is None:
            return None
        got = [self.samples(r) for r in rows]
        if any(g is None for g in got):
            return None
        return np.asarray(fn(*({"ap": g[self.head], "bytes": g["bytes_per_frame"]} for g in got)), dtype=float)

    def per_draw(self, rows: list, fn) -> np.ndarray | None:
        """As :meth:`draws` with ``fn`` taking one draw's values ({"ap": float, "bytes": float} per row)."""
        if self.samples is None:
            return None
        n = self.samples.boot.n_draws
        return self.draws(rows, lambda *g: [fn(*({k: v[b] for k, v in x.items()} for x in g)) for b in range(n)])

    def judge(self, point: float, draws: np.ndarray | None, threshold: float = 0.0, digits: int = 4) -> tuple:
        """(" [lo, hi]" or "", verdict): on the interval where there are draws, else on the point."""
        if draws is None:
            return "", ("holds" if point > threshold else "fails") + " (point; no interval)"
        lo, hi = self.samples.boot.interval(draws)
        return " " + fmt_interval(lo, hi, signed=True, digits=digits), verdict(lo, hi, threshold)


def _point(r: dict) -> dict:
    return {"ap": float(r["headline"]), "bytes": float(r["bytes_per_frame"])}


def claims(rows: list, preset: str, gains: dict | None = None, samples: RowSamples | None = None) -> list:
    """(claim, numbers, verdict) of the paper's headline claims on `preset`, from the rows (and the
    per-decision gains of :func:`option_gains`, by calibration, where measured). The verdict reads the
    claim's statistic's paired 95 % interval: "holds" above its threshold, "fails" below, "tie" across
    (or on the point alone, so marked, where a row has no frames)."""
    head = _head(preset)
    lam = gate_lambda(preset)
    gate_ckpt = next(iter(checkpoints(preset)), None)
    judge = Judge(preset, samples)
    out = []

    def num(r: dict | None) -> str:
        return "-" if r is None else f"{float(r['headline']):.3f} at {float(r['bytes_per_frame']) / 1e3:.1f} kB"

    def diff(a: dict, b: dict) -> tuple[float, np.ndarray | None]:
        return float(a["headline"]) - float(b["headline"]), judge.draws([a, b], lambda x, y: x["ap"] - y["ap"])

    def above_all(mine: dict, rivals: list) -> tuple[str, str]:
        """ "mine above every rival": each paired difference judged, the verdict joint (holds if every one
        holds, fails if any fails); the text gives the difference from the best rival (by point)."""
        parts = [(*diff(mine, r), r) for r in rivals]
        words = [judge.judge(point, d)[1] for point, d, _ in parts]
        point, d, _ = min(parts, key=lambda x: x[0])
        ci, _ = judge.judge(point, d)
        word = joint_verdict([w.split(" ")[0] for w in words]) + (" (point)" if judge.samples is None else "")
        below = [f"{r['policy']} {short(r['param'])}" for (_, _, r), w in zip(parts, words) if w.startswith("fails")]
        return f"{point:+.4f}{ci}" + (f"; below: {', '.join(below)}" if below else ""), word

    w2c = find(rows, "methods", "where2comm", threshold=0.3)
    share = FRONT_SHARE.get(preset)
    if w2c is not None and share is not None:
        budget = share * float(w2c["bytes_per_frame"])
        sweeps = [("hydracollab_rule", "the rule", {k: v for k, v in rule(preset).items() if k != "threshold"})]
        if gate_ckpt:
            sweeps.append(("csa_gate", f"the learned gate ({Path(gate_ckpt).stem})", {"checkpoint": gate_ckpt}))
        for policy, label, fixed in sweeps:
            sweep = [
                r for r in rows
                if r["table"] == "lambda" and r["policy"] == policy
                and {k: v for k, v in _param(r).items() if k != "threshold"} == {k: str(v) for k, v in fixed.items()}
            ]  # fmt: skip

            def front_minus_w2c(w: dict, *pts: dict) -> float:
                ap = ap_at_bytes([(p["bytes"], p["ap"]) for p in pts], share * w["bytes"]) if pts else None
                return np.nan if ap is None else ap - w["ap"]

            point = front_minus_w2c(_point(w2c), *map(_point, sweep))
            ci, word = judge.judge(point, judge.per_draw([w2c, *sweep], front_minus_w2c), -1e-12)
            ap = None if np.isnan(point) else point + float(w2c["headline"])
            out.append((
                f"HydraCollab ({label}) >= Where2comm's {head} at <= {share:.1%} of its bytes (its lambda sweep)",
                f"{'-' if ap is None else f'{ap:.3f}'} at {budget / 1e3:.1f} kB against Where2comm "
                f"(lambda 0.3) {num(w2c)}: {point:+.4f}{ci}",
                word if ap is not None else "fails",
            ))  # fmt: skip
    if preset == "uav":
        methods = [r for r in rows if r["table"] == "methods" and r["preset"] == preset]
        ub = find(rows, "methods", "upper_bound")
        others = [r for r in methods if r is not ub]
        if ub is not None and others:
            top = max(others, key=lambda r: float(r["headline"]))
            text, word = above_all(ub, others)
            out.append((
                "the upper bound is the best method",
                f"upper bound {num(ub)}; best other {top['policy']} {num(top)}: {text}", word,
            ))  # fmt: skip
    base = find(rows, "ablation", "hydracollab_rule", **rule(preset, lam, gate=False, adaptive=False))
    adapt = find(rows, "ablation", "hydracollab_rule", **rule(preset, lam, gate=False, adaptive=True))
    gated = gating = None
    if gate_ckpt:
        gated = find(rows, "ablation", "csa_gate", checkpoint=gate_ckpt, threshold=lam, cells="where2comm")
        gating = find(rows, "ablation", "csa_gate", checkpoint=gate_ckpt, threshold=lam, cells="adaptive")
    if base and adapt:
        point, d = diff(adapt, base)
        fewer = 1 - float(adapt["bytes_per_frame"]) / max(float(base["bytes_per_frame"]), 1e-9)
        d_kb = judge.draws([base, adapt], lambda b, a: (b["bytes"] - a["bytes"]) / 1e3)
        ci, word = judge.judge(point, d)
        saved = (float(base["bytes_per_frame"]) - float(adapt["bytes_per_frame"])) / 1e3
        ci_b, word_b = judge.judge(saved, d_kb, digits=1)
        out.append((
            "Table V: adaptive collaboration alone raises the AP over the baseline at fewer bytes",
            f"{float(adapt['headline']):.3f} against {float(base['headline']):.3f} ({point:+.4f}{ci}), "
            f"{fewer:.1%} fewer bytes ({saved:.1f} kB{ci_b} saved)",
            joint_verdict([word.split(" ")[0], word_b.split(" ")[0]]) + (" (point)" if d is None else ""),
        ))  # fmt: skip
    if base and gated:
        point, d = diff(gated, base)
        ci, word = judge.judge(point, d)
        out.append((
            "Table V: sensor gating alone (learned gate, Where2comm's cells) raises the AP over the baseline",
            f"{float(gated['headline']):.3f} against {float(base['headline']):.3f} ({point:+.4f}{ci})", word,
        ))  # fmt: skip
    if base and adapt and gated and gating:
        text, word = above_all(gating, [base, adapt, gated])
        others = ", ".join(f"{float(r['headline']):.4f}" for r in (base, adapt, gated))
        out.append((
            "Table V: gating and adaptive collaboration together the most",
            f"{float(gating['headline']):.4f} against {others} (baseline, adaptive, gating); over the best: {text}",
            word,
        ))  # fmt: skip
    types = list(make_config(preset).feature_types)
    fixed = {t: find(rows, "gate_type", "fixed_gate", type=t, cells="adaptive", threshold=lam) for t in types}
    rnd = find(rows, "gate_type", "random_gate", cells="adaptive", threshold=lam)
    if preset == "v2xr" and all(fixed.values()) and rnd:
        order = [fixed["lidar+radar"], fixed["lidar"], rnd, fixed["radar"]]
        parts, words = [], []
        for a, b in zip(order, order[1:]):
            point, d = diff(a, b)
            ci, word = judge.judge(point, d)
            parts.append(f"{point:+.4f}{ci}")
            words.append(word.split(" ")[0])
        out.append((
            "gate order on the adaptive masks: lidar+radar > lidar > random > radar (the paper's)",
            " > ".join(f"{float(r['headline']):.4f}" for r in order) + "; steps " + ", ".join(parts),
            joint_verdict(words) + (" (point)" if judge.samples is None else ""),
        ))  # fmt: skip
    mine = find(rows, "gate_type", "csa_gate", checkpoint=gate_ckpt, threshold=lam) if gate_ckpt else None
    rule_row = find(rows, "gate_type", "hydracollab_rule", **rule(preset, lam))
    rivals = [r for r in list(fixed.values()) + [rnd, rule_row] if r is not None]
    if mine is not None and rivals and preset != "uav":
        best = max(rivals, key=lambda r: float(r["headline"]))
        sel = _sel(mine)
        chosen = sum(v >= 0.1 for v in sel.values())
        text, word = above_all(mine, rivals)
        out.append((
            f"the learned gate above every same-cell rival at lambda {lam}, with >= 2 types each chosen >= 10 %",
            f"{num(mine)} against the best rival ({best['policy']} {short(best['param'])}) {num(best)}: "
            f"{text}; {chosen} types chosen >= 10 %",
            word if chosen >= 2 else "fails",
        ))  # fmt: skip
    cond = [r for r in rows if r["table"] == "conditions" and r["setting"].startswith("trained ")]
    if cond:
        fused = fused_type(types)
        margins = []
        for setting in dict.fromkeys(r["setting"] for r in cond):
            cells = {_param(r)["type"]: r for r in cond if r["setting"] == setting}
            if fused in cells:
                t_best = max((t for t in cells if t != fused), key=lambda t: float(cells[t]["headline"]))
                margins.append((*diff(cells[t_best], cells[fused]), setting, t_best))
        m, d, setting, t_best = max(margins, key=lambda x: x[0])
        ci, word = judge.judge(m, d)
        out.append((
            "a weather and lidar condition where a fixed single-sensor gate beats the fused gate (trained fusion; "
            "the condition of the largest point margin)",
            f"best: {setting.split(' ', 1)[1]}: {t_best} {m:+.4f}{ci} over {fused}", word,
        ))  # fmt: skip
    trained = (gains or {}).get("trained")
    top_context = None
    if trained:
        fused = fused_type(types)
        f = types.index(fused)
        top_context = max(
            (
                (mean[k] - mean[f], key, t)
                for key, (n, mean, _) in trained.items()
                if n >= MIN_DECISIONS
                for k, t in enumerate(types)
                if k != f
            ),
            default=None,
        )
    if top_context is not None:
        margin, key, t_best = top_context
        out.append((
            "an observable context (weather, peer distance) where one peer's single sensor gains more than its "
            f"fused type, per decision (trained fusion; contexts of >= {MIN_DECISIONS} decisions)",
            f"best: {' / '.join(key)}: {t_best} {margin:+.4f} AP@0.7 per decision over {fused}",
            judge.judge(margin, None)[1],
        ))  # fmt: skip
    return out


def claims_table(rows: list, preset: str, gains: dict | None = None, samples: RowSamples | None = None) -> list:
    found = claims(rows, preset, gains, samples)
    if not found:
        return []
    out = [f"### Claims: {preset}", ""]
    if samples is not None:
        out += [
            f"Verdicts on {INTERVAL_NOTE.format(n=samples.boot.n_draws)}: holds (the interval above the "
            "claim's threshold, 0 unless stated), fails (below it), tie (it spans it).",
            "",
        ]
    out += ["| claim | measured | verdict |", "|---|---|---|"]
    out += [f"| {c} | {n} | {w if w.startswith('holds') else f'**{w}**'} |" for c, n, w in found]
    return out + [""]


def selection_table(rows: list, preset: str) -> list:
    """The default learned gate's choices (and the privileged oracle's) per weather, peer distance
    band and agent kind: shares of the live-peer decisions (Table V's gate-type rows)."""
    picked = [r for r in rows if r["policy"] in ("csa_gate", "type_oracle") and r.get("selection_context")]
    if not picked:
        return []
    options = list(make_config(preset).feature_types) + ["nothing"]
    out = [
        f"### What the gate chose: {preset} (share of live-peer decisions per context, lambda = {gate_lambda(preset)})",
        "",
        "| policy | context | value | " + " | ".join(options) + " |",
        "|---|---|---|" + "---|" * len(options),
    ]
    for r in picked:
        label = "type_oracle (privileged)" if r["policy"] == "type_oracle" else f"csa_gate {short(r['param'])}"
        for ctx, values in json.loads(r["selection_context"]).items():
            for v, shares in values.items():
                out.append(
                    f"| {label} | {ctx.replace('_', ' ')} | {v} | "
                    + " | ".join(f"{shares.get(o, 0.0):.2f}" for o in options)
                    + " |"
                )
    return out + [""]


def lambda_plot(rows: list, preset: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_ap, ax_comm) = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for name, colour in (("hydracollab_rule", "tab:red"), ("where2comm", "tab:blue"), ("csa_gate", "tab:green")):
        pts = sorted(
            (
                float(dict(p.split("=") for p in r["param"].split(","))["threshold"]),
                float(r["headline"]),
                float(r["comm_log2"]),
            )
            for r in rows
            if r["policy"] == name
        )
        if pts:
            lam, ap, comm = zip(*pts)
            ax_ap.plot(lam, ap, "o-", color=colour, label=name)
            ax_comm.plot(lam, comm, "o-", color=colour, label=name)
    ax_ap.set_ylabel(_head(preset))
    ax_comm.set_ylabel("Comm (log2 bytes per receiver per frame)")
    for ax in (ax_ap, ax_comm):
        ax.set_xlabel("lambda (confidence threshold)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{preset}: lambda sweep (paper Fig. 6)", fontsize=10)
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def frame_outcome(env, policy, episode: int, frame: int, agent: int) -> dict:
    """Step episode `episode` of `env` to `frame` (silent), let `policy` act on it; agent `agent`'s
    observation, request (P, T) and fused detections, the ground truth, its frame AP@0.7 and bytes."""
    from hydracollab_env.reward.metrics import frame_ap

    silent = baselines.make_for(env, "no_comm")
    obs, _ = env.reset(seed=0, options={"episode": episode})
    for _ in range(frame):
        obs, *_ = env.step(silent.act(obs))
    name = env.possible_agents[agent]
    policy.reset(seed=0)
    actions = policy.act(obs)
    _, _, _, _, info = env.step(actions)
    det, gt = env.last_detections[name], env.last_gt[name]
    return {
        "obs": obs[name],
        "request": np.asarray(actions[name]["request"]).reshape(env.n_peers, env.n_types).astype(bool),
        "detections": det,
        "gt": gt,
        "ap": frame_ap(det, gt, 0.7),
        "bytes": info[name]["bytes"],
    }


def gate_figure(env, preset: str, path: Path, episode: int = 0, frame: int = 10, agent: int = 0) -> None:
    """Paper Fig. 7: the ego's and one peer's confidence maps per type, the learned gate's choice per
    peer, and the ego's fused detections with the gate against each fixed gate (adaptive masks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hydracollab_env.envs.render import draw_boxes

    types = list(env.config.feature_types)
    frame = min(frame, env.config.episode.max_cycles - 1)  # a short episode shows its last frame
    gate = frame_outcome(env, baselines.make_for(env, "csa_gate"), episode, frame, agent)
    fixed = {
        t: frame_outcome(env, baselines.make_for(env, "fixed_gate", type=t, cells="adaptive"), episode, frame, agent)
        for t in types
    }
    u = env.unwrapped
    slots = u.frame_state.geometry.slots[agent]
    names = env.possible_agents
    live = peer_mask(gate["obs"])
    choices = [
        f"{names[slots[p]]}: " + ("+".join(t for t, r in zip(types, gate["request"][p]) if r) or "nothing")
        for p in range(len(slots))
        if live[p]
    ]
    peer = int(np.nonzero(live)[0][0]) if live.any() else 0
    n_t = len(types)
    fig, axes = plt.subplots(3, max(n_t, len(fixed) + 1), figsize=(4 * max(n_t, len(fixed) + 1), 7.5), dpi=100)
    ext = u.frame_state.perception.grids[agent].extent
    for k, t in enumerate(types):
        for row, maps, who in (
            (0, gate["obs"]["own"][k], names[agent]),
            (1, gate["obs"]["peers"][peer][k], names[slots[peer]]),
        ):
            ax = axes[row, k]
            ax.imshow(maps, origin="lower", extent=ext, vmin=0, vmax=1, cmap="viridis", aspect="auto")
            ax.set_title(f"{who}: {t} confidence (in {names[agent]}'s grid)", fontsize=8)
    for k in range(n_t, axes.shape[1]):
        axes[0, k].axis("off")
        axes[1, k].axis("off")
    panels = [("learned gate", gate)] + [(f"fixed {t}", r) for t, r in fixed.items()]
    for k, (label, r) in enumerate(panels):
        ax = axes[2, k]
        draw_boxes(ax, r["gt"], fill=True, fc="0.75", ec="0.5", lw=0.5)
        draw_boxes(ax, r["detections"], fill=False, ec="tab:red", lw=1.0)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_title(f"{label}: AP@0.7 {r['ap']:.2f}, {r['bytes'] / 1e3:.1f} kB", fontsize=8)
    for k in range(len(panels), axes.shape[1]):
        axes[2, k].axis("off")
    weather = episode_weather(u.config.scene, u.frame_state.frame.episode_seed)
    fig.suptitle(
        f"{preset} test episode {episode}, frame {frame} ({weather}); {names[agent]} asks "
        + "; ".join(choices)
        + "  (grey: ground truth, red: fused detections)",
        fontsize=9,
    )
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def report(
    rows: list,
    presets: list,
    distances: dict,
    computation: list,
    meta: dict,
    gains: dict | None = None,
    samples: RowSamples | None = None,
) -> str:
    numbers = {"v2xr": "I", "v2x_radar": "II", "uav": "III"}
    out = [
        f"# Paper tables ({'quick: ' if meta['quick'] else ''}{meta['episodes']} test episodes per point)",
        "",
        "AP are fractions, dataset-level; Comm (log2) = log2 of the mean bytes a receiver gets per frame.",
        "",
    ]
    if samples is not None:
        out += [f"Intervals: {INTERVAL_NOTE.format(n=samples.boot.n_draws)}.", ""]

    def of(table: str, preset: str) -> list:
        return [r for r in rows if r["table"] == table and r["preset"] == preset]

    for pre in presets:
        out += claims_table([r for r in rows if r["preset"] == pre], pre, (gains or {}).get(pre), samples)
    for pre in presets:
        out += methods_table(of("methods", pre), pre, numbers.get(pre, pre), samples)
    for pre in presets:
        if of("hetero", pre):
            out += hetero_table(of("hetero", pre), pre, distances.get(pre, {}))
    for pre in presets:
        out += ablation_table(of("ablation", pre), of("gate_type", pre), pre, samples)
        out += selection_table(of("gate_type", pre), pre)
    for pre in presets:
        if of("weather", pre):
            out += weather_table(of("weather", pre), pre)
        out += conditions_table(of("conditions", pre), pre)
        out += option_gain_table((gains or {}).get(pre, {}), pre)
    out += ["### Fig. 6: lambda sweep", ""] + [f"![lambda {p}](lambda_{p}.png)" for p in presets] + [""]
    if FIGURE_PRESET in presets:
        out += ["### Fig. 7: what the gate asks for, one frame", "", f"![gate]({FIGURE_FILE})", ""]
    out += [
        "### Gate computation (CSA gate, untrained weights; CPU time of one frame, all agents)",
        "",
        "| preset | T | peers | grid | top-k | parameters | MFLOPs / frame | ms / frame |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for pre, t, p, h, w, k, n, mf, ms in computation:
        out.append(f"| {pre} | {t} | {p} | {h}x{w} | {k} | {n} | {mf:.1f} | {ms:.1f} |")
    return "\n".join(out) + "\n"


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked, merged with every job's own settings,
    before any work (exit 2 naming it); ``args.boot``, ``args.presets_list``, ``args.base`` added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/paper", help="output folder (rows.csv, tables.md, lambda_<preset>.png)")
    ap.add_argument(
        "--quick", action="store_true", help="2 episodes per point, coarse lambda sweep (< 10 min on 2 cores)"
    )
    ap.add_argument("--presets", default=",".join(PAPER_PRESETS), help=f"comma-separated subset of {PAPER_PRESETS}")
    ap.add_argument(
        "--episodes",
        type=count(1),
        default=None,
        help="test episodes per point (default: 2 with --quick, else the split)",
    )
    ap.add_argument(
        "--max-cycles", type=count(1), default=None, help="frames per episode (default: the preset's; tiny runs)"
    )
    ap.add_argument("--bank-episodes", type=count(1), default=None, help="episodes in the test bank (tiny runs)")
    ap.add_argument(
        "--ray", default=None, type=ray_address, metavar="local|auto|ADDRESS", help=f"run the jobs on Ray: {RAY_HELP}"
    )
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    args.boot = bootstrap_of(ap, args.bootstrap)
    presets = [p for p in args.presets.split(",") if p]
    unknown = sorted(set(presets) - set(PAPER_PRESETS))
    if unknown or not presets:
        ap.error(f"--presets: unknown {unknown or args.presets!r}; expected some of {PAPER_PRESETS}")
    # --set lies under every job's own settings (a table's weather or lidar condition wins)
    base = set_overrides(ap, args.set, presets, replay_overrides("test", args.max_cycles, args.bank_episodes))
    for job in {(j.preset, json.dumps(j.overrides, sort_keys=True)): j for j in jobs_of(presets, args.quick)}.values():
        set_overrides(ap, [], job.preset, base=merge_overrides(base, job.overrides))  # as Envs.get builds it
    args.presets_list, args.base = presets, base
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    boot, presets, base = args.boot, args.presets_list, args.base
    episodes = args.episodes or (2 if args.quick else 10**6)
    out = Path(args.out)
    claim(out, "paper_tables.py")  # one run at a time in --out (run_folder.py)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"quick": bool(args.quick), "episodes": args.episodes or ("2" if args.quick else "all"), "base": base}
    record_run(out, meta)
    envs = Envs(base)
    csv_path = out / "rows.csv"
    rows = read_rows(csv_path)
    done = {tuple(r[k] for k in COLUMNS[:5]) for r in rows}

    jobs = jobs_of(presets, args.quick)
    order = {j.key: k for k, j in enumerate(jobs)}
    todo = [{"job": j, "base": base, "episodes": episodes} for j in jobs if j.key not in done]

    write_row = row_writer(rows, lambda r: order.get(tuple(r[k] for k in COLUMNS[:5]), len(order)), csv_path, COLUMNS)

    def keep(task: dict, result: tuple) -> None:
        row, frames = result
        frames.save(frames_path(out, row))  # before its row: a row always has its frames
        write_row(task, row)

    run_tasks(job_row, todo, args.ray, "paper tables", keep)
    for pre in presets:
        lambda_plot([r for r in rows if r["table"] == "lambda" and r["preset"] == pre], pre, out / f"lambda_{pre}.png")
    if FIGURE_PRESET in presets:
        gate_figure(envs.get(FIGURE_PRESET, {}), FIGURE_PRESET, out / FIGURE_FILE)
    distances = {pre: mean_distance_to_ego(envs.get(pre, {}), episodes) for pre in presets if pre in HETERO_PRESETS}
    gains = {
        pre: {cal: option_gains(envs, pre, cal, episodes) for cal in ("trained", "matched")}
        for pre in presets
        if pre == WEATHER_PRESET
    }
    samples = RowSamples(lambda r: frames_path(out, r), boot)
    text = report(rows, presets, distances, gate_computation(envs, presets), meta, gains, samples)
    atomic_write_text(out / "tables.md", text)
    print(text)
    print(f"wrote {csv_path}, {out / 'tables.md'} and lambda_<preset>.png")


if __name__ == "__main__":
    main()
