#!/usr/bin/env python
"""Train the CSA gate with PPO (torchrl) on the replayed train split.

    python scripts/train.py                       # one gate, gamma = 1, defaults below
    python scripts/train.py --gamma 0.5 2 8       # the family: one run per gamma
    python scripts/train.py --resume              # continue an interrupted run
    python scripts/train.py --gamma 1 4 16 --ray local   # the family as Ray tasks (scripts/task_runner.py)

Credit (``--credit``):

- ``peer``: every peer slot's choice is its own decision, with its own
  log-prob ratio and advantage (``agents/training/peer_ppo.py``). Its reward is the env's
  leave-one-out ``peer_gain`` (the receiver's frame AP at ``--reward-iou`` with everything
  received, minus without that slot's messages; ``reward.peer_credit``) minus gamma times
  the bytes that slot sent / byte_scale; the critic has one value per slot.
- ``options`` (default): every option of every slot is judged on every frame: the env gives
  each option's counterfactual (``reward.option_credit``: the slot switched to that type with
  its adaptive-mask cells at ``--threshold``, or to nothing, the other slots as chosen; its
  value is the AP gain over nothing minus gamma times the bytes it would send / byte_scale),
  and the gate's logits regress those values (``agents/training/options.py``; no
  critic): a contextual bandit with full information. Slower frames (~6x a plain env step),
  far more signal per frame: both PPO variants below left the gate constant in the same time.
- ``agent``: one reward per agent for all its slots, AP - gamma * bytes / byte_scale minus
  the agent's own-sensor AP (``reward.baseline = "local"``), torchrl's ClipPPOLoss and GAE
  (``agents/training/agent_ppo.py``).

``--channel shared --rate-mbps R`` trains (and evaluates) on one shared channel per scene;
``--team`` on the cooperative reward (``reward.team``). With ``--team`` an option's value is its
share of the scene's summed rewards: its AP gain minus A * gamma * the air bytes it adds
(multicast: what no other receiver gets from that sender anyway; ``option_air``) / byte_scale.

Communication never changes traffic, so frames are independent decisions: the discount is 0
(``peer`` requires it) and the advantage is r - V(s). The gate samples one of {types,
nothing} per peer during training (soft gate) and takes the top-k at evaluation.

Frames come from the native batched env (``hydracollab_env.torchrl_env``, ``--num-envs``
scenes stepped together); ``time/collect_sps`` and ``time/update_sps`` report the
collection and the PPO update apart (frames per second of each), ``time/sps`` both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from cli import (
    SCENARIO_HELP,
    SET_HELP,
    add_progress_argument,
    count,
    finite_at_least,
    merge_overrides,
    parse_overrides,
    read_rows,
    run_name,
    seed_value,
    set_overrides,
)
from run_folder import claim
from task_runner import RAY_HELP, ray_address, run_tasks

import hydracollab_env as hc
from agents import checkpoint as ckpt
from agents.csa_gate import CSAGate, flops_per_frame, parameter_count
from agents.policy import CSAGatePolicy
from agents.training.learner import Learner
from agents.training.learner import build_learner as make_learner
from hydracollab_env.atomic import atomic_write_csv
from hydracollab_env.config import WEATHERS
from hydracollab_env.decision.options import OPTION_SETS, option_names
from hydracollab_env.envs.torchrl_env import GROUP as G
from hydracollab_env.evaluation import evaluate, replay_overrides
from hydracollab_env.progress import progress_bar


@dataclass
class Args:
    scenario: str = field(default="v2xr", metadata={"help": SCENARIO_HELP})
    gamma: list = field(
        default_factory=lambda: [1.0],
        metadata={"help": "bandwidth weights gamma, one run each", "nargs": "+", "type": finite_at_least(0.0)},
    )
    seed: int = field(
        default=0, metadata={"help": "seed of torch, the collector's episode draw and the env", "type": seed_value}
    )
    total_frames: int = field(
        default=16_000, metadata={"help": "env frames (steps) per run (~9.5 min on 2 cores)", "type": count(1)}
    )
    frames_per_batch: int = field(
        default=100, metadata={"help": "env frames collected per PPO iteration (all envs)", "type": count(1)}
    )
    num_envs: int = field(default=4, metadata={"help": "scenes stepped together by the batched env", "type": count(1)})
    threads: int = field(
        default=2, metadata={"help": "torch intra-op threads (measured: scripts/bench.py)", "type": count(1)}
    )
    epochs: int = field(
        default=1, metadata={"help": "epochs per iteration over its batch (1: measured as good as 2 in equal time)"}
    )
    minibatch: int = field(default=50, metadata={"help": "frames per minibatch (x agents samples)", "type": count(1)})
    lr: float = field(
        default=0.0,
        metadata={
            "help": "Adam learning rate (0: 3e-3 with --credit options, else 1e-3)",
            "type": finite_at_least(0.0),
        },
    )
    clip: float = field(default=0.2, metadata={"help": "PPO clip epsilon (0..1)", "type": finite_at_least(0.0)})
    entropy: float = field(default=0.01, metadata={"help": "entropy bonus coefficient", "type": finite_at_least(0.0)})
    discount: float = field(
        default=0.0, metadata={"help": "RL discount (0..1; frames are independent: 0)", "type": finite_at_least(0.0)}
    )
    lmbda: float = field(default=0.95, metadata={"help": "GAE lambda (0..1)", "type": finite_at_least(0.0)})
    critic: str = field(
        default="mappo", metadata={"help": "mappo (critic sees all agents) or ippo", "choices": ["mappo", "ippo"]}
    )
    credit: str = field(
        default="options",
        metadata={
            "help": "options: every option of every slot judged per frame; peer: a sampled reward and "
            "advantage per peer slot; agent: one per agent",
            "choices": ["options", "peer", "agent"],
        },
    )
    reward_iou: float = field(default=0.7, metadata={"help": "IoU of the reward's per-frame AP (the headline's)"})
    channel: str = field(
        default="independent",
        metadata={
            "help": "the radio medium of train and test: independent links or one shared channel per scene "
            "(not with --credit peer)",
            "choices": ["independent", "shared"],
        },
    )
    rate_mbps: float = field(default=6.0, metadata={"help": "shared channel rate (Mbps)"})
    team: bool = field(
        default=False,
        metadata={"help": "cooperative reward: the scene's mean AP minus gamma * its total air bytes (reward.team)"},
    )
    threshold: float = field(default=0.3, metadata={"help": "lambda of the adaptive masks"})
    options: str = field(
        default="types",
        metadata={
            "help": "the gate's options per peer (hydracollab_env/decision/options.py): the paper's types on the "
            "adaptive masks, modes (a type on the adaptive masks or on Where2comm's dense cells, late boxes "
            "only, nothing) or span (every rule's per-slot action; 408 options on T = 3, one credit row "
            "each: ~24x the types credit's cost); modes and span with --credit options",
            "choices": list(OPTION_SETS),
        },
    )
    link: bool = field(
        default=False,
        metadata={"help": "the gate also reads the link: channel load, message age, budget (with --credit options)"},
    )
    weather: str = field(
        default="preset",
        metadata={
            "help": "scene weather of train and test: the preset's (v2xr: mixed, drawn per episode), or one",
            "choices": ["preset", *WEATHERS, "mixed"],
        },
    )
    eval_every: int = field(
        default=25, metadata={"help": "iterations between test-split evaluations", "type": count(1)}
    )
    eval_episodes: int = field(default=3, metadata={"help": "test episodes per evaluation", "type": count(1)})
    final_episodes: int = field(
        default=0, metadata={"help": "test episodes of the final evaluation (0: the split)", "type": count(0)}
    )
    out: str = field(default="runs/csa_gate", metadata={"help": "run folder: metrics.csv, state.pt per gamma"})
    ship: str = field(
        default="",
        metadata={"help": "also write the final gate into this folder as gamma_<g>.pt + .json (never over an "
                  "existing file without --force or --resume); pareto.py --gates plots it"},
    )  # fmt: skip
    resume: bool = field(default=False, metadata={"help": "continue the runs found in --out"})
    force: bool = field(
        default=False,
        metadata={
            "help": "start over a run found in --out (its files are replaced) and replace a --ship file; else refused"
        },
    )
    bank_episodes: int = field(
        default=0, metadata={"help": "episodes per split bank (0: the preset's); tiny runs", "type": count(0)}
    )
    max_cycles: int = field(
        default=0, metadata={"help": "frames per episode (0: the preset's); tiny runs", "type": count(0)}
    )
    memo_frames: int = field(
        default=-1,
        metadata={
            "help": "replayed frames whose perception is memoised (-1: the whole train bank, ~0.5 MB a frame "
            "on v2xr, ~0.9 GB; 0: off): collection after the first pass runs warm",
            "type": count(-1),
        },
    )
    ray: str = field(
        default="",
        metadata={
            "help": f"train the gammas as Ray tasks, one each: {RAY_HELP}",
            "metavar": "local|auto|ADDRESS",
            "type": ray_address,
        },
    )
    set: list = field(
        default_factory=list,
        metadata={"help": SET_HELP + " (train and test envs, laid over the flags above)", "action": "append",
                  "metavar": "SECTION.KEY=VALUE"},
    )  # fmt: skip


def check_args(argv=None) -> Args:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(Args):
        kw = {"help": f.metadata["help"]}
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if f.type in (bool, "bool"):
            ap.add_argument(f"--{f.name.replace('_', '-')}", action="store_true", help=kw["help"])
            continue
        for k in ("nargs", "choices", "metavar", "action"):
            if k in f.metadata:
                kw[k] = f.metadata[k]
        if "action" not in kw:
            kw["type"] = f.metadata.get("type", type(default))
        ap.add_argument(f"--{f.name.replace('_', '-')}", default=default, **kw)
    add_progress_argument(ap)
    args = Args(**vars(ap.parse_args(argv)))
    for name in ("clip", "discount", "lmbda"):
        if getattr(args, name) > 1:
            ap.error(f"--{name} {getattr(args, name):g}: expected 0..1")
    if args.threads > 256:  # torch's intra-op pool; more threads than any machine's cores only contend
        ap.error(f"--threads {args.threads}: expected 1..256")
    if len(set(args.gamma)) < len(args.gamma):
        ap.error(f"--gamma: each value once (one run folder each), got {args.gamma}")
    if args.resume and args.force:
        ap.error("--resume continues a run, --force starts it over: one of them")
    for gamma in args.gamma if args.ship and not (args.force or args.resume) else ():  # never overwritten unasked
        held = [str(f) for f in shipped_files(args.ship, gamma) if f.exists()]
        if held:
            ap.error(
                f"--ship {args.ship}: would replace {', '.join(held)}; another --ship folder, or --force to replace "
                "(a --resume of the run that wrote it replaces it too)"
            )
    set_overrides(ap, args.set, args.scenario)  # a bad --set stops here, before any work
    for gamma in args.gamma:  # and the flags' own settings, merged with --set, as each run will build them
        for split in ("train", "test"):
            set_overrides(ap, [], args.scenario, base=env_overrides(args, split, gamma))
    return args


def shipped_files(ship: str, gamma: float) -> tuple:
    """(gate .pt, its .json sidecar) that ``--ship`` `ship` writes for the `gamma` run."""
    path = Path(ship) / f"{run_name('gamma', gamma)}.pt"
    return path, path.with_suffix(".json")


def env_overrides(args: Args, split: str, gamma: float) -> dict:
    over = replay_overrides(split, args.max_cycles, args.bank_episodes)
    if split == "train":
        over["scene"]["replay_cache_frames"] = memo_frames(args)
    if args.weather != "preset":
        over["scene"]["weather"] = args.weather
    over["reward"] = {
        "gamma": gamma,
        "baseline": "local",
        "iou": args.reward_iou,
        "peer_credit": args.credit == "peer",
        "option_credit": args.credit == "options",
        "option_threshold": args.threshold,
        "option_set": args.options,
        "team": args.team,
    }
    if args.channel == "shared":
        over["channel"] = {"mode": "shared", "rate_mbps": args.rate_mbps}
    return merge_overrides(over, parse_overrides(args.set))


def memo_frames(args: Args) -> int:
    """The train env's memo size: ``--memo-frames``, or with -1 every frame of the train bank."""
    if args.memo_frames >= 0:
        return args.memo_frames
    cfg = hc.make_config(args.scenario, **replay_overrides("train", args.max_cycles, args.bank_episodes))
    return int(cfg.scene.bank_episodes["train"]) * (cfg.episode.max_cycles + 1)


# the arguments that do not change what a run learns: a resume may change these (and --total-frames)
RESUMABLE_ARGS = ("gamma", "total_frames", "threads", "eval_every", "eval_episodes", "final_episodes", "out", "ship",
                  "resume", "force", "memo_frames", "ray")  # fmt: skip


def learned_args(args: Args, gamma: float) -> dict:
    """The arguments that decide what a run learns (every field but :data:`RESUMABLE_ARGS`), with its gamma."""
    out = {f.name: getattr(args, f.name) for f in dataclasses.fields(args) if f.name not in RESUMABLE_ARGS}
    return {**out, "gamma": float(gamma)}


def check_resume(blob: dict, args: Args, gamma: float, state_path: Path) -> tuple[int, int, float]:
    """The saved run's (iteration, frames, wall s), after checking that the current arguments would learn
    what it learned (a SystemExit names the argument and both values) and that its counters are sane."""
    try:
        saved = json.loads(blob.get("args", "null") or "null")
    except (TypeError, ValueError, RecursionError):
        saved = None
    if not isinstance(saved, dict):
        raise SystemExit(
            f"train.py --resume {state_path}: no record of the arguments the run was trained with, so a resume could "
            "not tell whether it learns the same thing (use another --out)"
        )
    now = learned_args(args, gamma)
    defaults = learned_args(Args(), gamma)  # a field the saved run predates had its default
    for k in sorted(set(saved) | set(now)):
        if saved.get(k, defaults.get(k)) != now.get(k):
            flag = "--" + k.replace("_", "-")
            raise SystemExit(
                f"train.py --resume {state_path}: the run was trained with {flag} {saved.get(k)!r}, now "
                f"{now.get(k)!r}: resuming would change what it learns (use another --out, or the same {flag})"
            )
    it, frames, wall = blob.get("iteration"), blob.get("frames"), blob.get("wall_s")
    ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (it, frames))
    if not (ints and isinstance(wall, (int, float)) and np.isfinite(wall) and wall >= 0):
        raise SystemExit(f"train.py --resume {state_path}: counters {it!r}, {frames!r}, {wall!r} are not numbers")
    if not (it >= 0 and it <= frames <= it * args.frames_per_batch):
        raise SystemExit(
            f"train.py --resume {state_path}: iteration {it} and frames {frames} are impossible (expected iteration "
            f">= 0 and iteration <= frames <= iteration x --frames-per-batch {args.frames_per_batch})"
        )
    for part in ("state_dict", "critic"):
        bad = [
            k for k, v in (blob.get(part) or {}).items() if isinstance(v, torch.Tensor) and not torch.isfinite(v).all()
        ]
        if bad:
            raise SystemExit(
                f"train.py --resume {state_path}: {part} weight {bad[0]} holds NaN or inf (use another --out)"
            )
    return it, frames, float(wall)


def write_csv(path: Path, rows: list) -> None:
    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "iteration", k))
    atomic_write_csv(path, rows, cols)


def tensorboard(run: Path):
    """A SummaryWriter when tensorboard is installed, else None (the CSV is the record)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(log_dir=str(run / "tb"))


def build_learner(args: Args, split: str, gamma: float) -> Learner:
    """A fresh gate and critic with `args.credit`'s algorithm (``agents/training/``) over the batched env of `split`."""
    if args.frames_per_batch % args.num_envs:
        raise SystemExit(f"--frames-per-batch {args.frames_per_batch} must be a multiple of --num-envs {args.num_envs}")
    if (args.options != "types" or args.link) and args.credit != "options":
        raise SystemExit(f"--options {args.options} / --link: with --credit options (got --credit {args.credit})")
    env = hc.torchrl_env(args.scenario, num_envs=args.num_envs, seed=args.seed, **env_overrides(args, split, gamma))
    return make_learner(env, args)


def train_one(args: Args, gamma: float, command: str | None = None) -> Path:
    run = Path(args.out) / run_name("gamma", gamma)
    run.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    learner = build_learner(args, "train", gamma)
    gate, critic_net, optim = learner.gate, learner.critic_net, learner.optim
    pz = learner.env.core  # the batched core: its spaces and config
    cfg = pz.config
    gate_cfg = gate.cfg
    state_path, metrics_path = run / "state.pt", run / "metrics.csv"
    for stale in run.glob("*.tmp*"):  # a killed run's half-written files (atomic_write's temporaries)
        stale.unlink()
    if args.force:  # main() refused a held folder without --force: the old run's files go
        for old in RUN_FILES:
            (run / old).unlink(missing_ok=True)
    rows, it, frames, wall, rng_state = [], 0, 0, 0.0, None
    if args.resume and state_path.exists():
        blob = ckpt.load_blob(state_path)
        it, frames, wall = check_resume(blob, args, gamma, state_path)
        gate.load_state_dict(blob["state_dict"])
        critic_net.load_state_dict(blob["critic"])
        optim.load_state_dict(blob["optimizer"])
        rng_state = blob["torch_rng"]
        if "env" in blob:  # the collector's scenes continue where they stood
            learner.env.restore(json.loads(blob["env"]))
        else:  # channel.latency_frames > 0: messages in flight cannot be carried (VectorEnv.snapshot)
            learner.env.set_seed(int(np.random.SeedSequence([args.seed, it]).generate_state(1)[0]))
            print(f"resuming under latency: the scenes start anew at iteration {it}, drawn from (seed, iteration)")
        rows = [r for r in read_rows(metrics_path) if int(r["iteration"]) <= it]
        print(f"resuming gamma={gamma:g} at iteration {it}, {frames} frames")
    test_env = hc.parallel_env(args.scenario, **env_overrides(args, "test", gamma))
    meta = {
        "command": command or "python scripts/train.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "seed": args.seed,
        "gamma": gamma,
        "scenario": args.scenario,
        "version": test_env.unwrapped.config.version,
        "threshold": args.threshold,
        "weather": test_env.unwrapped.config.scene.weather,
        "critic": args.critic,
        "credit": args.credit,
        "reward_iou": args.reward_iou,
        "channel": args.channel,
        **({"rate_mbps": args.rate_mbps} if args.channel == "shared" else {}),
        "team": args.team,
        "params": parameter_count(gate),
        "flops_per_frame": flops_per_frame(gate, len(pz.possible_agents)),
    }
    remaining = args.total_frames - frames
    if remaining <= 0:
        return finish(args, gate, meta, run, rows, test_env, frames, wall)
    collector = learner.collector(args, remaining)
    if rng_state is not None:  # after the collector is built: the stream continues from the saved state
        torch.set_rng_state(rng_state)
    writer = tensorboard(run)
    bar = progress_bar(total=args.total_frames, initial=frames, desc=f"train gamma={gamma:g}", unit="frame")
    t0 = time.perf_counter() - wall
    t_iter = time.perf_counter()
    for batch in collector:
        t_collected = time.perf_counter()
        batch, stats = learner.update(batch, args)
        n = batch.numel()
        it += 1
        frames += n
        t_updated = time.perf_counter()
        info = batch["next", G, "info"]
        row = {
            "iteration": it,
            "time/frames": frames,
            "time/s": round(time.perf_counter() - t0, 2),
            "time/sps": round(n / max(t_updated - t_iter, 1e-9), 2),  # frames per second, collection + update
            "time/collect_sps": round(n / max(t_collected - t_iter, 1e-9), 2),
            "time/update_sps": round(n / max(t_updated - t_collected, 1e-9), 2),
            "det/ap": float(info["ap"].mean()),
            "det/ap_local": float(info["ap_local"].mean()),
            "comm/bytes": float(info["bytes"].mean()),
            "comm/log2": float(np.log2(max(float(info["bytes"].mean()), 1.0))),
            "reward/mean": float(batch["next", G, "reward"].mean()),
            **{
                f"gate/{name}": float((batch[G, "choice"] == k).float().mean())
                for k, name in enumerate(option_names(gate_cfg.options, cfg.feature_types))
            },
            **{
                f"loss/{k.replace('loss_', '')}": float(np.mean([s[k] for s in stats]))
                for k in stats[0]
                if k.startswith("loss_")
            },
        }
        if it % args.eval_every == 0:
            row.update(eval_row(gate, test_env, args))
        rows.append(row)
        write_csv(metrics_path, rows)
        if writer is not None:
            for k, v in row.items():
                if k != "iteration":
                    writer.add_scalar(k, v, frames)
        wall = time.perf_counter() - t0
        ckpt.save(
            state_path,
            gate,
            meta,
            extra={
                "critic": critic_net.state_dict(),
                "optimizer": optim.state_dict(),
                "iteration": it,
                "frames": frames,
                "wall_s": wall,
                "torch_rng": torch.get_rng_state(),
                "args": json.dumps(learned_args(args, gamma)),
                **({} if cfg.channel.latency_frames else {"env": json.dumps(learner.env.snapshot())}),
            },
        )
        bar.update(n)
        t_iter = time.perf_counter()
        bar.set_postfix(
            ap=f"{row['det/ap']:.3f}", kb=f"{row['comm/bytes'] / 1e3:.1f}", nothing=f"{row['gate/nothing']:.2f}"
        )
    bar.close()
    collector.shutdown()
    if writer is not None:
        writer.close()
    return finish(args, gate, meta, run, rows, test_env, frames, time.perf_counter() - t0)


def eval_row(gate: CSAGate, test_env, args: Args) -> dict:
    r = evaluate(test_env, CSAGatePolicy(model=gate, threshold=args.threshold), args.eval_episodes)
    gate.train()
    return {
        **{f"eval/{k}": v for k, v in r.named.items()},
        "eval/headline": r.headline,
        "eval/bytes": r.bytes_per_frame,
        "eval/comm_log2": r.comm_log2,
    }


def finish(args: Args, gate: CSAGate, meta: dict, run: Path, rows: list, test_env, frames: int, wall: float) -> Path:
    n_final = min(args.final_episodes or test_env.n_episodes, test_env.n_episodes)
    final = eval_row(gate, test_env, dataclasses.replace(args, eval_episodes=n_final))
    meta = {**meta, "train_frames": frames, "train_wall_s": round(wall, 1), "test": final}
    path = run / "gate.pt"
    ckpt.save(path, gate, meta)
    if args.ship:
        shipped = shipped_files(args.ship, meta["gamma"])[0]
        ckpt.save(shipped, gate, meta)
        print(f"shipped {shipped} (and its .json); plot it beside the rules: hydracollab pareto --gates {shipped}")
    print(json.dumps({"gate": str(path), **final, "train_frames": frames, "train_wall_s": round(wall, 1)}))
    return path


def train_task(task: dict) -> str:
    """One gate of the family (``task``: args, gamma, command) -> its run folder's gate.pt. The run
    folder (metrics.csv, state.pt, gate.pt: each written atomically) is the task's own, so a killed
    family resumes per gamma with ``--resume``; on a cluster ``--out`` must be a shared folder."""
    args = task["args"]
    torch.set_num_threads(max(1, min(args.threads, os.cpu_count() or 1)))
    return str(train_one(args, task["gamma"], task["command"]))


RUN_FILES = ("state.pt", "state.json", "metrics.csv", "gate.pt", "gate.json")  # a run folder (train_one)


def refuse_held(args: Args) -> None:
    """One rule for every script's --out: a folder that holds a run is continued (--resume), started
    over (--force) or refused, never silently overwritten."""
    if args.resume or args.force:
        return
    for g in args.gamma:
        run = Path(args.out) / run_name("gamma", g)
        held = [n for n in RUN_FILES if (run / n).exists()]
        if held:
            raise SystemExit(
                f"{run} holds a run ({', '.join(held)}): --resume to continue it, --force to start it over, "
                "or another --out"
            )


def main(argv=None) -> None:
    args = check_args(argv)
    claim(args.out, "train.py")  # one run at a time in --out (run_folder.py)
    refuse_held(args)
    command = "python scripts/train.py " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    tasks = [{"args": args, "gamma": float(g), "command": command} for g in args.gamma]
    run_tasks(
        train_task, tasks, args.ray or None, "gamma family", lambda t, path: print(f"gamma={t['gamma']:g}: {path}")
    )


if __name__ == "__main__":
    main()
