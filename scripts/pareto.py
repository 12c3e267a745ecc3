#!/usr/bin/env python
"""Accuracy / bandwidth comparison of every registered policy on identical frames.

    python scripts/pareto.py --quick --out out/pareto      # 3 episodes, coarse sweeps
    python scripts/pareto.py --out out/pareto_full         # the whole test split, finer sweeps

Sweeps each policy over its knob (lambda for threshold policies, the type for the
fixed gate, one point for fixed policies, checkpoints for learned ones) on the
same replayed episodes, and writes to --out:

- results.csv: policy, param, the APs (ap@0.3, ap@0.5, ap@0.7; for the drone preset
  ap@0.5m .. ap@4m and map), bytes_per_frame, comm_log2, frames, sel_<type>
  (selection rate per feature type); one row per point, written atomically as it
  finishes; rerunning resumes where it stopped;
- pareto.png: the headline AP (AP@0.7, or mAP for uav) against Comm (log2), each
  policy labelled, the front drawn;
- tables.md: the paper-style comparison table and the gate-type ablation, each headline AP with its
  95 % interval, and each learned gate's margin over the rules' fronts with its interval and verdict;
- frames/: each point's pooled frames by episode (``hydracollab_env/bootstrap.py``), from which the
  intervals are drawn: a paired bootstrap over the test episodes (``--bootstrap N`` resamples, default
  1,000, a fixed seed; the same draws for every method; within each weather where the preset draws it).

``--channel shared [--rate-mbps R ...]`` runs the sweep on one shared channel per scene at
each rate (default 3, 6, 12, 27 Mbps) into ``--out/rate_<R>/`` (results.csv gains
``air_bytes_per_frame``: what all senders put on the air per frame), plus ``rates.csv`` and
``ap_vs_rate.png`` (each policy's default point against the rate) in ``--out``.
``--loss P``, ``--latency-frames K``, ``--pose-noise-m S`` and ``--pose-noise-deg S`` add the link
effects (``hydracollab_env/link.py``) to either medium.

``--ray local|auto|ADDRESS`` runs one Ray task per (policy, parameter) point (see
``scripts/task_runner.py``); the rows and numbers are the serial run's, in the same order.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from cli import (
    SCENARIO_HELP,
    add_bootstrap_argument,
    add_progress_argument,
    add_set_argument,
    bootstrap_of,
    count,
    merge_overrides,
    read_own,
    read_rows,
    refuse_owned,
    set_overrides,
)
from run_folder import claim, record_run
from task_runner import RAY_HELP, ray_address, row_writer, run_tasks

import baselines
import hydracollab_env as hc
from agents.checkpoint import CheckpointError
from agents.policy import CSAGatePolicy
from hydracollab_env.atomic import atomic_write, atomic_write_csv, atomic_write_text
from hydracollab_env.bootstrap import (
    EpisodeFrames,
    PairedBootstrap,
    fmt_interval,
    joint_verdict,
    verdict,
)
from hydracollab_env.config import HEADLINE_METRICS
from hydracollab_env.evaluation import evaluate, replay_overrides
from hydracollab_env.experiments.fronts import ap_at_bytes, pareto_front
from hydracollab_env.experiments.rows import (
    INTERVAL_NOTE,
    LABELS,
    RowSamples,
    frames_path,
    gate_label,
    param_key,
    short,
)
from hydracollab_env.experiments.runner import cached_env
from hydracollab_env.reward.metrics import metric_names

DEFAULT_POINT = {
    "where2comm": "threshold=0.3",
    "where2comm_late": "threshold=0.5",
    "channel_where2comm": "threshold=0.3",
    "hydracollab_rule": "threshold=0.3",
    "oracle": "iou=0.7",
}


def privileged(name: str) -> bool:
    """A policy that reads ground truth (drawn apart, never on the deployable front)."""
    return name in baselines.available() and bool(getattr(baselines.policy_class(name), "privileged", False))


def columns(feature_types: tuple, metric: str = "iou") -> list:
    return (
        ["policy", "param"]
        + metric_names(metric)
        + ["bytes_per_frame", "comm_log2", "frames"]
        + [f"sel_{t}" for t in feature_types]
    )


def sweep(
    feature_types: tuple,
    quick: bool,
    only: list | None,
    scenario: str = "v2xr",
    shared: bool = False,
    version: int = 1,
    env_spec: dict | None = None,
) -> list:
    """Every (policy, params) point; a policy made for the shared channel (``shared_channel_only``)
    only on one; a policy whose points depend on the world version (the learned gates: those trained on
    it) is asked for `version`'s, and one whose weights must fit the env's shapes gets `env_spec`
    (``baselines.env_spec``)."""
    points = []
    for name in baselines.available():
        if only and name not in only:
            continue
        try:
            cls = baselines.policy_class(name)
        except baselines.UnknownPolicyError as exc:  # an installed plug-in that cannot load: the rest still run
            warnings.warn(f"policy {name!r} left out of the sweep: {exc}", stacklevel=2)
            continue
        if getattr(cls, "shared_channel_only", False) and not shared:
            continue
        if not hasattr(cls, "pareto_points"):  # a user's policy without a sweep of its own: one point
            points.append((name, {}))
            continue
        params_of = inspect.signature(cls.pareto_points).parameters
        extra = {"shared": shared} if "shared" in params_of else {}
        if "version" in params_of:
            extra["version"] = version
        if "env_spec" in params_of and env_spec is not None:
            extra["env_spec"] = env_spec
        for params in cls.pareto_points(feature_types, quick, scenario=scenario, **extra):
            points.append((name, params))
    return points


def gate_files(ap: argparse.ArgumentParser, paths: list) -> list:
    """The gate files of ``--gates`` `paths` (a .pt file, or every .pt under a folder but train.py's resume
    state.pt), in the order given, each once; a path that is missing or holds no gate is ``ap.error``."""
    out: list = []
    for text in paths:
        path = Path(text)
        if path.is_file() and path.suffix == ".pt":
            found = [path]
        elif path.is_dir():
            found = sorted(f for f in path.rglob("*.pt") if f.name != "state.pt")
        else:
            found = []
        if not found:
            ap.error(f"--gates {text}: expected a gate file (.pt) or a folder holding one")
        out += [str(f) for f in found if str(f) not in out]
    return out


def user_gate_points(files: list, feature_types: tuple, scenario: str, env_spec: dict) -> list:
    """A csa_gate point per gate file in `files` that can act in the env (its scenario, types and shapes:
    ``baselines.env_spec``); one that cannot (or is no gate) is left out with a warning naming why."""
    points = []
    for f in files:
        try:
            CSAGatePolicy(checkpoint=f, feature_types=feature_types, scenario=scenario, env_spec=env_spec)
        except CheckpointError as exc:
            warnings.warn(f"--gates {f} left out of the sweep: {exc}", stacklevel=2)
            continue
        points.append(("csa_gate", {"checkpoint": f}))
    return points


def chosen_policies(arg: str | None) -> list | None:
    """The ``--policies`` names resolved before any work (registered, plug-ins or ``module:Class``);
    a mistyped name is a SystemExit naming the closest registered ones."""
    if not arg:
        return None
    try:
        return [baselines.resolve(n.strip()) for n in arg.split(",") if n.strip()]
    except baselines.UnknownPolicyError as exc:
        raise SystemExit(f"--policies: {exc}") from None


RULE_FRONTS = {  # the rules' fronts a learned gate answers to: policy -> label
    "where2comm": "Where2comm's lambda sweep",
    "where2comm_late": "Where2comm + late boxes' lambda sweep",
    "hydracollab_rule": "the rule's lambda sweep",
    "fixed_gate": "fixed gates (either cells)",
    "channel_where2comm": "channel-aware Where2comm's sweep",  # shared channel only
}
AT_FRONTS = ("csa_gate", "type_oracle")  # the points set against the fronts: learned gates, the privileged oracle
FRONT_TOLERANCE = 0.005  # "on" a front: within this much AP of it


def rule_fronts(rows: list, head_ap: str, ap_key: Callable | None = None, bytes_key: Callable | None = None) -> dict:
    """Each rule's Pareto front (its points no other of its points beats): {policy: [(bytes, AP)]}; the
    values read by ``bytes_key(row)`` / ``ap_key(row)`` (default: the row's own)."""
    ap_key = ap_key or (lambda r: float(r[head_ap]))
    bytes_key = bytes_key or (lambda r: float(r["bytes_per_frame"]))
    fronts = {}
    for name in RULE_FRONTS:
        pts = np.array([(bytes_key(r), ap_key(r)) for r in rows if r["policy"] == name])
        fronts[name] = [tuple(pts[k]) for k in pareto_front(pts[:, 0], pts[:, 1])] if len(pts) else []
    return fronts


def front_margins(rows: list, head_ap: str) -> list:
    """Each learned gate point (csa_gate rows) and each privileged type_oracle point (:data:`AT_FRONTS`)
    against each rule's Pareto front at its bytes (:func:`ap_at_bytes` of the rule's non-dominated
    points): [(row, {policy: front AP or None where every rule point costs more})]."""
    fronts = rule_fronts(rows, head_ap)
    out = []
    for r in rows:
        if r["policy"] in AT_FRONTS:
            b = float(r["bytes_per_frame"])
            out.append((r, {n: ap_at_bytes(pts, b) if pts else None for n, pts in fronts.items()}))
    return out


def margin_draws(rows: list, gate: dict, head_ap: str, samples: Callable, boot: PairedBootstrap) -> dict | None:
    """The gate row's margin over each rule's front, per bootstrap draw: {policy: (n_draws,) or None};
    None when a row lacks its frames. Each draw rebuilds every front from its own points' APs and bytes."""
    rivals = [r for r in rows if r["policy"] in RULE_FRONTS]
    got = {id(r): samples(r) for r in rivals + [gate]}
    if any(v is None for v in got.values()):
        return None
    mine = got[id(gate)]
    out: dict = {n: np.full(boot.n_draws, np.nan) for n in RULE_FRONTS}
    for b in range(boot.n_draws):
        fronts = rule_fronts(
            rivals,
            head_ap,
            lambda r, b=b: got[id(r)][head_ap][b],
            lambda r, b=b: got[id(r)]["bytes_per_frame"][b],
        )
        for n, pts in fronts.items():
            f = ap_at_bytes(pts, mine["bytes_per_frame"][b]) if pts else None
            out[n][b] = np.nan if f is None else mine[head_ap][b] - f
    return {n: (None if np.isnan(v).all() else v) for n, v in out.items()}


def front_table(rows: list, head_ap: str, samples: Callable | None = None, boot: PairedBootstrap | None = None) -> list:
    """Markdown lines: each learned gate point's AP minus each rule's front at its bytes; with
    ``samples(row)`` (its bootstrap samples, or None) each margin's paired 95 % interval and a verdict
    on "on or above every front" (holds / tie / fails against -FRONT_TOLERANCE)."""
    margins = front_margins(rows, head_ap)
    if not margins:
        return []
    name = head_ap.upper().replace("MAP", "mAP")
    title = (
        f"## Learned gates (and the privileged type oracle) against the rules' fronts ({name} minus the "
        "front's at the gate's bytes; "
        f"fronts joined linearly in AP over log-bytes; on a front: within {FRONT_TOLERANCE})"
    )
    out = ["", title, ""]
    if samples is not None and boot is not None:
        out += [f"Intervals: {INTERVAL_NOTE.format(n=boot.n_draws)}", ""]
    shown = [n for n in RULE_FRONTS if any(r["policy"] == n for r in rows)]  # the fronts this run has
    heads = " | ".join(RULE_FRONTS[n] for n in shown)
    out += ["| gate | bytes/frame | " + name + " | " + heads + " | on or above all |"]
    out += ["|---|---|---|" + "---|" * (len(shown) + 1)]
    for r, front in margins:
        ap = float(r[head_ap])
        draws = margin_draws(rows, r, head_ap, samples, boot) if samples is not None and boot is not None else None
        cells, verdicts = [], []
        for n in shown:
            f = front[n]
            if f is None:
                cells.append("-")
                continue
            cell = f"{ap - f:+.3f}"
            if draws is not None and draws[n] is not None:
                lo, hi = boot.interval(draws[n])
                cell += " " + fmt_interval(lo, hi, signed=True)
                verdicts.append(verdict(lo, hi, -FRONT_TOLERANCE))
            cells.append(cell)
        if draws is None:
            ok = all(f is None or ap - f >= -FRONT_TOLERANCE for f in front.values())
            word = "yes" if ok else "no"
        else:
            word = joint_verdict(verdicts) if verdicts else "-"
        label = short(r["param"]) if r["policy"] == "csa_gate" else f"{r['policy']} {short(r['param'])}"
        label += " (privileged)" if privileged(r["policy"]) else ""
        out.append(f"| {label} | {float(r['bytes_per_frame']):.0f} | {ap:.3f} | " + " | ".join(cells)
                   + f" | {word} |")  # fmt: skip
    return out


def best_rule_table(
    rows: list, head_ap: str, samples: Callable | None = None, boot: PairedBootstrap | None = None
) -> list:
    """Markdown lines: each :data:`AT_FRONTS` point's AP minus the best deployable rule point's (the
    highest headline AP of any policy neither learned nor privileged, whatever its bytes, with the
    paired 95 % interval of the difference and a verdict on "above it" where both rows have frames;
    upper_bound, which asks for everything and reads nothing privileged, counts as a rule)."""
    rules = [r for r in rows if r["policy"] not in AT_FRONTS and not privileged(r["policy"])]
    gates = [r for r in rows if r["policy"] in AT_FRONTS]
    if not rules or not gates:
        return []
    best = max(rules, key=lambda r: float(r[head_ap]))
    name = head_ap.upper().replace("MAP", "mAP")
    rule = f"{best['policy']} {short(best['param'])}".replace(" -", "")
    out = ["", f"## Against the best deployable rule point ({rule}: {name} {float(best[head_ap]):.3f})", ""]
    out += [f"| gate | {name} | minus the best rule | 95 % interval | above it |", "|---|---|---|---|---|"]
    for r in gates:
        diff = float(r[head_ap]) - float(best[head_ap])
        mine, theirs = (samples(r), samples(best)) if samples is not None and boot is not None else (None, None)
        ci, word = "-", "-"
        if mine is not None and theirs is not None:
            lo, hi = boot.interval(mine[head_ap] - theirs[head_ap])
            ci, word = fmt_interval(lo, hi, signed=True), verdict(lo, hi)
        label = f"{r['policy']} {short(r['param'])}" + (" (privileged)" if privileged(r["policy"]) else "")
        out.append(f"| {label} | {float(r[head_ap]):.3f} | {diff:+.3f} | {ci} | {word} |")
    return out


def plot(rows: list, path: Path, title: str, y_key: str = "ap@0.7") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 6), dpi=110)
    names = sorted({r["policy"] for r in rows})
    cmap = plt.get_cmap("tab20")
    for k, name in enumerate(names):
        pts = sorted((float(r["comm_log2"]), float(r[y_key]), r["param"]) for r in rows if r["policy"] == name)
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        apart = privileged(name)  # privileged: hollow squares, dotted, never on the front
        marker = "s" if apart else "o"
        points_only = name in ("fixed_gate", "random_gate")  # variants of one gate, not a sweep
        style = marker + ("" if len(pts) == 1 or points_only else (":" if apart else "-"))
        label = LABELS.get(name, name) + (" (privileged)" if apart else "")
        colour = cmap(k % 20)
        ax.plot(xs, ys, style, color=colour, mfc="none" if apart else colour, label=label, ms=6, lw=1.2)
        if points_only:
            for x, y, prm in pts:
                ax.annotate(
                    gate_label(prm), (x, y), xytext=(4, -10), textcoords="offset points", fontsize=7, color=colour
                )
        else:
            ax.annotate(name, (xs[-1], ys[-1]), xytext=(4, 4), textcoords="offset points", fontsize=8, color=colour)
    deployable = [r for r in rows if not privileged(r["policy"])]
    x = np.array([float(r["comm_log2"]) for r in deployable])
    y = np.array([float(r[y_key]) for r in deployable])
    f = pareto_front(x, y)
    ax.step(x[f], y[f], where="post", color="k", ls="--", lw=1, alpha=0.6, label="Pareto front (deployable policies)")
    ax.set_xlabel("Comm (log2 bytes per receiver per frame)")
    ax.set_ylabel(y_key.upper().replace("MAP", "mAP (centre distance 0.5 / 1 / 2 / 4 m)"))
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def tables(rows: list, feature_types: tuple, meta: dict, metric: str = "iou", samples: RowSamples | None = None) -> str:
    """tables.md; with `samples`, each headline AP's 95 % interval and the front margins' intervals."""
    names_ap = metric_names(metric)
    head_ap = HEADLINE_METRICS[metric]
    head_name = head_ap.upper().replace("MAP", "mAP")

    def ci(r: dict) -> str:
        return samples.ci(r, head_ap) if samples is not None else "-"

    def pick(name: str, param: str | None = None):
        cand = [r for r in rows if r["policy"] == name and (param is None or r["param"] == param)]
        return cand[0] if cand else None

    out = [
        f"# {meta['scenario']} / {meta['split']}: {meta['episodes']} episodes, {meta['frames']} frames"
        + describe(meta.get("channel"))
        + "".join(f", {s}" for s in meta.get("set", [])),
        "",
    ]
    out += ["## Method comparison (AP as fractions; Comm = log2 bytes per receiver per frame)", ""]
    if samples is not None:
        out += [f"Intervals: {INTERVAL_NOTE.format(n=samples.boot.n_draws)}.", ""]
    on_air = bool(rows) and "air_bytes_per_frame" in rows[0]  # a shared channel: what went on the air too
    out += [
        "| Method | param | "
        + " | ".join(n.upper().replace("MAP", "mAP") for n in names_ap)
        + f" | {head_name} 95 % CI | bytes/frame | Comm (log2) |"
        + (" air bytes/frame (all senders) |" if on_air else ""),
        "|---|---|" + "---|" * (len(names_ap) + 3 + on_air),
    ]
    order = ["no_comm", "late_only", "who2com", "when2com", "where2comm", "where2comm_late", "channel_where2comm"]
    order += ["hydracollab_rule"]
    order += ["upper_bound", "oracle"]
    names = order + sorted({r["policy"] for r in rows} - set(order) - {"fixed_gate", "random_gate"})
    for name in names:
        if name == "csa_gate":  # the learned family: every shipped gamma
            chosen = [r for r in rows if r["policy"] == name]
        else:
            r = pick(name, DEFAULT_POINT.get(name)) or pick(name)
            chosen = [r] if r is not None else []
        for r in chosen:
            label = LABELS.get(name, name) + (" (privileged)" if privileged(name) else "")
            aps = " | ".join(f"{float(r[n]):.3f}" for n in names_ap)
            bytes_comm = f"{float(r['bytes_per_frame']):.0f} | {float(r['comm_log2']):.2f}"
            if on_air:
                bytes_comm += f" | {float(r['air_bytes_per_frame']):.0f}"
            out.append(f"| {label} | {short(r['param'])} | {aps} | {ci(r)} | {bytes_comm} |")
    out += [
        "",
        "## Gate-type ablation (lambda = 0.3; cells by Where2comm's rule, or by the adaptive masks where stated:",
        "the adaptive-mask rows compare like with like with the rule and the learned gate)",
        "",
    ]
    head = f"| Gate | {head_name} | 95 % CI | Comm (log2) | " + " | ".join(f"sel {t}" for t in feature_types) + " |"
    out += [head, "|" + "---|" * (4 + len(feature_types))]
    gate_rows = [(f"fixed: {gate_label(r['param'])}", r) for r in rows if r["policy"] == "fixed_gate"]
    gate_rows += [(gate_label(r["param"]), r) for r in rows if r["policy"] == "random_gate"]
    rule = pick("hydracollab_rule", "threshold=0.3")
    if rule is not None:
        gate_rows.append(("hydracollab_rule (confidence heuristic + adaptive masks)", rule))
    for name in sorted({r["policy"] for r in rows} - set(order) - {"fixed_gate", "random_gate"}):
        for r in rows:
            if r["policy"] == name:
                gate_rows.append((f"{name} {short(r['param'])}" + (" (privileged)" if privileged(name) else ""), r))
    for label, r in gate_rows:
        sel = " | ".join(f"{float(r[f'sel_{t}']):.2f}" for t in feature_types)
        out.append(f"| {label} | {float(r[head_ap]):.3f} | {ci(r)} | {float(r['comm_log2']):.2f} | {sel} |")
    out += front_table(rows, head_ap, samples, samples.boot if samples is not None else None)
    out += best_rule_table(rows, head_ap, samples, samples.boot if samples is not None else None)
    return "\n".join(out) + "\n"


RATES_MBPS = (3.0, 6.0, 12.0, 27.0)  # 802.11p / DSRC rates on 10 MHz: the shared-channel sweep


def sweep_overrides(task: dict) -> dict:
    """The config overrides of a sweep (``task``): the split replayed, the channel and link effects,
    then the ``--set`` overrides laid over them."""
    over = replay_overrides(task["split"], task["max_cycles"], task["bank_episodes"])
    if task["channel"]:
        over["channel"] = task["channel"]
    return merge_overrides(over, task["set"])


def evaluate_point(task: dict) -> tuple[dict, EpisodeFrames]:
    """One sweep point (``task``: scenario, split, episodes, max_cycles, bank_episodes,
    feature_types, policy, params) -> its results.csv row (numbers formatted as written) and its
    pooled frames (the bootstrap's input)."""
    env = cached_env(task["scenario"], sweep_overrides(task))
    r = evaluate(env, baselines.make_for(env, task["policy"], **task["params"]), task["episodes"])
    row = {
        "policy": task["policy"],
        "param": param_key(task["params"]),
        **r.named,
        "bytes_per_frame": r.bytes_per_frame,
        "comm_log2": r.comm_log2,
        "frames": r.frames,
    }
    row.update({f"sel_{t}": r.selection[t] for t in task["feature_types"]})
    if r.air_bytes_per_frame is not None:  # a shared channel
        row["air_bytes_per_frame"] = r.air_bytes_per_frame
    return {k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in row.items()}, r.episode_frames


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked, merged as each sweep builds its config,
    before any work (exit 2 naming it); ``args.overrides``, ``args.boot``, ``args.only``,
    ``args.channels`` (None: independent links; else rate -> channel overrides) added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/pareto", help="output folder (results.csv, pareto.png, tables.md)")
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--split", default="test", choices=["train", "test"], help="scene-bank split")
    ap.add_argument("--quick", action="store_true", help="3 episodes, coarse sweeps")
    ap.add_argument(
        "--episodes", type=count(1), default=None, help="episodes to evaluate (default: 3 with --quick, else the split)"
    )
    ap.add_argument("--max-cycles", type=count(1), default=None, help="frames per episode (default: the preset's)")
    ap.add_argument("--bank-episodes", type=count(1), default=None, help="episodes in the split's bank (tiny runs)")
    ap.add_argument(
        "--policies", default=None, help="comma-separated policies: registered names, plug-ins or module:Class"
    )
    ap.add_argument(
        "--ray", default=None, type=ray_address, metavar="local|auto|ADDRESS", help=f"run the points on Ray: {RAY_HELP}"
    )
    ap.add_argument(
        "--channel",
        default="independent",
        choices=["independent", "shared"],
        help="the radio medium: independent links (default) or one shared channel per scene",
    )
    ap.add_argument(
        "--rate-mbps",
        type=float,
        nargs="+",
        default=None,
        help=f"shared channel rates, one sweep each (default {' '.join(f'{r:g}' for r in (3, 6, 12, 27))})",
    )
    ap.add_argument("--loss", type=float, default=0.0, help="packet loss probability at 100 m (channel.loss)")
    ap.add_argument(
        "--latency-frames", type=int, default=0, help="frames the messages are late (channel.latency_frames)"
    )
    ap.add_argument("--pose-noise-m", type=float, default=0.0, help="std of each sender's x, y pose error, m")
    ap.add_argument("--pose-noise-deg", type=float, default=0.0, help="std of each sender's yaw error, degrees")
    ap.add_argument(
        "--gates",
        action="append",
        default=[],
        metavar="PATH",
        help="your gates as csa_gate points, repeatable: a gate file (.pt) or a folder, every .pt under it "
        "(train.py's gate.pt and --ship files; its state.pt left out), each labelled by its path",
    )
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    args.gate_files = gate_files(ap, args.gates)  # every path found and holding a gate, before any work
    refuse_owned(ap, args.set, PARETO_FLAGS)  # a flag names the run's folders and labels
    args.overrides = set_overrides(ap, args.set, args.scenario)  # checked before any work
    args.boot = bootstrap_of(ap, args.bootstrap)
    args.only = chosen_policies(args.policies)  # a mistyped or unknown name stops here, before any work
    effects = link_effects(args)
    if args.channel == "independent" and args.rate_mbps:
        ap.error("--rate-mbps: only with --channel shared")
    rates = args.rate_mbps or list(RATES_MBPS)
    args.channels = (
        None if args.channel == "independent" else {r: {"mode": "shared", "rate_mbps": r, **effects} for r in rates}
    )
    for channel in [effects] if args.channels is None else args.channels.values():  # as each sweep builds it
        task = {"split": args.split, "max_cycles": args.max_cycles, "bank_episodes": args.bank_episodes}
        set_overrides(ap, args.set, args.scenario, base=sweep_overrides({**task, "channel": channel, "set": {}}))
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    out = Path(args.out)
    claim(out, "pareto.py")  # one run at a time in --out (run_folder.py)
    if args.channels is None:
        run_sweep(args, out, link_effects(args) or None)
        return
    by_rate = {r: run_sweep(args, out / f"rate_{r:g}", channel) for r, channel in args.channels.items()}
    rate_summary(with_earlier_rates(by_rate, out), out, args.scenario)


def with_earlier_rates(by_rate: dict, out: Path) -> dict:
    """`by_rate` (this run's rate -> rows) and the rows of every other ``rate_<R>/`` folder in `out` that an
    earlier run of the same sweep wrote (its run.json the same but for the rate), so the summary covers
    every rate the folder holds; a rate folder of another sweep is left out with a note."""

    def sweep_of(folder: Path) -> dict | None:
        text = read_own(folder / "run.json")
        if text is None:
            return None
        meta = json.loads(text)
        meta.get("channel", {}).pop("rate_mbps", None)
        return meta

    ref = sweep_of(out / f"rate_{next(iter(by_rate)):g}")
    merged = dict(by_rate)
    for folder in sorted(out.glob("rate_*")):
        try:
            rate = float(folder.name.removeprefix("rate_"))
        except ValueError:
            continue
        if rate in merged or not (folder / "results.csv").exists():
            continue
        if sweep_of(folder) != ref:
            print(f"rates.csv: {folder} holds another sweep's results (its run.json); left out", file=sys.stderr)
            continue
        merged[rate] = read_rows(folder / "results.csv")
    return dict(sorted(merged.items()))


PARETO_FLAGS = {  # --set keys that a flag of pareto.py owns
    "scene.split": "--split", "scene.mode": "--split (a replayed split)", "channel.mode": "--channel",
    "channel.rate_mbps": "--rate-mbps", "channel.loss": "--loss", "channel.latency_frames": "--latency-frames",
    "channel.pose_noise_m": "--pose-noise-m", "channel.pose_noise_deg": "--pose-noise-deg",
    "episode.max_cycles": "--max-cycles", "scene.bank_episodes": "--bank-episodes",
}  # fmt: skip


def link_effects(args) -> dict:
    """The channel overrides of the link effects asked for (loss, latency, pose noise; none: {})."""
    asked = {
        "loss": args.loss,
        "latency_frames": args.latency_frames,
        "pose_noise_m": args.pose_noise_m,
        "pose_noise_deg": args.pose_noise_deg,
    }
    return {k: v for k, v in asked.items() if v}


def describe(channel: dict | None) -> str:
    """`channel`'s medium and link effects in words (a plot title's tail; '' for exact independent links)."""
    if not channel:
        return ""
    words = [f"shared channel {channel['rate_mbps']:g} Mbps"] if channel.get("mode") == "shared" else []
    words += [f"{k.replace('_', ' ')} {v:g}" for k, v in channel.items() if k not in ("mode", "rate_mbps")]
    return ", " + ", ".join(words)


def run_sweep(args, out: Path, channel: dict | None) -> list:
    """The sweep into `out` (results.csv, pareto.png, tables.md), on `channel` (the config's channel
    overrides: a shared channel, link effects; None: exact independent links) -> rows."""
    base = {"scenario": args.scenario, "split": args.split, "channel": channel, "set": args.overrides}
    base.update(max_cycles=args.max_cycles, bank_episodes=args.bank_episodes)
    env = cached_env(args.scenario, sweep_overrides(base))  # the env every point of this process runs on
    shared = env.config.channel.mode == "shared"
    ft = tuple(env.config.feature_types)
    metric = env.config.metric
    n_eps = args.episodes or (3 if args.quick else env.n_episodes)
    n_eps = min(n_eps, env.n_episodes)
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "scenario": args.scenario,
        "split": args.split,
        "episodes": n_eps,
        "frames": n_eps * env.config.episode.max_cycles,
        "quick": bool(args.quick),
        "bank": env.config.scene_key(),
    }
    if channel:
        meta["channel"] = channel
    if args.set:
        meta["set"] = args.set
    record_run(out, meta)
    cols = columns(ft, metric) + (["air_bytes_per_frame"] if shared else [])
    csv_path = out / "results.csv"
    rows = read_rows(csv_path)
    spec = baselines.env_spec(env.config)
    points = sweep(ft, args.quick, args.only, args.scenario, shared=shared, version=env.config.version, env_spec=spec)
    points += [q for q in user_gate_points(args.gate_files, ft, args.scenario, spec) if q not in points]
    if not points:
        raise SystemExit(f"--policies {args.policies}: no point to evaluate on this medium (shared: {shared})")
    order = {(n, param_key(p)): k for k, (n, p) in enumerate(points)}
    done = {(r["policy"], r["param"]) for r in rows}
    base.update(episodes=n_eps, feature_types=ft)
    todo = [{**base, "policy": n, "params": p} for n, p in points if (n, param_key(p)) not in done]

    write_row = row_writer(rows, lambda r: order.get((r["policy"], r["param"]), len(order)), csv_path, cols)

    def keep(task: dict, result: tuple) -> None:
        row, frames = result
        frames.save(frames_path(out, row["policy"], row["param"]))  # before its row: a row always has its frames
        write_row(task, row)

    run_tasks(evaluate_point, todo, args.ray, "pareto sweep" + describe(channel).replace(",", ""), keep)
    plot(
        rows,
        out / "pareto.png",
        f"{args.scenario} {args.split}: {n_eps} episodes x {env.config.episode.max_cycles} frames"
        f" x {len(env.possible_agents)} agents" + describe(channel) + "".join(f", {s}" for s in args.set),
        env.config.headline_metric,
    )
    samples = RowSamples(lambda r: frames_path(out, r["policy"], r["param"]), args.boot)
    atomic_write_text(out / "tables.md", tables(rows, ft, meta, metric, samples))
    print((out / "tables.md").read_text())
    print(f"wrote {csv_path}, {out / 'pareto.png'}, {out / 'tables.md'}")
    return rows


def rate_summary(by_rate: dict, out: Path, scenario: str) -> None:
    """rates.csv (every point at every rate: headline AP, bytes received per receiver, air bytes per
    frame) and ap_vs_rate.png (each policy's default point against the channel rate)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    head = HEADLINE_METRICS[hc.make_config(scenario).metric]
    summary = [
        {"rate_mbps": f"{rate:g}", "policy": r["policy"], "param": r["param"], "headline": r[head],
         "bytes_per_frame": r["bytes_per_frame"], "air_bytes_per_frame": r["air_bytes_per_frame"]}
        for rate, rows in by_rate.items() for r in rows
    ]  # fmt: skip
    atomic_write_csv(out / "rates.csv", summary, list(summary[0]) if summary else ["rate_mbps"])
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    rates = sorted(by_rate)
    every = [r for rate in rates for r in by_rate[rate]]
    shown = []
    for name in dict.fromkeys(r["policy"] for r in every):
        params = list(dict.fromkeys(r["param"] for r in every if r["policy"] == name))
        shown.append((name, DEFAULT_POINT.get(name, params[0]) if DEFAULT_POINT.get(name) in params else params[0]))
    for name, param in shown:  # at the rates that hold the point (an earlier run's may lack a policy)
        at = {rate: r[head] for rate in rates for r in by_rate[rate] if r["policy"] == name and r["param"] == param}
        xs, ys = list(at), [float(v) for v in at.values()]
        apart = privileged(name)
        ax.plot(xs, ys, "s:" if apart else "o-", mfc="none" if apart else None,
                label=f"{LABELS.get(name, name)} {short(param)}" + (" (privileged)" if apart else ""))  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(rates, [f"{r:g}" for r in rates])
    ax.set_xlabel("shared channel rate (Mbps; 10 frames/s, multicast)")
    ax.set_ylabel(head.upper().replace("MAP", "mAP"))
    ax.set_title(f"{scenario}: {head} against the channel rate", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    with atomic_write(out / "ap_vs_rate.png", suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    print(f"wrote {out / 'rates.csv'} and {out / 'ap_vs_rate.png'}")


if __name__ == "__main__":
    main()
