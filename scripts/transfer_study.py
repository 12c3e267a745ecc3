#!/usr/bin/env python
"""How much of the privileged oracle's headroom transfers: its choices scored on an independent
noise draw of the same frames (fidelity III; the headroom study's transfer tests).

    python scripts/transfer_study.py --out out/transfer                  # 32 test episodes, ~5 min a setting
    python scripts/transfer_study.py --quick --out out/transfer_q        # a tiny run (tests)

``type_oracle`` (PRIVILEGED: it scores each candidate request on the frame's ground truth) picks,
per (receiver, peer slot, frame), one feature type or nothing on the adaptive masks at
``--threshold``. Draw A is the frames' own noise (``sensors.noise_draw = 0``), draw B an
independent one (``noise_draw = 1``: the same traffic, weather, lidar covers, blocked sectors and
pose drift; fresh detections, misses, clutter, offset innovations and pose jitter). On draw B,
every policy's cells are the adaptive masks of draw B's own observation:

- ``fixed <type>``: the fixed gates (the baseline: the best of them, per setting);
- ``oracle B``: the oracle on draw B itself (in-sample: fitted to B's noise);
- ``oracle A->B``: the request it chose on draw A for the same (frame, receiver, peer);
- ``stale oracle``: its draw-B choice of the previous frame (frame 0: the best fixed type);
- ``context oracle``: per (episode, receiver, peer agent) its most frequent draw-A choice (the
  persistent conditions it found, no per-frame truth).

The transferable headroom is ``oracle A->B`` minus the best fixed gate, with its paired 95 %
interval (``hydracollab_env/bootstrap.py``: resampled over episodes, stratified by weather, the
same draws for every policy). Each ``--settings`` entry is a named set of overrides (the
mechanisms' knobs at 0, one at its sourced value, all on), so the table reads as a dose-response.

Writes into --out: results.csv (a row per setting and policy: AP@0.7 with its interval, bytes,
the margin over the best fixed gate with its interval; rewritten atomically per row; a rerun
resumes from it), frames/ (each row's pooled frames), transfer.md and transfer.png.
"""

from __future__ import annotations

import argparse
import copy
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
from baselines.protocol import action, peer_mask
from hydracollab_env.atomic import atomic_write, atomic_write_csv, atomic_write_text
from hydracollab_env.bootstrap import EpisodeFrames, fmt_interval, verdict
from hydracollab_env.config import HEADLINE_METRICS, WORLD_VERSIONS
from hydracollab_env.decision.masks import adaptive_regions
from hydracollab_env.evaluation import evaluate
from hydracollab_env.experiments.rows import named_frames_path
from hydracollab_env.progress import progress_bar

COLUMNS = ["setting", "policy", "headline", "ci_lo", "ci_hi", "bytes_per_frame", "margin", "margin_lo", "margin_hi"]
V2 = copy.deepcopy(WORLD_VERSIONS[2])  # the sourced values (config.py's comments) of world version 2's mechanisms
#: the mechanisms one at a time at their sourced values, and all together
SETTINGS = {
    "v1": {},
    "pose_drift": {"channel": V2["channel"]},
    "offsets": {"sensors": {"offset_correlation": V2["sensors"]["offset_correlation"]}},
    "blockage": {"sensors": {s: V2["sensors"][s] for s in ("lidar", "radar")}},
    "blockage_0.3": {"sensors": {"lidar": {"blockage_prob": 0.3}, "radar": {"blockage_prob": 0.3}}},
    "ghosts": {"sensors": {"radar": {"persistent_ghosts": True}}},  # not in world version 2's defaults
}
#: world version 2's mechanisms together (its defaults)
SETTINGS["all"] = merge_overrides(merge_overrides(SETTINGS["pose_drift"], SETTINGS["offsets"]), SETTINGS["blockage"])
DERIVED = ("oracle A->B", "stale oracle", "context oracle")


class Recording:
    """``type_oracle`` acting, its request of every (episode seed, frame, receiver, peer agent) kept."""

    name = "type_oracle"
    privileged = True

    def __init__(self, env, oracle):
        self.env, self.oracle, self.table = env.unwrapped, oracle, {}

    def reset(self, seed: int | None = None) -> None:
        self.oracle.reset(seed)

    def act(self, observations: dict) -> dict:
        state = self.env.frame_state
        key = (int(state.frame.episode_seed), int(state.frame.index))
        out = {}
        for i, agent in enumerate(self.env.possible_agents):
            if agent in observations:
                req = self.oracle.choose(i, observations[agent])
                for p, j in enumerate(state.geometry.slots[i]):
                    self.table[key + (i, int(j))] = req[p].copy()
                out[agent] = self.oracle.action_for(observations[agent], req)
        return out


class Recorded:
    """PRIVILEGED (its table is the oracle's): the request `lookup(seed, frame, receiver, peer)` ((T,) bool,
    or None: `default`) for every live slot, on the adaptive masks of the current observation."""

    privileged = True

    def __init__(self, env, name: str, lookup, default: np.ndarray, threshold: float):
        self.env, self.name, self.lookup, self.default, self.threshold = env.unwrapped, name, lookup, default, threshold

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, observations: dict) -> dict:
        state = self.env.frame_state
        seed, frame = int(state.frame.episode_seed), int(state.frame.index)
        out = {}
        for i, agent in enumerate(self.env.possible_agents):
            if agent not in observations:
                continue
            obs, live = observations[agent], peer_mask(observations[agent])
            req = np.zeros((len(live), len(self.default)), dtype=bool)
            for p, j in enumerate(state.geometry.slots[i]):
                if live[p]:
                    got = self.lookup(seed, frame, i, int(j))
                    req[p] = self.default if got is None else got
            out[agent] = action(req, adaptive_regions(obs, req, self.threshold), live)
        return out


def context_table(table: dict) -> dict:
    """(seed, receiver, peer) -> the most frequent request over the episode's frames (ties: the first seen)."""
    votes: dict = {}
    for (seed, _, i, j), req in table.items():
        votes.setdefault((seed, i, j), Counter())[tuple(bool(x) for x in req)] += 1
    return {k: np.array(c.most_common(1)[0][0], dtype=bool) for k, c in votes.items()}


def evaluate_setting(args, setting: str, out: Path) -> tuple:
    """Draw B's fixed gates, the oracle's tables on draws A and B (its draw-B run is ``oracle B``), and
    the derived policies on draw B; -> (policy -> EpisodeFrames, headline column)."""
    test = {"scene": {"mode": "replay", "split": "test", "bank_episodes": {"train": 32, "test": args.episodes}}}
    if args.max_cycles:
        test["episode"] = {"max_cycles": args.max_cycles}
    over = merge_overrides(test, merge_overrides(args.overrides, SETTINGS[setting]))
    env_a = hc.parallel_env(args.scenario, **over)
    env_b = hc.parallel_env(args.scenario, **merge_overrides(over, {"sensors": {"noise_draw": 1}}))
    types = env_b.config.feature_types
    head = HEADLINE_METRICS[env_b.config.metric]
    n = min(args.episodes, env_b.n_episodes)
    frames: dict = {}

    def run(env, policy, name: str) -> None:
        r = evaluate(env, policy, n, progress=True, desc=f"{setting}: {name}")
        path = named_frames_path(out, setting, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        r.episode_frames.save(path)
        frames[name] = r.episode_frames

    for t in types:
        run(
            env_b,
            baselines.make_for(env_b, "fixed_gate", type=t, cells="adaptive", threshold=args.threshold),
            f"fixed {t}",
        )
    tables = {}
    for label, env in (("A", env_a), ("B", env_b)):
        oracle = baselines.make_for(
            env, "type_oracle", gamma=args.gamma, threshold=args.threshold, ap_value=args.ap_value
        )
        recorder = Recording(env, oracle)
        if label == "B":
            run(env, recorder, "oracle B")
        else:
            evaluate(env, recorder, n, progress=True, desc=f"{setting}: oracle A")
        tables[label] = recorder.table
    best = max((f"fixed {t}" for t in types), key=lambda k: headline_of(frames[k], head))
    default = np.array([f"fixed {t}" == best for t in types], dtype=bool)
    table_a, table_b, context = tables["A"], tables["B"], context_table(tables["A"])
    lookups = {
        "oracle A->B": lambda s, f, i, j: table_a.get((s, f, i, j)),
        "stale oracle": lambda s, f, i, j: table_b.get((s, f - 1, i, j)) if f > 0 else None,
        "context oracle": lambda s, f, i, j: context.get((s, i, j)),
    }
    for name, lookup in lookups.items():
        run(env_b, Recorded(env_b, name, lookup, default, args.threshold), name)
    return frames, head


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    out = Path(args.out)
    claim(out, "transfer_study.py")  # one run at a time in --out (run_folder.py)
    out.mkdir(parents=True, exist_ok=True)
    run = {k: getattr(args, k) for k in ("scenario", "episodes", "max_cycles", "threshold", "gamma", "ap_value")}
    run["overrides"] = args.overrides
    record_run(out, run)
    boot = args.boot
    types = hc.make_config(args.scenario).feature_types
    policies = [f"fixed {t}" for t in types] + ["oracle B", *DERIVED]
    rows = [r for r in read_rows(out / "results.csv") if r["setting"] in args.settings]
    for setting in progress_bar(args.settings, desc="transfer settings"):
        if all(any(r["setting"] == setting and r["policy"] == p for r in rows) for p in policies):
            continue  # resumed: a setting is written whole, its rows paired with each other
        rows = [r for r in rows if r["setting"] != setting]
        frames, head = evaluate_setting(args, setting, out)
        samples = {k: boot.samples(f)[head] for k, f in frames.items()}
        best = max((f"fixed {t}" for t in types), key=lambda k: headline_of(frames[k], head))
        for name in policies:
            lo, hi = boot.interval(samples[name])
            m_lo, m_hi = boot.interval(samples[name] - samples[best])
            point = headline_of(frames[name], head)
            rows.append(
                {"setting": setting, "policy": name, "headline": point, "ci_lo": lo, "ci_hi": hi,
                 "bytes_per_frame": float(np.mean(frames[name].frame_bytes)),
                 "margin": point - headline_of(frames[best], head), "margin_lo": m_lo, "margin_hi": m_hi}
            )  # fmt: skip
        atomic_write_csv(out / "results.csv", rows, COLUMNS)
    report(rows, out, args)


def headline_of(frames: EpisodeFrames, head: str) -> float:
    """The pooled (dataset-level) headline AP of `frames`: every episode once."""
    ones = np.ones((1, frames.n_episodes), dtype=np.int64)
    return float(frames.named(ones)[head][0])


def report(rows: list, out: Path, args) -> None:
    """transfer.md (the table per setting, the transferable headroom's verdict) and transfer.png."""
    lines = [
        "# Transfer of the oracle's headroom to an independent noise draw",
        "",
        f"`{args.command}`",
        "",
        f"{args.scenario}, {args.episodes} test episodes, adaptive masks at lambda {args.threshold}, the oracle's "
        f"gamma {args.gamma}, maximising the {'per-frame AP' if args.ap_value == 'frame' else 'dataset value'}"
        f" (`--ap-value {args.ap_value}`). Every policy acts on draw B; margins are over the setting's best fixed "
        "gate, with paired 95 % intervals over episodes (stratified by weather). PRIVILEGED: every oracle row.",
        "",
        "| setting | policy | AP@0.7 [95 %] | kB / frame | minus best fixed [95 %] | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        m_lo, m_hi = float(r["margin_lo"]), float(r["margin_hi"])
        lines.append(
            f"| {r['setting']} | {r['policy']} | {float(r['headline']):.3f} "
            f"{fmt_interval(float(r['ci_lo']), float(r['ci_hi']))} | {float(r['bytes_per_frame']) / 1e3:.1f} | "
            f"{float(r['margin']):+.4f} {fmt_interval(m_lo, m_hi, signed=True, digits=4)} | "
            f"{verdict(m_lo, m_hi) if not r['policy'].startswith('fixed') else '-'} |"
        )
    lines += [
        "",
        "The transferable headroom is the `oracle A->B` row: the oracle's own choice, made on draw A, scored "
        "on draw B. `oracle B` is in-sample (fitted to draw B's noise); the `stale oracle` tests what persists "
        "from one frame to the next, the `context oracle` what persists over an episode.",
    ]
    atomic_write_text(out / "transfer.md", "\n".join(lines) + "\n")
    figure(rows, out / "transfer.png")
    print(f"wrote {out / 'results.csv'}, {out / 'transfer.md'}, {out / 'transfer.png'}")


def figure(rows: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(dict.fromkeys(r["setting"] for r in rows))
    shown = ["oracle B", *DERIVED]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.8 / len(shown)
    for k, pol in enumerate(shown):
        mine = [next((r for r in rows if r["setting"] == s and r["policy"] == pol), None) for s in settings]
        x = np.arange(len(settings)) + (k - (len(shown) - 1) / 2) * width
        y = np.array([float(r["margin"]) if r else np.nan for r in mine])
        lo = np.array([float(r["margin_lo"]) if r else np.nan for r in mine])
        hi = np.array([float(r["margin_hi"]) if r else np.nan for r in mine])
        ax.bar(x, y, width, label=pol, yerr=[y - lo, hi - y], capsize=2)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(settings)), settings)
    ax.set_ylabel("AP@0.7 minus the best fixed gate")
    ax.set_title("Oracle headroom on draw B (privileged), 95 % paired intervals")
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def check_args(argv: list | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/transfer", help="output folder (results.csv, transfer.md, transfer.png)")
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--episodes", type=count(1), default=32, help="test-split episodes (the test bank's size)")
    ap.add_argument("--max-cycles", type=count(0), default=0, help="frames per episode (0: the preset's)")
    ap.add_argument("--threshold", type=float, default=0.3, help="lambda of the adaptive masks")
    ap.add_argument("--gamma", type=float, default=1.0, help="the oracle's bandwidth weight")
    ap.add_argument(
        "--ap-value",
        default="frame",
        choices=["frame", "dataset"],
        help="what the oracle maximises: per-frame AP, or the frame's value to the dataset AP (reward.ap_value)",
    )
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS), help="settings to run")
    ap.add_argument("--quick", action="store_true", help="a tiny run: 2 episodes of 6 frames, settings v1 and all")
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if args.quick:
        args.episodes, args.max_cycles = min(args.episodes, 2), args.max_cycles or 6
        if args.settings == list(SETTINGS):
            args.settings = ["v1", "all"]
    args.overrides = set_overrides(ap, args.set, [args.scenario])
    for setting in args.settings:  # every setting's config, checked before any work
        set_overrides(ap, args.set, [args.scenario], base=SETTINGS[setting])
    args.boot = bootstrap_of(ap, args.bootstrap)
    args.command = "python scripts/transfer_study.py " + " ".join(sys.argv[1:] if argv is None else argv)
    return args


if __name__ == "__main__":
    main()
