"""Rendering of one frame: road layout and buildings, ground truth, every agent's fused detections,
and agent 0's confidence maps and received cells. ``render_frame`` draws off-screen (matplotlib's Agg
canvas, whatever the backend); ``show_frame`` puts an image in a pyplot window (``render_mode="human"``)."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from ..scenarios.roads import road_layout, road_of
from ..world.boxes import box_corners

AGENT_COLOURS = matplotlib.colormaps["tab10"].colors
NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")  # backends with no window


def draw_boxes(ax, boxes: np.ndarray, **kw) -> None:
    """Outline (or fill) world-frame boxes (K, >=5) on a matplotlib axes."""
    for corners in box_corners(boxes) if len(boxes) else []:
        ax.add_patch(Polygon(corners, closed=True, **kw))


def draw_road(ax, cfg, view: tuple[float, float, float, float]) -> None:
    """The drivable areas (light grey), lane marks and buildings of `cfg`'s road inside `view`
    (x0, x1, y0, y1, world metres) on a matplotlib axes."""
    x0, x1, y0, y1 = view
    layout = road_layout(cfg)
    for ax0, ax1, ay0, ay1 in layout.areas:
        lx0, lx1, ly0, ly1 = max(ax0, x0), min(ax1, x1), max(ay0, y0), min(ay1, y1)
        if lx0 < lx1 and ly0 < ly1:
            ax.add_patch(Rectangle((lx0, ly0), lx1 - lx0, ly1 - ly0, color="0.85", zorder=0))
    road_of(cfg.scene.road).draw(ax, cfg, view)
    draw_boxes(ax, layout.buildings, fill=True, fc="0.35", ec="0.2", lw=0.5, zorder=1)


def render_frame(env, agent: int = 0) -> np.ndarray:
    """H x W x 3 uint8 image of the env's current state (after reset or a step)."""
    perc = env.frame_state.perception
    frame = perc.frame
    cfg = env.config
    fig = Figure(figsize=(12, 6.4), dpi=80)
    FigureCanvasAgg(fig)
    ax_road = fig.add_axes((0.04, 0.42, 0.94, 0.52))
    extents = perc.extents  # (A, 4) x0, x1, y0, y1
    xs = np.concatenate([frame.boxes[:, 0], frame.agent_pose[:, 0], extents[:, 0], extents[:, 1]])
    ys = np.concatenate([frame.boxes[:, 1], frame.agent_pose[:, 1], extents[:, 2], extents[:, 3]])
    x0, x1, y0, y1 = xs.min() - 10, xs.max() + 10, ys.min() - 6, ys.max() + 6
    draw_road(ax_road, cfg, (x0, x1, y0, y1))
    draw_boxes(ax_road, frame.boxes, fill=True, fc="0.55", ec="0.3", lw=0.5, zorder=2)
    for a, name in enumerate(env.possible_agents):
        col = AGENT_COLOURS[a % len(AGENT_COLOURS)]
        gx0, gx1, gy0, gy1 = perc.grids[a].extent
        ax_road.add_patch(Rectangle((gx0, gy0), gx1 - gx0, gy1 - gy0, fill=False, ec=col, lw=0.8, ls=":", zorder=3))
        det = env.last_detections.get(name, perc.local_boxes[a])
        draw_boxes(ax_road, det, fill=False, ec=col, lw=1.2, zorder=4)
        ax_road.plot(
            *frame.agent_pose[a, :2], marker={"rsu": "^", "uav": "P"}.get(name[:3], "o"), color=col, ms=8, zorder=5
        )
        ax_road.annotate(
            name, frame.agent_pose[a, :2], xytext=(4, 6), textcoords="offset points", color=col, fontsize=8
        )
    ax_road.set_xlim(x0, x1)
    ax_road.set_ylim(y0, y1)
    ax_road.set_aspect("auto")
    ax_road.set_title(
        f"{cfg.scenario}  frame {frame.index}  (grey: ground truth, outlines: each agent's fused detections)",
        fontsize=9,
    )
    ext = perc.grids[agent].extent
    ax_conf = fig.add_axes((0.04, 0.06, 0.45, 0.28))
    ax_conf.imshow(
        perc.type_confidence[agent].max(axis=0),
        origin="lower",
        extent=ext,
        vmin=0,
        vmax=1,
        cmap="viridis",
        aspect="auto",
    )
    ax_conf.set_title(f"{env.possible_agents[agent]}: own confidence (max over types)", fontsize=8)
    ax_recv = fig.add_axes((0.53, 0.06, 0.45, 0.28))
    d = env.last_deliveries.get(env.possible_agents[agent])
    recv = np.zeros(env.grid_shape)
    if d is not None:
        recv = d.inter.any(axis=(0, 1)).astype(float) * 2
        for b in d.late:
            if len(b):
                rows, cols = perc.grids[agent].cell_of(b[:, :2])
                ok = (rows >= 0) & (rows < recv.shape[0]) & (cols >= 0) & (cols < recv.shape[1])
                recv[rows[ok], cols[ok]] = np.maximum(recv[rows[ok], cols[ok]], 1)
    ax_recv.imshow(recv, origin="lower", extent=ext, vmin=0, vmax=2, cmap="magma", aspect="auto")
    ax_recv.set_title("cells received (bright: intermediate features, dim: late boxes)", fontsize=8)
    for ax in (ax_conf, ax_recv):
        ax.tick_params(labelsize=7)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img


def show_frame(image: np.ndarray, window: dict, fps: float) -> None:
    """Show an H x W x 3 image in a pyplot window kept in `window` (the env's); on a backend with no
    window (headless: Agg) the image is drawn and nothing is shown."""
    import matplotlib.pyplot as plt

    if "artist" not in window:
        fig = plt.figure("hydracollab", figsize=(image.shape[1] / 80, image.shape[0] / 80), dpi=80)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_axis_off()
        window["fig"], window["artist"] = fig, ax.imshow(image)
    else:
        window["artist"].set_data(image)
    if matplotlib.get_backend().lower() not in NON_INTERACTIVE:
        plt.pause(1.0 / fps)
    else:
        window["fig"].canvas.draw()


def close_window(window: dict) -> None:
    """Close the pyplot window of :func:`show_frame`, if one was opened."""
    if "fig" in window:
        import matplotlib.pyplot as plt

        plt.close(window.pop("fig"))
        window.clear()
