#!/usr/bin/env python
"""Watch one replayed test episode: which peer sent the ego what, where, and what the ego then saw.

    python scripts/replay.py --policy csa_gate --episode 0 --out ep.gif
    python scripts/replay.py --policy hydracollab_rule --compare where2comm --frames 20 --out ep.gif
    python scripts/replay.py --policy where2comm --set channel.mode=shared --set channel.rate_mbps=3

One GIF frame per env frame, one column per policy (``--compare`` adds columns), every column on
the same frames of the same episode, seeded as ``pareto.py`` and ``evaluate.py`` seed it. A column
shows, for the ego (``--ego``, default the first agent):

- the scene: road, ground truth (grey), every agent (its colour), the ego's grid (dotted), the cells
  each peer delivered coloured by the type it sent, each peer's late boxes (dashed, its colour) and
  the ego's final detections (red outlines), with the frame's AP of the ego;
- bytes per peer (intermediate and late), what the ego asked each peer for (the policy's choice:
  a type, late boxes only, or nothing) and, on a shared channel, the channel's load.

It prints each policy's mean per-frame AP of the ego and its mean bytes per frame.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from cli import (  # noqa: E402
    SCENARIO_HELP,
    add_progress_argument,
    add_set_argument,
    count,
    finite_at_least,
    refuse_owned,
    set_overrides,
)
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

import baselines  # noqa: E402
import hydracollab_env as hc  # noqa: E402
from agents.checkpoint import CheckpointError  # noqa: E402
from hydracollab_env.atomic import atomic_write  # noqa: E402
from hydracollab_env.envs.render import AGENT_COLOURS, draw_boxes, draw_road  # noqa: E402
from hydracollab_env.progress import progress_bar  # noqa: E402
from hydracollab_env.scenarios import make_config  # noqa: E402

TYPE_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf")
PANEL_IN = (6.4, 4.8)  # inches of one policy's column at --dpi


def record(env, policy, episode: int, ego: int, frames: int | None) -> list[dict]:
    """Run `policy` on test `episode` (seeded as evaluate() seeds episode k of range(n)); per frame the
    ego's view of it: the pre-step frame and grid, the delivery, its request, AP and channel load."""
    name = env.possible_agents[ego]
    policy.reset(seed=episode)
    obs, _ = env.reset(seed=episode, options={"episode": episode})
    out = []
    while env.agents and (frames is None or len(out) < frames):
        state = env.frame_state
        obs, _, _, _, info = env.step(policy.act(obs))
        out.append(
            dict(
                frame=state.frame,
                extent=state.perception.grids[ego].extent,
                delivery=env.last_deliveries[name],
                detections=env.last_detections[name],
                gt=env.last_gt[name],
                request=env.last_request[ego].copy(),  # (P, T) bool as the env checked it
                slots=list(state.geometry.slots[ego]),  # who sat in each peer slot this frame (nearest first)
                live=np.asarray(state.geometry.live[ego], dtype=bool).copy(),
                ap=info[name]["ap"],
                bytes=info[name]["bytes"],
                load=info[name].get("channel_load"),
            )
        )
    return out


def slot_occupants(step: dict, names: list, ego: int) -> tuple[list, list]:
    """(agent index or -1, label) of each peer slot of a recorded frame, read from that frame's geometry
    (with ``comm.max_peers`` slot p holds the p-th nearest agent, not the p-th other one; an empty
    slot holds the ego itself: -1, "(empty)"; a peer beyond ``comm.range_m`` is labelled so)."""
    ids = [-1 if int(a) == ego else int(a) for a in step["slots"]]
    labels = [
        "(empty)" if a < 0 else names[a] + ("" if live else " (out of range)") for a, live in zip(ids, step["live"])
    ]
    return ids, labels


def choice_label(request: np.ndarray, delivery, p: int, types: tuple) -> str:
    """What the ego asked slot p for: its requested types, 'late' (boxes only) or 'nothing'."""
    asked = [t for t, on in zip(types, request[p]) if on]
    if asked:
        return "+".join(asked)
    return "late" if len(delivery.late[p]) or delivery.peer_bytes_late[p] > 0 else "nothing"


def draw_column(fig: Figure, left: float, width: float, step: dict, title: str, env, ego: int) -> None:
    """One policy's panels for one frame, in the figure's [left, left + width] column."""
    cfg, frame, d = env.config, step["frame"], step["delivery"]
    ids, peers = slot_occupants(step, env.possible_agents, ego)
    ax = fig.add_axes((left + 0.06 * width, 0.42, 0.9 * width, 0.5))
    gx0, gx1, gy0, gy1 = step["extent"]
    xs = np.concatenate([frame.agent_pose[:, 0], [gx0, gx1]])
    ys = np.concatenate([frame.agent_pose[:, 1], [gy0, gy1]])
    x0, x1, y0, y1 = xs.min() - 8, xs.max() + 8, ys.min() - 5, ys.max() + 5
    draw_road(ax, cfg, (x0, x1, y0, y1))
    draw_boxes(ax, step["gt"], fill=True, fc="0.6", ec="0.35", lw=0.4, zorder=2)
    inter = d.inter  # (P, T, H, W) delivered cells per type, in the ego's grid
    rgba = np.zeros((*inter.shape[2:], 4))
    for p in range(inter.shape[0]):
        for t in range(inter.shape[1]):
            rgba[inter[p, t]] = (*matplotlib.colors.to_rgb(TYPE_COLOURS[t % len(TYPE_COLOURS)]), 0.55)
    ax.imshow(rgba, origin="lower", extent=(gx0, gx1, gy0, gy1), aspect="auto", zorder=3, interpolation="nearest")
    ax.add_patch(Rectangle((gx0, gy0), gx1 - gx0, gy1 - gy0, fill=False, ec="k", lw=0.8, ls=":", zorder=3))
    for p, a in enumerate(ids):
        if a >= 0:
            draw_boxes(ax, d.late[p], fill=False, ec=AGENT_COLOURS[a % 10], lw=1.0, ls="--", zorder=4)
    draw_boxes(ax, step["detections"], fill=False, ec="red", lw=1.3, zorder=5)
    for a, name in enumerate(env.possible_agents):
        marker = {"rsu": "^", "uav": "P"}.get(name[:3], "o")
        ax.plot(*frame.agent_pose[a, :2], marker=marker, color=AGENT_COLOURS[a % 10], ms=7, mec="k", zorder=6)
        ax.annotate(name, frame.agent_pose[a, :2], xytext=(3, 5), textcoords="offset points", fontsize=7, zorder=6)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.tick_params(labelsize=6)
    ax.set_title(f"{title}\nframe {frame.index}  ego {env.possible_agents[ego]}  AP {step['ap']:.2f}", fontsize=8)
    bars = fig.add_axes((left + 0.22 * width, 0.07, 0.72 * width, 0.26))
    rows = np.arange(len(peers))
    inter_b, late_b = d.peer_bytes_inter / 1e3, d.peer_bytes_late / 1e3
    bars.barh(rows, inter_b, color="0.45", label="intermediate")
    bars.barh(rows, late_b, left=inter_b, color="0.8", label="late boxes")
    labels = [f"{a}: {choice_label(step['request'], d, p, cfg.feature_types)}" for p, a in enumerate(peers)]
    bars.set_yticks(rows, labels, fontsize=7)
    bars.invert_yaxis()
    bars.tick_params(axis="x", labelsize=6)
    load = "" if step["load"] is None else f", channel load {step['load']:.2f}"
    bars.set_title(f"kB from each peer (received {step['bytes'] / 1e3:.1f} kB{load})", fontsize=8)
    bars.legend(fontsize=6, loc="lower right")


def type_legend(fig: Figure, types: tuple) -> None:
    handles = [Rectangle((0, 0), 1, 1, color=TYPE_COLOURS[t % len(TYPE_COLOURS)]) for t in range(len(types))]
    fig.legend(handles, [f"cells of {t}" for t in types], loc="lower left", fontsize=6, ncol=1, frameon=False)


def render(env, runs: dict[str, list[dict]], ego: int, dpi: int) -> list[np.ndarray]:
    """One H x W x 3 uint8 image per frame, one column per policy."""
    n = len(runs)
    images = []
    for k in range(min(len(r) for r in runs.values())):
        fig = Figure(figsize=(PANEL_IN[0] * n, PANEL_IN[1]), dpi=dpi)
        FigureCanvasAgg(fig)
        for c, (title, steps) in enumerate(runs.items()):
            draw_column(fig, c / n, 1 / n, steps[k], title, env, ego)
        type_legend(fig, env.config.feature_types)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return images


def write_gif(path: str, images: list[np.ndarray], fps: float) -> None:
    """An animated GIF (looping), written atomically."""
    from PIL import Image

    pics = [Image.fromarray(im).convert("P", palette=Image.Palette.ADAPTIVE, colors=128) for im in images]
    with atomic_write(path) as tmp:  # the format is named: the temporary never ends in .gif
        pics[0].save(tmp, format="GIF", save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0)


def unwritable(path: Path) -> str | None:
    """Why a file cannot be written at `path` (a folder there, a regular file above it, no permission on
    the nearest existing folder), or None."""
    if path.is_dir():
        return "is a folder"
    above = path.parent
    while not above.exists():
        above = above.parent
    if not above.is_dir():
        return f"{above} is a file, not a folder"
    if not os.access(above, os.W_OK | os.X_OK):
        return f"{above} is not writable"
    return None


def label(policy: str, params: dict) -> str:
    return policy + "".join(f" {k}={v}" for k, v in params.items())


def check_args(argv: list | None = None) -> argparse.Namespace:
    """The command line, every flag and --set item checked before any work (exit 2 naming it);
    ``args.overrides``, ``args.policies`` [(name, params)] and ``args.ego_index`` added."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help=f"one of {baselines.available()}, or module:Class")
    ap.add_argument("--param", action="append", default=[], metavar="K=V", help="--policy's parameter (repeatable)")
    ap.add_argument("--compare", default=None, help="a second policy, drawn beside the first on the same frames")
    ap.add_argument("--compare-param", action="append", default=[], metavar="K=V", help="--compare's parameter")
    ap.add_argument("--scenario", default="v2xr", help=SCENARIO_HELP)
    ap.add_argument("--episode", type=count(0), default=0, help="test-split episode to replay")
    ap.add_argument("--ego", default=None, help="the receiver to watch (default: the first agent)")
    ap.add_argument("--frames", type=count(1), default=None, help="only the first N frames (default: the episode)")
    ap.add_argument("--fps", type=finite_at_least(0.1), default=4.0, help="GIF frames per second (0.1..50)")
    ap.add_argument(
        "--dpi",
        type=count(20),
        default=80,
        help="resolution of the frames (20..300); time and memory grow with its square: at 300 with --compare "
        "~2 s a frame and ~660 MB (measured on 2 cores), at the default 80 about 1/14 of that",
    )
    ap.add_argument("--out", default="out/replay/episode.gif", help="the GIF to write")
    add_set_argument(ap)
    add_progress_argument(ap)
    args = ap.parse_args(argv)
    if not Path(args.out).suffix.lower() == ".gif":
        ap.error(f"--out {args.out}: expected a .gif path")
    why = unwritable(Path(args.out))
    if why:  # before any rendering
        ap.error(f"--out {args.out}: {why}")
    if args.fps > 50:
        ap.error(f"--fps {args.fps}: expected 0.1..50")
    if args.dpi > 300:  # a frame of 1920 x 1440 px a policy at 300 dpi; more only fills the memory
        ap.error(f"--dpi {args.dpi}: expected 20..300")
    refuse_owned(ap, args.set, {"scene.split": "(the test split)", "scene.mode": "(a replayed split)"})
    args.overrides = set_overrides(ap, args.set, args.scenario, {"scene": {"mode": "replay", "split": "test"}})
    try:
        pols = [(args.policy, baselines.parse_params(args.param))]
        if args.compare:
            pols.append((args.compare, baselines.parse_params(args.compare_param)))
        args.policies = [(baselines.resolve(p), params) for p, params in pols]  # a mistyped name: the closest
    except (ValueError, baselines.UnknownPolicyError) as exc:
        ap.error(str(exc))
    cfg = make_config(args.scenario, **args.overrides)
    for name, params in args.policies:  # built once here: a bad parameter stops before the bank loads
        try:
            baselines.check_params(cfg, name, params)
        except (TypeError, ValueError, CheckpointError) as exc:
            ap.error(f"--{'param' if name == args.policies[0][0] else 'compare-param'}: {exc}")
    n = cfg.scene.bank_episodes["test"]
    if args.episode >= n:
        ap.error(f"--episode {args.episode}: the test split has {n} episodes (0..{n - 1})")
    if args.ego is not None and args.ego not in cfg.agents.names:
        ap.error(f"--ego {args.ego!r}: expected one of {list(cfg.agents.names)}")
    args.ego_index = 0 if args.ego is None else list(cfg.agents.names).index(args.ego)
    return args


def main(argv: list | None = None) -> None:
    args = check_args(argv)
    env = hc.parallel_env(args.scenario, **args.overrides)
    ego, policies = args.ego_index, args.policies
    runs = {}
    for name, params in progress_bar(policies, desc="policies"):
        steps = record(env, baselines.make_for(env, name, **params), args.episode, ego, args.frames)
        runs[label(name, params)] = steps
        mean_ap, mean_kb = np.mean([s["ap"] for s in steps]), np.mean([s["bytes"] for s in steps]) / 1e3
        print(
            f"{label(name, params)}: ego AP {mean_ap:.3f} per frame (mean), {mean_kb:.1f} kB/frame, {len(steps)} frames"
        )
    images = render(env, runs, ego, args.dpi)
    write_gif(args.out, images, args.fps)
    h, w = images[0].shape[:2]
    print(f"wrote {args.out}: {len(images)} frames of {w} x {h} px")


if __name__ == "__main__":
    main()
