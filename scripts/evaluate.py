#!/usr/bin/env python
"""Evaluate one policy on a split's replayed episodes.

    python scripts/evaluate.py --policy where2comm --param threshold=0.3
    python scripts/evaluate.py --policy fixed_gate --param type=radar --episodes 4 --json
    python scripts/evaluate.py --policy mypol:AskNearest        # your own class, from ./mypol.py
    python scripts/evaluate.py --policy where2comm --set scene.weather=fog --set channel.mode=shared

Prints AP@0.3/0.5/0.7 (dataset-level, all agents' frames pooled), bytes per
receiver per frame (mean), Comm (log2), the selection rate of each feature type
and the frames evaluated.
"""

from __future__ import annotations

import argparse
import json

from cli import SCENARIO_HELP, add_progress_argument, add_set_argument, count, refuse_owned, set_overrides

import baselines
import hydracollab_env as hc
from agents.checkpoint import CheckpointError
from hydracollab_env.evaluation import evaluate
from hydracollab_env.scenarios import make_config


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked before any work (exit 2 naming it);
    ``args.overrides``: the env's merged overrides."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--policy", required=True, help=f"one of {baselines.available()}, or module:Class of your own policy"
    )
    ap.add_argument("--param", action="append", default=[], metavar="K=V", help="policy parameter (repeatable)")
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--split", default="test", choices=["train", "test"], help="scene-bank split")
    ap.add_argument("--episodes", type=count(1), default=None, help="episodes to evaluate (default: the whole split)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    refuse_owned(ap, args.set, {"scene.split": "--split", "scene.mode": "--split (a replayed split)"})
    args.overrides = set_overrides(ap, args.set, args.scenario, {"scene": {"mode": "replay", "split": args.split}})
    try:  # before any work: a mistyped name is an error naming the closest registered ones
        args.policy = baselines.resolve(args.policy)
    except baselines.UnknownPolicyError as exc:
        ap.error(str(exc))
    try:  # the policy is built once here, so a bad parameter stops before the bank loads
        args.params = baselines.parse_params(args.param)
        baselines.check_params(make_config(args.scenario, **args.overrides), args.policy, args.params)
    except (TypeError, ValueError, CheckpointError) as exc:
        ap.error(f"--param: {exc}")
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    env = hc.parallel_env(args.scenario, **args.overrides)
    params = args.params
    policy = baselines.make_for(env, args.policy, **params)
    n = env.n_episodes if args.episodes is None else min(args.episodes, env.n_episodes)
    r = evaluate(env, policy, n, progress=not args.json, desc=args.policy)
    out = {
        "policy": args.policy,
        "params": params,
        "scenario": args.scenario,
        "split": args.split,
        "set": args.set,
        **r.named,
        "bytes_per_frame": r.bytes_per_frame,
        "comm_log2": r.comm_log2,
        "selection": r.selection,
        "frames": r.frames,
        "agent_frames": r.agent_frames,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"{args.policy} {params} on {args.scenario}/{args.split}: {r.frames} frames x {len(env.possible_agents)} agents"
    )
    print("".join(f"{k.upper():>9}" for k in r.named) + f"{'bytes/frame':>14}{'Comm(log2)':>12}")
    print("".join(f"{v:>9.3f}" for v in r.named.values()) + f"{r.bytes_per_frame:>14.0f}{r.comm_log2:>12.2f}")
    print("selection rate per feature type: " + ", ".join(f"{t} {v:.2f}" for t, v in r.selection.items()))


if __name__ == "__main__":
    main()
