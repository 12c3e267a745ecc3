"""Messages j -> i and their bytes (the paper's formulas, section V).

For receiver i and the peer in slot p (agent j), given i's action:

- intermediate: every requested type l that j carries, in the cells of i's grid
  marked 2 that also lie in j's grid: ``|I^inter| · D_l · 32/8`` bytes;
- late: j's own detections (its local output) whose centres fall in cells of i's
  grid marked 1: ``|O_{j->i}| · D_b · 32/8`` bytes;
- cells outside j's grid, peers out of comm range and types j lacks carry and
  cost nothing; the ego never pays for itself.

With a budget B, the requested items (one per (peer, type, cell), one per late
box) are kept in falling sender-confidence order (cell: j's confidence of that
type there; box: its score) while the running total stays <= B, i.e. the lowest
confidence items are trimmed first until the message fits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bev import warp
from .config import Config
from .perception import FramePerception

BYTES_PER_FLOAT = 32 // 8


@dataclass
class Delivery:
    """What one receiver gets in one frame (P peer slots, T types, its H x W grid)."""

    inter: np.ndarray  # (P, T, H, W) bool delivered intermediate cells
    late: list  # P x (K_p, 6) delivered late boxes, world frame
    bytes_inter: float  # delivered intermediate bytes
    bytes_late: float  # delivered late bytes
    bytes_requested: float  # what the action asked for, before the budget
    bytes_premap: float  # pre-round confidence-map exchange (reported apart)

    @property
    def bytes(self) -> float:
        return self.bytes_inter + self.bytes_late


def peer_slots(n_agents: int) -> list[list[int]]:
    """slots[i][p] = agent index of receiver i's peer slot p (all others, in order)."""
    return [[j for j in range(n_agents) if j != i] for i in range(n_agents)]


def comm_live(perc: FramePerception, config: Config) -> np.ndarray:
    """(A, P) bool: the peer in slot p is within comm range of agent i."""
    pose = perc.frame.agent_pose[:, :2]
    d = np.hypot(pose[:, None, 0] - pose[None, :, 0], pose[:, None, 1] - pose[None, :, 1])
    slots = peer_slots(len(pose))
    return np.array([[d[i, j] <= config.comm.range_m for j in row] for i, row in enumerate(slots)], dtype=bool).reshape(len(pose), -1)


def in_peer_grid(perc: FramePerception, i: int, j: int) -> np.ndarray:
    """(H, W) bool: cells of i's grid that lie in j's grid."""
    gi, gj = perc.grids[i], perc.grids[j]
    out = np.zeros((gi.height, gi.width), dtype=bool)
    ov = gi.overlap(gj)
    if ov is not None:
        out[ov[0], ov[1]] = True
    return out


def peer_maps(perc: FramePerception, i: int, j: int) -> np.ndarray:
    """j's confidence maps (T, H, W) warped into i's grid (zeros outside j's grid)."""
    return warp(perc.type_confidence[j], perc.grids[j], perc.grids[i])


def deliver(
    perc: FramePerception,
    i: int,
    request: np.ndarray,
    regions: np.ndarray,
    live: np.ndarray,
    config: Config,
) -> Delivery:
    """Messages to receiver i. request (P, T) bool, regions (P, H, W) in {0, 1, 2}, live (P,) bool."""
    slots = peer_slots(len(perc.grids))[i]
    n_p, n_t = request.shape
    h, w = regions.shape[1:]
    d_l = np.array([config.comm.feature_channels[t] for t in config.feature_types], dtype=np.float64) * BYTES_PER_FLOAT
    d_b = config.comm.box_dim * BYTES_PER_FLOAT
    inter = np.zeros((n_p, n_t, h, w), dtype=bool)
    late_boxes, late_score_cells = [], []
    premap = 0.0
    grid_i = perc.grids[i]
    for p, j in enumerate(slots):
        if not live[p]:
            late_boxes.append(np.zeros((0, 6)))
            continue
        inside = in_peer_grid(perc, i, j)
        premap += float(inside.sum()) * perc.type_available[j].sum() * BYTES_PER_FLOAT
        want = request[p] & perc.type_available[j]
        if want.any():
            cells = (regions[p] == 2) & inside
            inter[p, want] = cells
        boxes = perc.local_boxes[j]
        if len(boxes):
            rows, cols = grid_i.cell_of(boxes[:, :2])
            ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
            sel = np.zeros(len(boxes), dtype=bool)
            sel[ok] = regions[p][rows[ok], cols[ok]] == 1
            boxes = boxes[sel]
        late_boxes.append(boxes)
    n_cells = inter.sum(axis=(2, 3))  # (P, T)
    n_late = np.array([len(b) for b in late_boxes])
    requested = float((n_cells * d_l[None, :]).sum() + n_late.sum() * d_b)
    budget = config.comm.budget_bytes
    if budget is not None and requested > budget:
        inter, late_boxes = _trim(perc, i, slots, inter, late_boxes, d_l, d_b, budget)
        n_cells = inter.sum(axis=(2, 3))
        n_late = np.array([len(b) for b in late_boxes])
    return Delivery(
        inter=inter,
        late=late_boxes,
        bytes_inter=float((n_cells * d_l[None, :]).sum()),
        bytes_late=float(n_late.sum() * d_b),
        bytes_requested=requested,
        bytes_premap=premap,
    )


def _trim(perc, i, slots, inter, late_boxes, d_l, d_b, budget):
    """Keep the most confident items whose running byte total fits the budget."""
    pp, tt, rr, cc = np.nonzero(inter)
    conf = np.zeros(len(pp))
    for p in np.unique(pp):
        maps = peer_maps(perc, i, slots[p])
        m = pp == p
        conf[m] = maps[tt[m], rr[m], cc[m]]
    late_p = np.concatenate([np.full(len(b), p) for p, b in enumerate(late_boxes)]).astype(np.int64)
    late_k = np.concatenate([np.arange(len(b)) for b in late_boxes]).astype(np.int64)
    late_conf = np.concatenate([b[:, 5] for b in late_boxes]) if len(late_p) else np.zeros(0)
    all_conf = np.concatenate([conf, late_conf])
    cost = np.concatenate([d_l[tt], np.full(len(late_p), float(d_b))])
    order = np.argsort(-all_conf, kind="stable")
    fits = np.cumsum(cost[order]) <= budget + 1e-9
    n_keep = int(np.argmin(fits)) if not fits.all() else len(order)
    kept = np.zeros(len(order), dtype=bool)
    kept[order[:n_keep]] = True
    new_inter = np.zeros_like(inter)
    k_in = kept[: len(pp)]
    new_inter[pp[k_in], tt[k_in], rr[k_in], cc[k_in]] = True
    k_late = kept[len(pp) :]
    new_late = [b[late_k[(late_p == p) & k_late]] for p, b in enumerate(late_boxes)]
    return new_inter, new_late
