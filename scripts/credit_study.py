#!/usr/bin/env python
"""Does a per-frame score order policies as the tables' dataset-level AP orders them? (fidelity III)

    python scripts/credit_study.py --out out/credit                 # 32 test episodes, ~5 min
    python scripts/credit_study.py --quick --out out/credit_q       # a tiny run (tests)

Every rule and fixed gate of the list below runs on the same test episodes; for each, three
numbers at IoU ``--iou``: the dataset-level AP (every receiver-frame's boxes sorted together: what
the tables report), the mean per-frame AP (what ``reward.ap_value = "frame"`` scores: v1's reward,
option and peer credit, ``type_oracle``), and the mean dataset value (``reward.ap_value =
"dataset"``: each frame's first-order contribution to the dataset AP of the train split's reference
pool, ``reward/dataset_value.py``). The agreement of each per-frame score's ordering with the
dataset AP's is Spearman's rho and Kendall's tau across the policies, with 95 % intervals from the
paired bootstrap over episodes (stratified by weather; the same draws for every policy); the pairs
each score orders the other way round are listed with the paired interval of both differences.

Writes into --out: results.csv (a row per policy), agreement.csv (a row per score), credit.md and
credit.png (each per-frame score against the dataset AP). Rerunning recomputes (a few minutes).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from cli import (
    add_bootstrap_argument,
    add_progress_argument,
    add_set_argument,
    bootstrap_of,
    count,
    merge_overrides,
    set_overrides,
)
from run_folder import claim

import baselines
import hydracollab_env as hc
from hydracollab_env.atomic import atomic_write, atomic_write_csv, atomic_write_text
from hydracollab_env.bootstrap import fmt_interval
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.envs.dataset_pool import dataset_table
from hydracollab_env.evaluation import evaluate
from hydracollab_env.reward.dataset_value import frame_values
from hydracollab_env.reward.metrics import frame_ap_batch

#: (label, registry name, params): the deployable rules and fixed gates of the comparison tables
POLICIES = [
    ("no_comm", "no_comm", {}),
    ("late_only", "late_only", {}),
    ("upper_bound", "upper_bound", {}),
    *[(f"where2comm {lam}", "where2comm", {"threshold": lam}) for lam in (0.1, 0.3, 0.5, 0.7)],
    *[(f"fixed {t} (adaptive)", "fixed_gate", {"type": t, "cells": "adaptive"}) for t in V2X_TYPES],
    *[(f"fixed {t} (where2comm cells)", "fixed_gate", {"type": t}) for t in V2X_TYPES],
    ("hydracollab_rule", "hydracollab_rule", {}),
]
SCORES = ("per-frame AP", "dataset value")
COLUMNS = ["policy", "dataset_ap", "dataset_ap_lo", "dataset_ap_hi", "frame_ap", "frame_ap_lo", "frame_ap_hi",
           "dataset_value", "dataset_value_lo", "dataset_value_hi", "bytes_per_frame"]  # fmt: skip


def ranks(x: np.ndarray) -> np.ndarray:
    """(..., n) ranks along the last axis (ties: mean rank)."""
    order = np.argsort(x, axis=-1, kind="stable")
    r = np.empty_like(x, dtype=np.float64)
    np.put_along_axis(r, order, np.arange(x.shape[-1], dtype=np.float64) * np.ones_like(x), axis=-1)
    return r


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman's rho of a and b (..., n) along the last axis."""
    ra, rb = ranks(a), ranks(b)
    ra, rb = ra - ra.mean(-1, keepdims=True), rb - rb.mean(-1, keepdims=True)
    return (ra * rb).sum(-1) / np.sqrt((ra**2).sum(-1) * (rb**2).sum(-1))


def kendall(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Kendall's tau-a of a and b (..., n): concordant minus discordant pairs over all pairs."""
    n = a.shape[-1]
    i, j = np.triu_indices(n, 1)
    s = np.sign(a[..., i] - a[..., j]) * np.sign(b[..., i] - b[..., j])
    return s.sum(-1) / (n * (n - 1) / 2)


def run_policy(env, name: str, params: dict, n: int, table, iou: float) -> tuple:
    """(EvalResult, per receiver-frame [episode, per-frame AP, dataset value] (F, 3)) of one policy."""
    rows = []

    def record(e, _frames):
        u = e.unwrapped
        det = [u.last_detections[a] for a in u.possible_agents]
        gt = [u.last_gt[a] for a in u.possible_agents]
        k = record.episode
        for ap, v in zip(frame_ap_batch(det, gt, iou, u.config.metric), frame_values(det, gt, table)):
            rows.append((k, ap, v))

    record.episode = 0
    policy = baselines.make_for(env, name, **params)

    class Counting:  # tells `record` which episode (position) the frames belong to
        def __init__(self, inner):
            self.inner, self.name = inner, getattr(inner, "name", name)

        def reset(self, seed=None):
            record.episode = int(seed or 0)
            self.inner.reset(seed)

        def act(self, obs):
            return self.inner.act(obs)

    result = evaluate(env, Counting(policy), n, progress=True, desc=name, on_step=record)
    return result, np.array(rows, dtype=np.float64)


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    out = Path(args.out)
    claim(out, "credit_study.py")  # one run at a time in --out (run_folder.py)
    out.mkdir(parents=True, exist_ok=True)
    over = {"scene": {"mode": "replay", "split": "test", "bank_episodes": {"train": 32, "test": args.episodes}}}
    over["reward"] = {"iou": args.iou}
    if args.max_cycles:
        over["episode"] = {"max_cycles": args.max_cycles}
    env = hc.parallel_env(args.scenario, **merge_overrides(over, args.overrides))
    table = dataset_table(env.unwrapped.config)
    n = min(args.episodes, env.n_episodes)
    boot = args.boot
    head = f"ap@{args.iou:g}"
    samples, per_frame, points, byte_means = {}, {}, {}, {}
    for label, name, params in POLICIES:
        result, frames = run_policy(env, name, params, n, table, args.iou)
        ef = result.episode_frames
        counts = boot.counts(ef.strata)  # (B, E) episode multiplicities of every draw
        w = counts[:, frames[:, 0].astype(np.int64)]  # (B, F)
        samples[label] = {
            "dataset_ap": boot.samples(ef)[head],
            "frame_ap": (w @ frames[:, 1]) / w.sum(1),
            "dataset_value": (w @ frames[:, 2]) / w.sum(1),
        }
        points[label] = {
            "dataset_ap": result.named[head],
            "frame_ap": frames[:, 1].mean(),
            "dataset_value": frames[:, 2].mean(),
        }
        byte_means[label] = result.bytes_per_frame
        per_frame[label] = frames
    rows = []
    for label in samples:
        r = {"policy": label, "bytes_per_frame": byte_means[label]}
        for k in ("dataset_ap", "frame_ap", "dataset_value"):
            lo, hi = boot.interval(samples[label][k])
            r.update({k: points[label][k], f"{k}_lo": lo, f"{k}_hi": hi})
        rows.append(r)
    atomic_write_csv(out / "results.csv", rows, COLUMNS)
    labels = list(samples)
    truth = np.stack([samples[p]["dataset_ap"] for p in labels], axis=-1)  # (B, n)
    truth_pt = np.array([points[p]["dataset_ap"] for p in labels])
    agreement, flips = [], {}
    for score, key in zip(SCORES, ("frame_ap", "dataset_value")):
        x = np.stack([samples[p][key] for p in labels], axis=-1)
        x_pt = np.array([points[p][key] for p in labels])
        rho, tau = spearman(truth, x), kendall(truth, x)
        agreement.append(
            {"score": score, "spearman": float(spearman(truth_pt, x_pt)), "spearman_lo": boot.interval(rho)[0],
             "spearman_hi": boot.interval(rho)[1], "kendall": float(kendall(truth_pt, x_pt)),
             "kendall_lo": boot.interval(tau)[0], "kendall_hi": boot.interval(tau)[1]}
        )  # fmt: skip
        pairs = [(i, j) for i in range(len(labels)) for j in range(len(labels)) if truth_pt[i] > truth_pt[j]]
        flips[score] = [
            (labels[i], labels[j], truth[:, i] - truth[:, j], x[:, i] - x[:, j], truth_pt[i] - truth_pt[j],
             x_pt[i] - x_pt[j]) for i, j in pairs if x_pt[i] < x_pt[j]
        ]  # fmt: skip
    atomic_write_csv(out / "agreement.csv", agreement, list(agreement[0]))
    report(args, out, rows, agreement, flips, boot, head)
    figure(rows, out / "credit.png", head)


def report(args, out: Path, rows: list, agreement: list, flips: dict, boot, head: str) -> None:
    lines = [
        "# Which per-frame score orders policies as the dataset AP does",
        "",
        f"`{args.command}`",
        "",
        f"{args.scenario}, {args.episodes} test episodes, IoU {args.iou:g}; 95 % intervals from the paired bootstrap "
        "over episodes (stratified by weather). *dataset AP*: the tables' AP, every receiver-frame pooled; "
        '*per-frame AP*: the mean over receiver-frames of each frame\'s own AP (`reward.ap_value = "frame"`); '
        "*dataset value*: the mean of each frame's first-order value to the train split's reference pool "
        '(`reward.ap_value = "dataset"`).',
        "",
        f"| policy | dataset {head} | per-frame AP | dataset value | kB / frame |",
        "|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: -r["dataset_ap"]):
        cells = [f"{r[k]:.4f} {fmt_interval(r[k + '_lo'], r[k + '_hi'], digits=4)}" for k in COLUMNS[1:10:3]]
        lines.append(f"| {r['policy']} | {' | '.join(cells)} | {r['bytes_per_frame'] / 1e3:.1f} |")
    lines += ["", "## Agreement with the dataset AP's ordering", "",
              "| score | Spearman's rho [95 %] | Kendall's tau [95 %] |", "|---|---|---|"]  # fmt: skip
    for a in agreement:
        lines.append(f"| {a['score']} | {a['spearman']:.3f} {fmt_interval(a['spearman_lo'], a['spearman_hi'])} | "
                     f"{a['kendall']:.3f} {fmt_interval(a['kendall_lo'], a['kendall_hi'])} |")  # fmt: skip
    for score, pairs in flips.items():
        lines += ["", f"### Pairs the {score} orders the other way round ({len(pairs)})", ""]
        if not pairs:
            lines.append("None.")
            continue
        lines += ["| A | B | dataset AP A − B [95 %] | score A − B [95 %] |", "|---|---|---|---|"]
        for a, b, dt, ds, dt_pt, ds_pt in sorted(pairs, key=lambda p: -abs(p[4])):
            lines.append(f"| {a} | {b} | {dt_pt:+.4f} {fmt_interval(*boot.interval(dt), signed=True, digits=4)} | "
                         f"{ds_pt:+.4f} {fmt_interval(*boot.interval(ds), signed=True, digits=4)} |")  # fmt: skip
    atomic_write_text(out / "credit.md", "\n".join(lines) + "\n")
    print(f"wrote {out / 'results.csv'}, {out / 'agreement.csv'}, {out / 'credit.md'}, {out / 'credit.png'}")


def figure(rows: list, path: Path, head: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    x = np.array([r["dataset_ap"] for r in rows])
    for ax, key, title in zip(axes, ("frame_ap", "dataset_value"), SCORES):
        y = np.array([r[key] for r in rows])
        ax.scatter(x, y, s=14)
        for r in rows:
            ax.annotate(r["policy"], (r["dataset_ap"], r[key]), fontsize=5)
        ax.set_xlabel(f"dataset {head}")
        ax.set_ylabel(title)
        ax.set_title(f"{title} against the dataset AP")
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def check_args(argv: list | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/credit", help="output folder (results.csv, agreement.csv, credit.md, .png)")
    ap.add_argument("--scenario", default="v2xr", choices=["v2xr", "v2xr_dense"], help="a lidar / radar preset")
    ap.add_argument("--episodes", type=count(1), default=32, help="test-split episodes (the test bank's size)")
    ap.add_argument("--max-cycles", type=count(0), default=0, help="frames per episode (0: the preset's)")
    ap.add_argument("--iou", type=float, default=0.7, help="the IoU threshold (the headline's)")
    ap.add_argument("--quick", action="store_true", help="a tiny run: 2 episodes of 6 frames")
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if not 0 < args.iou < 1:
        ap.error(f"--iou: expected (0, 1), got {args.iou}")
    if args.quick:
        args.episodes, args.max_cycles = min(args.episodes, 2), args.max_cycles or 6
    args.overrides = set_overrides(ap, args.set, [args.scenario])
    args.boot = bootstrap_of(ap, args.bootstrap)
    args.command = "python scripts/credit_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    return args


if __name__ == "__main__":
    main()
