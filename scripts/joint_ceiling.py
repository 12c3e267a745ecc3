#!/usr/bin/env python
"""The shared channel's joint ceiling, and how much of it transfers to an independent noise draw.

    python scripts/joint_ceiling.py --out out/joint                   # v2xr_dense, 3 and 6 Mbps, 8 episodes
    python scripts/joint_ceiling.py --quick --out out/joint_q         # a tiny run (tests)

``joint_oracle`` (PRIVILEGED: ``baselines/joint_oracle.py``) chooses per frame which rule every
receiver of the scene follows, together, on the frame's shared channel and ground truth. Draw A is
the frames' own noise (``sensors.noise_draw = 0``), draw B an independent one (``noise_draw = 1``:
the same traffic, weather and lidar covers; fresh detections, misses and clutter). Per rate:

- ``<rule>`` on draw B: every candidate rule of the oracle, on draw B's observations;
- ``joint B``: the oracle on draw B itself (in-sample: fitted to B's noise);
- ``joint A->B``: each receiver following on draw B the rule the oracle chose for it on draw A
  in the same frame (the choice, not its cells, transfers: the rule builds the cells from draw
  B's observation).

The transferable ceiling is ``joint A->B`` minus the best rule on draw B, with its paired 95 %
interval (resampled over episodes, the same draws for every row). Writes into --out, per rate
``rate_<R>/``: results.csv (a row per policy: the headline AP with its interval, bytes received per
receiver and air bytes per frame, the margin over the best rule with its interval), frames/,
choices.csv (how often the oracle's draw-A choice picked each candidate); and ceiling.md in --out.
A rate whose results.csv is complete is skipped on a rerun.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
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
    read_rows,
    set_overrides,
)
from run_folder import claim, record_run

import baselines
import hydracollab_env as hc
from baselines.joint_oracle import CANDIDATES, candidate_label
from hydracollab_env.atomic import atomic_write_csv, atomic_write_text
from hydracollab_env.bootstrap import EpisodeFrames, fmt_interval, verdict
from hydracollab_env.config import HEADLINE_METRICS
from hydracollab_env.evaluation import evaluate
from hydracollab_env.experiments.rows import named_frames_path
from hydracollab_env.progress import progress_bar

COLUMNS = ["policy", "headline", "ci_lo", "ci_hi", "bytes_per_frame", "air_bytes_per_frame"]
COLUMNS += ["margin", "margin_lo", "margin_hi"]
DERIVED = ("joint B", "joint A->B")


class Recording:
    """The oracle acting; the candidate each receiver follows kept per (episode seed, frame)."""

    name = "joint_oracle"
    privileged = True

    def __init__(self, oracle):
        self.oracle, self.table = oracle, {}

    def reset(self, seed: int | None = None) -> None:
        self.oracle.reset(seed)

    def act(self, observations: dict) -> dict:
        out = self.oracle.act(observations)
        frame = self.oracle.env.frame_state.frame
        self.table[(int(frame.episode_seed), int(frame.index))] = self.oracle.choice.copy()
        return out


class Replayed:
    """PRIVILEGED (its table is the oracle's): receiver i follows candidate ``table[(seed, frame)][i]``
    on the current observation."""

    name = "joint A->B"
    privileged = True

    def __init__(self, oracle, table: dict):
        self.oracle, self.table = oracle, table

    def reset(self, seed: int | None = None) -> None:
        self.oracle.reset(seed)

    def act(self, observations: dict) -> dict:
        frame = self.oracle.env.frame_state.frame
        return self.oracle.actions_of(observations, self.table[(int(frame.episode_seed), int(frame.index))])


def headline_of(frames: EpisodeFrames, head: str) -> float:
    """The pooled (dataset-level) headline AP of `frames`: every episode once."""
    return float(frames.named(np.ones((1, frames.n_episodes), dtype=np.int64))[head][0])


def evaluate_rate(args, rate: float, out: Path) -> tuple:
    """The candidates and the oracle on draw B, the oracle's choices on draw A replayed on draw B;
    -> (policy -> EvalResult, head, the draw-A choice counts)."""
    test = {"scene": {"mode": "replay", "split": "test"}, "channel": {"mode": "shared", "rate_mbps": rate}}
    if args.quick:
        test["scene"]["bank_episodes"] = {"train": 2, "test": args.episodes}
    if args.max_cycles:
        test["episode"] = {"max_cycles": args.max_cycles}
    over = merge_overrides(test, args.overrides)
    env_a = hc.parallel_env(args.scenario, **over)
    env_b = hc.parallel_env(args.scenario, **merge_overrides(over, {"sensors": {"noise_draw": 1}}))
    n = min(args.episodes, env_b.n_episodes)
    kw = {"iou": args.iou, "gamma": args.gamma, "reach": args.reach}
    results: dict = {}

    def run(env, policy, name: str):
        r = evaluate(env, policy, n, progress=True, desc=f"{rate:g} Mbps: {name}")
        path = named_frames_path(out, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        r.episode_frames.save(path)
        results[name] = r
        return r

    for k, (name, params) in enumerate(CANDIDATES):
        run(env_b, baselines.make_for(env_b, name, **params), candidate_label(k))
    recorder = Recording(baselines.make_for(env_a, "joint_oracle", **kw))
    evaluate(env_a, recorder, n, progress=True, desc=f"{rate:g} Mbps: joint A")
    oracle_b = baselines.make_for(env_b, "joint_oracle", **kw)
    if not args.skip_in_sample:
        run(env_b, oracle_b, "joint B")
    run(env_b, Replayed(oracle_b, recorder.table), "joint A->B")
    picks = Counter(int(c) for choice in recorder.table.values() for c in choice)
    return results, HEADLINE_METRICS[env_b.config.metric], picks


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    out = Path(args.out)
    claim(out, "joint_ceiling.py")  # one run at a time in --out (run_folder.py)
    out.mkdir(parents=True, exist_ok=True)
    run_meta = {k: getattr(args, k) for k in ("scenario", "episodes", "max_cycles", "iou", "gamma", "reach", "quick")}
    run_meta.update(overrides=args.overrides, skip_in_sample=args.skip_in_sample)
    record_run(out, run_meta)
    boot = args.boot
    labels = [candidate_label(k) for k in range(len(CANDIDATES))]
    policies = labels + [d for d in DERIVED if not (args.skip_in_sample and d == "joint B")]
    by_rate = {}
    for rate in progress_bar(args.rate_mbps, desc="rates"):
        folder = out / f"rate_{rate:g}"
        rows = read_rows(folder / "results.csv")
        if [r["policy"] for r in rows] == policies:
            by_rate[rate] = rows
            continue  # resumed: a rate is written whole, its rows paired with each other
        results, head, picks = evaluate_rate(args, rate, folder)
        frames = {k: r.episode_frames for k, r in results.items()}
        samples = {k: boot.samples(f)[head] for k, f in frames.items()}
        best = max(labels, key=lambda k: headline_of(frames[k], head))
        rows = []
        for name in policies:
            lo, hi = boot.interval(samples[name])
            m_lo, m_hi = boot.interval(samples[name] - samples[best])
            point = headline_of(frames[name], head)
            rows.append(
                {"policy": name, "headline": point, "ci_lo": lo, "ci_hi": hi,
                 "bytes_per_frame": results[name].bytes_per_frame,
                 "air_bytes_per_frame": results[name].air_bytes_per_frame,
                 "margin": point - headline_of(frames[best], head), "margin_lo": m_lo, "margin_hi": m_hi}
            )  # fmt: skip
        total = sum(picks.values())
        choices = [{"candidate": labels[k], "share": picks.get(k, 0) / total} for k in range(len(labels))]
        atomic_write_csv(folder / "choices.csv", choices, ["candidate", "share"])
        atomic_write_csv(folder / "results.csv", rows, COLUMNS)
        by_rate[rate] = rows
    report(by_rate, out, args)


def report(by_rate: dict, out: Path, args) -> None:
    """ceiling.md: per rate, every row with its interval and its margin over the best rule on draw B."""
    lines = [
        "# The shared channel's joint ceiling on an independent noise draw",
        "",
        f"`{args.command}`",
        "",
        f"{args.scenario}, {args.episodes} test episodes, one shared channel. Every row acts on draw B; margins "
        "are over the best candidate rule on draw B, paired 95 % intervals over episodes. PRIVILEGED: the "
        f"joint rows (the oracle maximises the scene's summed frame AP@{args.iou} minus gamma {args.gamma} "
        "times bytes, `baselines/joint_oracle.py`).",
        "",
    ]
    for rate, rows in by_rate.items():
        lines += [f"## {rate:g} Mbps", "", "| policy | AP@0.7 [95 %] | kB a receiver | air kB / frame | "
                  "minus best rule [95 %] | verdict |", "|---|---|---|---|---|---|"]  # fmt: skip
        for r in rows:
            m_lo, m_hi = float(r["margin_lo"]), float(r["margin_hi"])
            joint = r["policy"] in DERIVED
            lines.append(
                f"| {r['policy']}{' (privileged)' if joint else ''} | {float(r['headline']):.3f} "
                f"{fmt_interval(float(r['ci_lo']), float(r['ci_hi']))} | {float(r['bytes_per_frame']) / 1e3:.1f} | "
                f"{float(r['air_bytes_per_frame']) / 1e3:.1f} | {float(r['margin']):+.4f} "
                f"{fmt_interval(m_lo, m_hi, signed=True, digits=4)} | {verdict(m_lo, m_hi) if joint else '-'} |"
            )
        lines.append("")
    lines += [
        "`joint A->B` is the transferable ceiling: the oracle's draw-A choice of rule per receiver and frame, "
        "applied on draw B. `joint B` is in-sample (fitted to draw B's noise).",
    ]
    atomic_write_text(out / "ceiling.md", "\n".join(lines) + "\n")
    print((out / "ceiling.md").read_text())


def check_args(argv: list | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="v2xr_dense", help=SCENARIO_HELP + " (one shared channel)")
    ap.add_argument("--rate-mbps", type=float, nargs="+", default=[3.0, 6.0], help="shared channel rates (Mbps)")
    ap.add_argument("--episodes", type=count(), default=8, help="test episodes (the whole v2xr_dense split: 8)")
    ap.add_argument("--max-cycles", type=count(), default=None, help="frames per episode (default: the preset's)")
    ap.add_argument("--iou", type=float, default=0.7, help="the IoU of the oracle's frame AP")
    ap.add_argument("--gamma", type=float, default=0.0, help="the oracle's byte weight (0: the channel bounds bytes)")
    ap.add_argument("--reach", type=count(0), default=1, help="candidates either side the ascent tries per receiver")
    ap.add_argument("--skip-in-sample", action="store_true", help="leave out the oracle on draw B (half the time)")
    ap.add_argument("--quick", action="store_true", help="2 episodes x 6 frames of a small bank (tests)")
    ap.add_argument("--out", required=True, help="output folder")
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if args.quick:
        args.episodes, args.max_cycles = min(args.episodes, 2), args.max_cycles or 6
    if not 0.0 < args.iou < 1.0 or args.gamma < 0 or any(r <= 0 for r in args.rate_mbps):
        ap.error("--iou in (0, 1), --gamma >= 0 and --rate-mbps > 0")
    args.overrides = set_overrides(ap, args.set, args.scenario)
    args.boot = bootstrap_of(ap, args.bootstrap)
    args.command = "python scripts/joint_ceiling.py " + " ".join(sys.argv[1:] if argv is None else argv)
    return args


if __name__ == "__main__":
    main()
