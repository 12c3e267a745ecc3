#!/usr/bin/env python
"""What the oracle knows that a policy can see: how much of type_oracle's headroom over the fixed
gates a gate recovers from its observation, from less, or (a privileged probe) from more.

    python scripts/headroom_study.py --out out/headroom            # ~40 min on 2 cores
    python scripts/headroom_study.py --quick --out out/headroom_q  # a tiny run (tests)

1. Labels: ``type_oracle`` (PRIVILEGED: it scores each candidate request on the frame's ground
   truth, at ``--gamma`` and the adaptive masks at ``--threshold``) chooses per (receiver, peer
   slot) on ``--train-episodes`` episodes of the train split.
2. Students: the gate's network (``agents/csa_gate.py``, untrained) learns those choices,
   supervised (``agents/training/imitation.py``), from each input set: ``full`` (the
   observation), ``no_peer_maps``, ``no_own_maps``, and ``privileged`` (the observation plus the
   episode's true weather and every agent's lidar condition: a probe, not a policy).
3. Test: every student, the fixed gates, the RL gates (``--rl``: checkpoints, e.g. the runs of a
   learning curve) and the oracle act on the same ``--test-episodes`` episodes of the test split
   (a bank of that many episodes), all on the adaptive masks at ``--threshold``.

Writes into --out: results.csv (one row per policy: headline AP with its paired 95 % interval,
bytes, the share of "nothing", its margin over the best fixed gate and the share of the oracle's
headroom it recovers, each with its interval; rewritten atomically per row; rerunning resumes),
frames/ (each policy's pooled frames: the bootstrap's input), students/ (each student's weights,
losses and label accuracy), study.md and headroom.png (headroom recovered by input set; the RL
gates' margin over fixed lidar+radar against their training frames). How much of the oracle's
headroom transfers to an independent noise draw of the same frames (the part a policy could learn):
``scripts/transfer_study.py``. Intervals: the paired
bootstrap of ``hydracollab_env/bootstrap.py`` (``--bootstrap N`` resamples); widths are also given
over the first 8 test episodes, the preset's split before this study.
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import numpy as np
import torch
from cli import (
    SCENARIO_HELP,
    add_bootstrap_argument,
    add_progress_argument,
    add_set_argument,
    bootstrap_of,
    count,
    finite_at_least,
    merge_overrides,
    read_own,
    read_rows,
    seed_value,
    set_overrides,
)
from run_folder import claim, record_run

import baselines
import hydracollab_env as hc
from agents import checkpoint as ckpt
from agents.csa_gate import CSAGate, GateConfig
from agents.policy import CSAGatePolicy
from agents.training import imitation
from hydracollab_env.atomic import atomic_write, atomic_write_csv, atomic_write_text
from hydracollab_env.bootstrap import EpisodeFrames, PairedBootstrap, fmt_interval, verdict
from hydracollab_env.config import SENSOR_KINDS
from hydracollab_env.evaluation import evaluate
from hydracollab_env.experiments.rows import named_frames_path
from hydracollab_env.sensing.self_report import DEGRADED_FACTOR, FLAG_REACH, report_sensors, sensor_reports
from hydracollab_env.sensing.sensors import lidar_conditions

COLUMNS = [
    "name", "kind", "privileged", "train_frames", "headline", "ci_lo", "ci_hi", "bytes_per_frame", "nothing",
    "margin", "margin_lo", "margin_hi", "recovered", "recovered_lo", "recovered_hi", "margin_lo_8", "margin_hi_8",
    "accuracy", "accuracy_test",
]  # fmt: skip
BEFORE = 8  # the test episodes of the preset's split before this study: the widths' "before"


def test_overrides(args) -> dict:
    """The test split of --test-episodes episodes; its peers' sensor reports observed (comm.sensor_info: it
    changes no outcome, only adds the report to the observation and the pre-round bytes) for the students
    and gates that read them."""
    over = {"scene": {"mode": "replay", "split": "test", "bank_episodes": {"train": 32, "test": args.test_episodes}}}
    over["comm"] = {"sensor_info": True}
    if args.max_cycles:
        over["episode"] = {"max_cycles": args.max_cycles}
    return merge_overrides(over, args.overrides)


def train_overrides(args) -> dict:
    over = {"scene": {"mode": "replay", "split": "train"}, "comm": {"sensor_info": True}}
    if args.max_cycles:
        over["episode"] = {"max_cycles": args.max_cycles}
    if args.bank_episodes:
        over["scene"]["bank_episodes"] = {"train": args.bank_episodes, "test": args.test_episodes}
    return merge_overrides(over, args.overrides)


def policies(env, args, students: dict) -> list:
    """(name, kind, privileged, train_frames, make) of every policy the study compares."""
    lam = args.threshold
    out = [
        (f"fixed {t}", "fixed", False, 0, lambda t=t: baselines.make_for(env, "fixed_gate", type=t, cells="adaptive",
                                                                         threshold=lam))
        for t in env.config.feature_types
    ]  # fmt: skip
    out.append(("type_oracle", "oracle", True, 0,
                lambda: baselines.make_for(env, "type_oracle", gamma=args.gamma, threshold=lam)))  # fmt: skip
    for path in args.rl:
        gate, meta = ckpt.load(path)
        name = f"RL {Path(path).stem} ({meta.get('train_frames', 0)} frames)"
        # the learning curve: the paper's gate (types, the observation alone) at the oracle's gamma; any other
        # gate (another gamma, the modes, sensor reports, link features) is a point of panel (b) only
        paper = gate.cfg.options == "types" and not gate.cfg.sensor_info and not gate.cfg.link
        kind = "rl" if paper and float(meta.get("gamma", -1)) == args.gamma else "rl_variant"
        out.append((name, kind, False, int(meta.get("train_frames", 0)),
                    lambda p=path: baselines.make_for(env, "csa_gate", checkpoint=p, threshold=lam)))  # fmt: skip
    for inputs, model in students.items():
        privileged = inputs == "privileged"
        make = (lambda m=model: imitation.ProbePolicy(env, m, lam)) if privileged else (
            lambda m=model: CSAGatePolicy(model=m, threshold=lam))  # fmt: skip
        out.append((f"imitation {inputs}", "imitation", privileged, 0, make))
    return out


def train_students(args, out: Path, env) -> dict:
    """Each input set's student, trained (or loaded from --out/students/)."""
    folder = out / "students"
    cfg = GateConfig.for_env(env)
    models, todo = {}, []
    for inputs in args.inputs:
        torch.manual_seed(args.seed)
        model = imitation.student(cfg, inputs, cfg.sensor_info)
        path = folder / f"{inputs}.pt"
        if path.exists():
            try:
                model.load_state_dict(student_blob(path)["state_dict"])
            except RuntimeError as exc:  # weights of another shape or set of keys
                raise SystemExit(f"{path}: not this study's student ({str(exc)[:200]}); remove it") from None
            model.eval()
        else:
            todo.append((inputs, model, path))
        models[inputs] = model
    if todo:
        train_env = hc.parallel_env(args.scenario, **train_overrides(args))
        teacher = baselines.make_for(train_env, "type_oracle", gamma=args.gamma, threshold=args.threshold)
        n = min(args.train_episodes, train_env.n_episodes)
        data = imitation.collect(train_env, teacher, list(range(n)))
        labels = data.labels[data.labels >= 0]
        shares = np.bincount(labels.numpy(), minlength=cfg.n_options) / max(len(labels), 1)
        print(f"labels: {len(data)} receiver-frames; option shares {np.round(shares, 3).tolist()} (nothing last)")
        for inputs, model, path in todo:
            losses = imitation.train(model, data, args.epochs, seed=args.seed)
            acc = imitation.accuracy(model, data)
            with atomic_write(path, suffix=".pt") as tmp:
                torch.save({"state_dict": model.state_dict(), "losses": losses, "train_accuracy": acc,
                            "label_shares": shares.tolist(), "samples": len(data)}, tmp)  # fmt: skip
            print(f"student {inputs}: loss {losses[0]:.3f} -> {losses[-1]:.3f}, train accuracy {acc:.3f}")
    return models


def held_out_accuracy(args, out: Path, env, students: dict) -> dict:
    """Each student's share of the test split's slots where its top option is the oracle's (the labels
    drawn on the test episodes, as on the train ones), the majority option's share beside it: how much
    of the oracle's choice each input set predicts. Cached in --out/test_accuracy.json."""
    path = out / "test_accuracy.json"
    text = read_own(path)
    got = {} if text is None else json.loads(text)
    todo = [k for k in students if k not in got]
    if todo:
        teacher = baselines.make_for(env, "type_oracle", gamma=args.gamma, threshold=args.threshold)
        data = imitation.collect(env, teacher, list(range(min(args.test_episodes, env.n_episodes))))
        labels = data.labels[data.labels >= 0].numpy()
        shares = np.bincount(labels, minlength=next(iter(students.values())).cfg.n_options) / max(len(labels), 1)
        got.update({"majority": float(shares.max()), "shares": shares.tolist(), "slots": int(len(labels))})
        for k in todo:
            got[k] = imitation.accuracy(students[k], data)
        atomic_write_text(path, json.dumps(got, indent=1))
    return got


def student_info(out: Path, inputs: str) -> dict:
    path = out / "students" / f"{inputs}.pt"
    return student_blob(path) if path.exists() else {}


def student_blob(path: Path) -> dict:
    """A student this script saved (weights only: no pickle runs), with finite weights; anything else at
    `path` (truncated, random, a zip that is no torch file, a pickle) stops the script naming it."""
    try:
        blob = torch.load(io.BytesIO(read_own(path, binary=True)), weights_only=True)
        weights = blob["state_dict"]
        ok = isinstance(weights, dict) and all(torch.is_tensor(v) and torch.isfinite(v).all() for v in weights.values())
    except Exception as exc:  # torch.load raises many kinds on a file it cannot read
        raise SystemExit(
            f"{path}: not a student this script saved ({type(exc).__name__}); remove it to train it again"
        ) from None
    if not ok:
        raise SystemExit(f"{path}: a student's weights are not finite tensors; remove it to train it again")
    return blob


def analyse(rows: list, frames: dict, samples: dict, boot: PairedBootstrap, head: str) -> list:
    """Rows with each policy's interval, its margin over the best fixed gate and the share of the
    oracle's headroom it recovers (both paired, per draw; `samples`: each policy's ``boot.samples``), and
    the margin's interval over 8 episodes."""
    fixed = [r for r in rows if r["kind"] == "fixed"]
    best = max(fixed, key=lambda r: float(r["headline"]))
    oracle = next((r for r in rows if r["kind"] == "oracle"), None)
    s = samples
    n_eps = frames[best["name"]].n_episodes
    before = min(BEFORE, n_eps)
    s8 = {n: boot.samples(f.first(before)) for n, f in frames.items()}
    out = []
    for r in rows:
        name = r["name"]
        x, bf = s[name][head], s[best["name"]][head]
        lo, hi = boot.interval(x)
        m_lo, m_hi = boot.interval(x - bf)
        m8 = boot.interval(s8[name][head] - s8[best["name"]][head])
        r = {**r, "ci_lo": lo, "ci_hi": hi, "margin": float(r["headline"]) - float(best["headline"])}
        r.update(margin_lo=m_lo, margin_hi=m_hi, margin_lo_8=m8[0], margin_hi_8=m8[1])
        if oracle is not None:
            gap = s[oracle["name"]][head] - bf
            with np.errstate(divide="ignore", invalid="ignore"):
                share = np.where(np.abs(gap) > 1e-9, (x - bf) / gap, np.nan)
            point_gap = float(oracle["headline"]) - float(best["headline"])
            r["recovered"] = (float(r["headline"]) - float(best["headline"])) / point_gap if point_gap else np.nan
            r["recovered_lo"], r["recovered_hi"] = boot.interval(share)
        out.append(r)
    return out


def figure(rows: list, path: Path, title: str, majority: float | None = None) -> None:
    """headroom.png: (a) how much of the oracle's choice each input set predicts (test label accuracy, the
    majority option's share drawn); (b) each policy's AP margin over the best fixed gate with its paired
    95 % interval (privileged ones hollow); (c) the RL gate's margin against its training frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(16, 4.8), dpi=110, gridspec_kw={"width_ratios": [1, 1.6, 1.1]})
    imit = [r for r in rows if r["kind"] == "imitation" and r.get("accuracy_test") not in (None, "")]
    if imit:
        names = [r["name"].replace("imitation ", "") for r in imit]
        acc = [float(r["accuracy_test"]) for r in imit]
        colours = ["#bbbbbb" if r["privileged"] == "True" else "#1f77b4" for r in imit]
        a.bar(range(len(imit)), acc, color=colours)
        a.set_xticks(range(len(imit)), [n + (" (privileged)" if r["privileged"] == "True" else "")
                                        for n, r in zip(names, imit)], rotation=30, ha="right", fontsize=7)  # fmt: skip
        if majority is not None:
            a.axhline(majority, color="k", ls="--", lw=1, label=f"the oracle's most frequent option ({majority:.3f})")
            a.legend(fontsize=7, loc="lower right")
        a.set_ylim(0, max(acc + [majority or 0]) * 1.25)
        a.set_ylabel("share of test slots: student's top option = the oracle's")
        a.set_title("(a) the oracle's choice, predicted from each input set", fontsize=9)
        a.grid(alpha=0.3, axis="y")
    shown = [r for r in rows if r["kind"] in ("imitation", "rl", "rl_variant", "oracle")]
    for k, r in enumerate(shown):
        m, lo, hi = float(r["margin"]), float(r["margin_lo"]), float(r["margin_hi"])
        apart = r["privileged"] == "True"
        colour = {"imitation": "#1f77b4", "rl": "#ff7f0e", "rl_variant": "#d62728", "oracle": "#555555"}[r["kind"]]
        b.errorbar([k], [m], yerr=[[m - lo], [hi - m]], fmt="s" if apart else "o", color=colour,
                   mfc="none" if apart else colour, capsize=3)  # fmt: skip
    b.set_xticks(range(len(shown)), [r["name"].replace("imitation ", "imit. ") + (" (priv.)" if r["privileged"] ==
                                     "True" else "") for r in shown], rotation=35, ha="right", fontsize=7)  # fmt: skip
    b.axhline(0, color="k", lw=0.8)
    b.set_ylabel("AP@0.7 minus the best fixed gate's (same cells)")
    b.set_title("(b) margin over the best fixed gate (95 % paired CI)", fontsize=9)
    b.grid(alpha=0.3, axis="y")
    curve = sorted((r for r in rows if r["kind"] == "rl" and int(r["train_frames"]) > 0),
                   key=lambda r: int(r["train_frames"]))  # fmt: skip
    if curve:
        xs = [int(r["train_frames"]) for r in curve]
        c.fill_between(xs, [float(r["margin_lo"]) for r in curve], [float(r["margin_hi"]) for r in curve], alpha=0.25)
        c.plot(xs, [float(r["margin"]) for r in curve], "o-", color="#ff7f0e", label="RL gate (option credit)")
        oracle = next((r for r in rows if r["kind"] == "oracle"), None)
        if oracle is not None:
            c.axhline(float(oracle["margin"]), color="#555555", ls=":", lw=1, label="type_oracle (privileged)")
        c.axhline(0, color="k", lw=0.8)
        c.set_xscale("log")
        c.set_xlabel("training frames")
        c.set_ylabel("AP@0.7 margin over the best fixed gate")
        c.set_title("(c) learning curve (95 % paired CI)", fontsize=9)
        c.legend(fontsize=7)
        c.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_write(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def flag_rates(env, episodes: int) -> dict:
    """The sensor report's lidar degradation flag (``sensing/self_report.py``) against the truth, over every
    agent-frame of the episodes: the lidar's true effective range factor (weather x cover, PRIVILEGED)
    at most DEGRADED_FACTOR is "degraded". -> {"false_alarm": P(flag | not degraded), "miss": P(no flag |
    degraded), "degraded": the share degraded, "n": agent-frames}."""
    u = env.unwrapped
    k = report_sensors(u.config).index("lidar") if "lidar" in report_sensors(u.config) else None
    if k is None:
        return {}
    flags, truth = [], []
    silent = {a: {"request": np.zeros(u.n_peers * u.n_types, np.int8),
                  "regions": np.zeros((u.n_peers, *u.grid_shape), np.int64)} for a in u.possible_agents}  # fmt: skip
    for ep in range(episodes):
        env.reset(seed=ep, options={"episode": ep})
        while env.agents:
            st = u.frame_state
            has = st.perception.has_sensor[:, SENSOR_KINDS.index("lidar")]
            flags += list(sensor_reports(st.perception, u.config)[has, k, 2] > 0.5)
            truth += list(lidar_conditions(st.frame, u.config, len(u.possible_agents))[0][has] <= DEGRADED_FACTOR)
            env.step({a: silent[a] for a in env.agents})
    f, t = np.array(flags), np.array(truth)
    return {
        "false_alarm": float(f[~t].mean()) if (~t).any() else float("nan"),
        "miss": float((~f[t]).mean()) if t.any() else float("nan"),
        "degraded": float(t.mean()),
        "n": len(t),
    }


def versus_fixed(rows: list, samples: dict, boot: PairedBootstrap, head: str) -> list:
    """Markdown lines: every RL gate minus every fixed gate (`head`, the same cells and lambda), the paired
    95 % interval, its verdict (holds: above 0) and whether the gate sends no more bytes a frame."""
    fixed = [r for r in rows if r["kind"] == "fixed"]
    gates = [r for r in rows if r["kind"] in ("rl", "rl_variant")]
    if not fixed or not gates:
        return []
    s = {r["name"]: samples[r["name"]][head] for r in fixed + gates}
    cols = " | ".join(f"minus {f['name']} ({float(f['bytes_per_frame']) / 1e3:.1f} kB)" for f in fixed)
    lines = [
        "",
        f"Every RL gate against every fixed gate ({head.upper()} difference [95 % paired CI], verdict on > 0; "
        '"<= bytes": the gate sends no more bytes a frame than that fixed gate):',
        "",
        f"| gate | bytes/frame | {cols} |",
        "|---|---|" + "---|" * len(fixed),
    ]
    for g in gates:
        cells = []
        for f in fixed:
            lo, hi = boot.interval(s[g["name"]] - s[f["name"]])
            fewer = ", <= bytes" if float(g["bytes_per_frame"]) <= float(f["bytes_per_frame"]) else ""
            d = float(g["headline"]) - float(f["headline"])
            cells.append(f"{d:+.4f} {fmt_interval(lo, hi, True, 4)} {verdict(lo, hi)}{fewer}")
        lines.append(f"| {g['name']} | {float(g['bytes_per_frame']):.0f} | " + " | ".join(cells) + " |")
    return lines


def report(
    rows: list,
    meta: dict,
    boot: PairedBootstrap,
    head: str,
    out: Path,
    rates: dict | None = None,
    versus: list | None = None,
) -> str:
    fixed = [r for r in rows if r["kind"] == "fixed"]
    best = max(fixed, key=lambda r: float(r["headline"]))
    lines = [
        f"# Headroom study: {meta['scenario']}, {meta['test_episodes']} test episodes, lambda {meta['threshold']}, "
        f"oracle gamma {meta['gamma']}",
        "",
        f"Teacher labels from {meta['train_episodes']} train episodes; students trained {meta['epochs']} epochs. "
        f"Intervals: 95 % paired bootstrap over the test episodes ({boot.n_draws} resamples, the same draws for "
        f"every policy). Margin: {head.upper()} minus the best fixed gate's ({best['name']}, adaptive masks); "
        "recovered: the margin as a share of type_oracle's.",
        "",
        f"| policy | {head.upper()} [95 % CI] | bytes/frame | nothing | margin [95 % CI] | margin CI over the "
        f"first {BEFORE} episodes | headroom recovered [95 % CI] | label accuracy (train) | label accuracy (test) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        tag = " (privileged)" if r["privileged"] == "True" else ""
        rec = "-"
        if r.get("recovered") not in (None, "", "nan"):
            ci = fmt_interval(100 * float(r["recovered_lo"]), 100 * float(r["recovered_hi"]), True, 0)
            rec = f"{100 * float(r['recovered']):+.0f} % {ci}"
        acc = f"{float(r['accuracy']):.3f}" if r.get("accuracy") not in (None, "") else "-"
        acc += " | " + (f"{float(r['accuracy_test']):.3f}" if r.get("accuracy_test") not in (None, "") else "-")
        lines.append(
            f"| {r['name']}{tag} | {float(r['headline']):.4f} {fmt_interval(float(r['ci_lo']), float(r['ci_hi']))} | "
            f"{float(r['bytes_per_frame']):.0f} | {float(r['nothing']):.2f} | {float(r['margin']):+.4f} "
            f"{fmt_interval(float(r['margin_lo']), float(r['margin_hi']), True, 4)} | "
            f"{fmt_interval(float(r['margin_lo_8']), float(r['margin_hi_8']), True, 4)} | {rec} | {acc} |"
        )
    if "test_labels" in meta:
        t = meta["test_labels"]
        lines += [
            "",
            f"Label accuracy: the share of the slots with a choice where the student's top option is the oracle's "
            f"({t['slots']} test slots); the oracle's most frequent option alone scores {t['majority']:.3f} "
            f"(its option shares on the test split: {', '.join(f'{x:.3f}' for x in t['shares'])}, nothing last).",
        ]
    widths = [(r["name"], float(r["margin_hi_8"]) - float(r["margin_lo_8"]), float(r["margin_hi"]) -
               float(r["margin_lo"])) for r in rows if r is not best]  # fmt: skip
    lines += versus or []
    lines += ["", f"Interval widths of the margins: {BEFORE} episodes -> {meta['test_episodes']}:", ""]
    lines += [f"- {n}: {w8:.4f} -> {w:.4f}" for n, w8, w in widths]
    if rates:
        lines += [
            "",
            f"The sensor report's lidar flag (comm.sensor_info; reach < {FLAG_REACH} of the nominal range) against "
            f"the true effective range factor <= {DEGRADED_FACTOR} (weather x cover), over {rates['n']} "
            f"agent-frames of the test episodes ({100 * rates['degraded']:.0f} % degraded): false alarms "
            f"{100 * rates['false_alarm']:.1f} %, misses {100 * rates['miss']:.1f} %.",
        ]
    lines += ["", "![headroom](headroom.png)", ""]
    return "\n".join(lines) + "\n"


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked, merged as the train and test envs build
    their configs, before any work (exit 2 naming it); ``args.overrides`` and ``args.boot`` added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/headroom", help="output folder (results.csv, study.md, headroom.png)")
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--quick", action="store_true", help="a tiny run: 2 + 2 episodes of 4 frames, 1 epoch (tests)")
    ap.add_argument("--train-episodes", type=count(1), default=32, help="train-split episodes the oracle labels")
    ap.add_argument("--test-episodes", type=count(1), default=32, help="test-split episodes (the test bank's size)")
    ap.add_argument("--epochs", type=count(1), default=8, help="imitation epochs")
    ap.add_argument(
        "--threshold", type=finite_at_least(0.0), default=0.3, help="lambda of the adaptive masks (every policy)"
    )
    ap.add_argument("--gamma", type=finite_at_least(0.0), default=1.0, help="the oracle's bandwidth weight")
    ap.add_argument("--seed", type=seed_value, default=0, help="the students' initialisation and shuffling")
    ap.add_argument(
        "--inputs", default=",".join(imitation.INPUT_SETS), help=f"comma-separated input sets of {imitation.INPUT_SETS}"
    )
    ap.add_argument("--rl", nargs="*", default=None, help="RL gate checkpoints (default: the preset's gamma_1)")
    ap.add_argument(
        "--ship", default=None, help="also write the full-observation student as a checkpoint here (imitation.pt)"
    )
    ap.add_argument("--max-cycles", type=count(0), default=0, help="frames per episode (0: the preset's; tiny runs)")
    ap.add_argument(
        "--bank-episodes", type=count(0), default=0, help="train bank episodes (0: the preset's; tiny runs)"
    )
    add_bootstrap_argument(ap)
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if args.quick:
        args.train_episodes, args.test_episodes, args.epochs = 2, 2, 1
        args.max_cycles, args.bank_episodes = args.max_cycles or 4, args.bank_episodes or 2
    for k in ("train_episodes", "test_episodes", "epochs"):
        if getattr(args, k) < 1:
            ap.error(f"--{k.replace('_', '-')}: expected >= 1, got {getattr(args, k)}")
    args.inputs = [s for s in args.inputs.split(",") if s]
    bad = sorted(set(args.inputs) - set(imitation.INPUT_SETS))
    if bad:
        ap.error(f"--inputs: unknown {bad}; expected some of {imitation.INPUT_SETS}")
    if args.threshold > 1:
        ap.error(f"--threshold {args.threshold:g}: expected a lambda in [0, 1]")
    args.overrides = set_overrides(ap, args.set, args.scenario)
    for over in (test_overrides(args), train_overrides(args)):  # as the study's envs build them
        set_overrides(ap, [], args.scenario, base=over)
    args.boot = bootstrap_of(ap, args.bootstrap)
    if args.rl is None:
        args.rl = [ckpt.default_gate(args.scenario)]
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    boot = args.boot
    out = Path(args.out)
    claim(out, "headroom_study.py")  # one run at a time in --out (run_folder.py)
    out.mkdir(parents=True, exist_ok=True)
    meta = {k: getattr(args, k) for k in ("scenario", "train_episodes", "test_episodes", "epochs", "threshold",
                                          "gamma", "seed", "max_cycles", "bank_episodes")}  # fmt: skip
    meta["set"] = args.set
    record_run(out, meta)

    env = hc.parallel_env(args.scenario, **test_overrides(args))
    head = env.config.headline_metric
    n_test = min(args.test_episodes, env.n_episodes)
    students = train_students(args, out, env)
    csv_path = out / "results.csv"
    rows = read_rows(csv_path)
    done = {r["name"] for r in rows}
    from hydracollab_env.progress import progress_bar

    todo = [p for p in policies(env, args, students) if p[0] not in done]
    for name, kind, privileged, frames_n, make in progress_bar(todo, desc="test policies"):
        r = evaluate(env, make(), n_test, progress=True, desc=name)
        r.episode_frames.save(named_frames_path(out, name))
        info = student_info(out, name.split(" ", 1)[1]) if kind == "imitation" else {}
        rows.append({
            "name": name, "kind": kind, "privileged": str(privileged), "train_frames": frames_n,
            "headline": f"{r.headline:.6f}", "bytes_per_frame": f"{r.bytes_per_frame:.3f}",
            "nothing": f"{np.mean([o == 'nothing' for o in r.decisions.get('option', ['-'])]):.4f}",
            "accuracy": f"{info['train_accuracy']:.4f}" if info else "",
        })  # fmt: skip
        atomic_write_csv(csv_path, rows, COLUMNS)
    accuracy = held_out_accuracy(args, out, env, students)
    for r in rows:
        if r["kind"] == "imitation":
            r["accuracy_test"] = f"{accuracy[r['name'].split(' ', 1)[1]]:.4f}"
    meta["test_labels"] = {k: accuracy[k] for k in ("majority", "shares", "slots")}
    try:
        frames = {r["name"]: EpisodeFrames.load(named_frames_path(out, r["name"])) for r in rows}
    except ValueError as exc:
        raise SystemExit(f"{exc}; remove it (and its row of results.csv) to evaluate that policy again") from None
    samples = {n: boot.samples(f) for n, f in frames.items()}  # the draws every table reads
    rows = analyse(rows, frames, samples, boot, head)
    fmt = [{k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    atomic_write_csv(csv_path, fmt, COLUMNS)
    title = f"{args.scenario}: what type_oracle knows that a gate can see ({n_test} test episodes)"
    figure(fmt, out / "headroom.png", title, meta["test_labels"]["majority"])
    rates = flag_rates(env, n_test)
    versus = versus_fixed(fmt, samples, boot, head)
    atomic_write_text(out / "study.md", report(fmt, meta, boot, head, out, rates, versus))
    print((out / "study.md").read_text())
    if args.ship and "full" in students:
        ship(
            args,
            students["full"].gate,
            student_info(out, "full"),
            next(r for r in fmt if r["name"] == "imitation full"),
        )


def ship(args, gate: CSAGate, info: dict, row: dict) -> None:
    """The full-observation student as a csa_gate checkpoint: deployable (it reads the observation only),
    its teacher named in its metadata."""
    import shlex
    import sys

    from agents.csa_gate import flops_per_frame, parameter_count

    n_agents = len(hc.make_config(args.scenario).agents.names)
    meta = {
        "command": "python scripts/headroom_study.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "seed": args.seed, "gamma": args.gamma, "scenario": args.scenario, "threshold": args.threshold,
        "credit": "imitation", "teacher": "type_oracle", "channel": "independent", "team": False,
        "train_frames": info.get("samples", 0) // n_agents, "epochs": args.epochs,
        "train_accuracy": info.get("train_accuracy"), "params": parameter_count(gate),
        "flops_per_frame": flops_per_frame(gate, n_agents),
        "test": {"eval/headline": float(row["headline"]), "eval/bytes": float(row["bytes_per_frame"]),
                 "episodes": args.test_episodes},
    }  # fmt: skip
    path = Path(args.ship) / "imitation.pt"
    ckpt.save(path, gate, meta)
    print(f"shipped {path}")


if __name__ == "__main__":
    main()
