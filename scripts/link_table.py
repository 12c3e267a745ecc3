#!/usr/bin/env python
"""Latency and pose noise, uncompensated vs compensated, side by side.

    python scripts/link_table.py                # the whole v2xr test split -> docs/results/link_v2xr/compensation
    python scripts/link_table.py --episodes 2 --out out/link_quick
    python scripts/link_table.py --set scene.weather=fog

Every policy of ``POLICIES`` runs on every link setting of ``SETTINGS`` (latency 0 / 1 / 2 frames,
CoAlign's pose noise of 0.2 m / 0.2 deg, and both together), each aged setting under
``fusion.compensation = "none"`` and ``"velocity"``, and ``"velocity"`` with ``fusion.age_weight``
at tau = frame / sqrt(2) (the two-frame estimate's rationale, :class:`config.FusionConfig`).
Writes into ``--out``:

- results.csv: setting, latency, pose noise, compensation, policy, param, AP@0.3 / 0.5 / 0.7,
  bytes received per receiver per frame; one row per evaluation, written atomically as each
  finishes; rerunning resumes where it stopped;
- tables.md: per AP threshold, a table of policies x settings;
- link.png: AP@0.5 and AP@0.7 per setting and policy, uncompensated beside compensated;
- run.json: what was run.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from cli import SCENARIO_HELP, add_progress_argument, add_set_argument, count, merge_overrides, read_rows, set_overrides  # noqa: E402
from run_folder import claim, record_run  # noqa: E402
from task_runner import RAY_HELP, ray_address, row_writer, run_tasks  # noqa: E402

import baselines  # noqa: E402
import hydracollab_env as hc  # noqa: E402
from agents.checkpoint import default_gate  # noqa: E402
from agents.policy import misfit  # noqa: E402
from hydracollab_env.atomic import atomic_write, atomic_write_text  # noqa: E402
from hydracollab_env.evaluation import evaluate  # noqa: E402
from hydracollab_env.experiments.rows import param_key  # noqa: E402
from hydracollab_env.scenarios import make_config  # noqa: E402

POLICIES = [  # (registry name, params): the five and the paper's rule
    ("no_comm", {}),
    ("late_only", {}),
    ("where2comm", {"threshold": 0.3}),
    ("fixed_gate", {"type": "lidar+radar", "cells": "adaptive"}),
    ("hydracollab_rule", {"threshold": 0.3}),
    ("csa_gate", {}),
]
AGE_TAU_S = 0.1 / math.sqrt(2)  # tau = frame / sqrt(2) at 10 Hz (config.FusionConfig)
COMPENSATIONS = {  # label -> fusion overrides
    "none": {"compensation": "none"},
    "velocity": {"compensation": "velocity"},
    "velocity+age": {"compensation": "velocity", "age_weight": AGE_TAU_S},
}
SETTINGS = [  # (label, latency frames, pose noise m = deg); aged ones under every compensation
    ("exact", 0, 0.0),
    ("1 frame", 1, 0.0),
    ("2 frames", 2, 0.0),
    ("pose 0.2", 0, 0.2),
    ("1 frame + pose 0.2", 1, 0.2),
]
COLUMNS = ["setting", "latency_frames", "pose_noise", "compensation", "policy", "param"] + [
    "ap@0.3",
    "ap@0.5",
    "ap@0.7",
    "bytes_per_frame",
]


def cells() -> list:
    """Every (setting, latency, pose, compensation) evaluated; un-aged settings once ("-")."""
    out = []
    for label, lat, pose in SETTINGS:
        for comp in COMPENSATIONS if lat else ["-"]:
            out.append((label, lat, pose, comp))
    return out


def evaluate_cell(task: dict) -> dict:
    """One policy on one link setting -> its results.csv row."""
    env = hc.parallel_env(task["scenario"], **task["overrides"])
    policy = baselines.make_for(env, task["policy"], **task["params"])
    n = env.n_episodes if task["episodes"] is None else min(task["episodes"], env.n_episodes)
    r = evaluate(env, policy, n)
    row = {k: task[k] for k in ("setting", "latency_frames", "pose_noise", "compensation", "policy")}
    row["param"] = param_key(task["params"])
    for k, v in r.named.items():
        if k in COLUMNS:
            row[k] = f"{v:.4f}"
    row["bytes_per_frame"] = f"{r.bytes_per_frame:.1f}"
    return row


def key(row: dict) -> tuple:
    return (row["setting"], row["compensation"], row["policy"], row["param"])


def tables(rows: list, episodes: str) -> str:
    """Per AP threshold: policies x settings (aged settings as none / velocity / velocity+age)."""
    by = {key(r): r for r in rows}
    lines = [f"# Link effects, uncompensated vs compensated ({episodes})", ""]
    lines.append(
        "Cells of aged settings: `none / velocity / velocity+age` (fusion.compensation; +age: "
        f"fusion.age_weight = {AGE_TAU_S:.3f} s). Bytes: received per receiver per frame, exact links."
    )
    for metric in ("ap@0.3", "ap@0.5", "ap@0.7"):
        lines += ["", f"## {metric.upper()}", ""]
        lines.append("| policy | " + " | ".join(label for label, _, _ in SETTINGS) + " | bytes |")
        lines.append("|---|" + "---|" * (len(SETTINGS) + 1))
        for name, params in POLICIES:
            cells_ = []
            for label, lat, _ in SETTINGS:
                comps = list(COMPENSATIONS) if lat else ["-"]
                vals = [by.get((label, c, name, param_key(params)), {}).get(metric, "") for c in comps]
                cells_.append(" / ".join(f"{float(v):.3f}" if v else "…" for v in vals))
            exact = by.get(("exact", "-", name, param_key(params)), {})
            b = f"{float(exact['bytes_per_frame']) / 1000:.1f} kB" if exact.get("bytes_per_frame") else "…"
            lines.append(f"| {name} {param_key(params) if params else ''} | " + " | ".join(cells_) + f" | {b} |")
    return "\n".join(lines) + "\n"


def plot(rows: list, path: Path) -> None:
    """AP@0.5 and AP@0.7 per setting (x) and policy (line), none dashed, velocity solid."""
    by = {key(r): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=False)
    labels = [label for label, _, _ in SETTINGS]
    for ax, metric in zip(axes, ("ap@0.5", "ap@0.7")):
        for n, (name, params) in enumerate(POLICIES):
            color = f"C{n}"
            for comp, style in (("none", "--"), ("velocity", "-")):
                ys = []
                for label, lat, _ in SETTINGS:
                    r = by.get((label, comp if lat else "-", name, param_key(params)))
                    ys.append(float(r[metric]) if r else math.nan)
                ax.plot(labels, ys, style, color=color, marker="o", label=f"{name} ({comp})")
        ax.set_title(f"{metric.upper()}: dashed uncompensated, solid velocity-compensated")
        ax.set_ylabel(metric.upper())
        ax.tick_params(axis="x", rotation=20)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    with atomic_write(path, ".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


SWEPT_KEYS = ("channel.latency_frames", "channel.pose_noise_m", "channel.pose_noise_deg")  # and every fusion.* key


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked, merged with every setting of the grid,
    before any work (exit 2 naming it); ``args.base`` and ``args.only`` added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--episodes", type=count(1), default=None, help="test episodes (default: the whole split)")
    ap.add_argument("--out", default="docs/results/link_v2xr/compensation", help="output folder")
    ap.add_argument("--policies", default=None, help="comma-separated subset of the policies (default: all)")
    ap.add_argument("--ray", default=None, type=ray_address, help=RAY_HELP)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    base = set_overrides(ap, args.set, args.scenario, {"scene": {"mode": "replay", "split": "test"}})
    args.overrides_keys = [item.split("=", 1)[0].strip() for item in args.set]
    names = [n for n, _ in POLICIES]
    only = names if args.policies is None else args.policies.split(",")
    if set(only) - set(names):
        ap.error(f"--policies: {sorted(set(only) - set(names))} not among {names}")
    swept = sorted(k for k in args.overrides_keys if k in SWEPT_KEYS or k.startswith("fusion."))
    if swept:
        ap.error(f"--set {', '.join(swept)}: link_table sweeps these itself (its grid of latency, pose noise "
                 "and compensation); set them in pareto.py's --latency-frames / --pose-noise-m instead")  # fmt: skip
    for _, lat, pose, comp in cells():  # every setting of the grid, merged as the run builds it
        link = {"latency_frames": lat, "pose_noise_m": pose, "pose_noise_deg": pose}
        set_overrides(ap, [], args.scenario, base=setting_overrides(base, link, comp))
    if "csa_gate" in only:  # the shipped default gate must fit the env's shapes (e.g. comm.max_peers)
        why = misfit(default_gate(args.scenario), baselines.env_spec(make_config(args.scenario, **base)))
        if why:
            print(f"link_table: csa_gate left out: {why}", file=sys.stderr)
            only = [n for n in only if n != "csa_gate"]
    args.base, args.only = base, only
    return args


def setting_overrides(base: dict, link: dict, compensation: str) -> dict:
    """One grid setting's config overrides: its link effects and compensation laid over `base`."""
    return merge_overrides(base, {"channel": link, "fusion": COMPENSATIONS.get(compensation, {})})


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    base, only = args.base, args.only
    out = Path(args.out)
    claim(out, "link_table.py")  # one run at a time in --out (run_folder.py)
    run = {"scenario": args.scenario, "episodes": args.episodes, "set": args.set, "policies": POLICIES}
    record_run(out, run)  # before any row: a rerun compares it
    csv_path = out / "results.csv"
    rows = read_rows(csv_path)
    done = {key(r) for r in rows}
    tasks, order = [], {}
    for label, lat, pose, comp in cells():
        link = {"latency_frames": lat, "pose_noise_m": pose, "pose_noise_deg": pose}
        over = setting_overrides(base, link, comp)
        for name, params in POLICIES:
            if name not in only:
                continue
            task = {
                "scenario": args.scenario,
                "overrides": over,
                "episodes": args.episodes,
                "setting": label,
                "latency_frames": lat,
                "pose_noise": pose,
                "compensation": comp,
                "policy": name,
                "params": params,
            }
            k = (label, comp, name, param_key(params))
            order[k] = len(order)
            if k not in done:
                tasks.append(task)
    keep = row_writer(rows, lambda r: order.get(key(r), len(order)), csv_path, COLUMNS)
    run_tasks(evaluate_cell, tasks, args.ray, "link settings", keep)
    episodes = "whole test split" if args.episodes is None else f"{args.episodes} test episodes"
    atomic_write_text(out / "tables.md", tables(rows, f"{args.scenario}, {episodes}"))
    plot(rows, out / "link.png")
    print(f"wrote {csv_path}, {out / 'tables.md'}, {out / 'link.png'}")


if __name__ == "__main__":
    main()
