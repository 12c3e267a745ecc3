"""Fusion at the receiver: own features (+) received features, decode, merge late boxes.

Intermediate fusion works on feature entries (:class:`bev.Splats`): the receiver
takes its own entries plus, for each peer, the entries of the sensors behind the
delivered types whose cells were delivered (a sensor requested through two
types is counted once).

- ``sum`` (default) adds them: evidence accumulates, so two weak views of one car
  make one confident detection (confidence is the noisy-OR of their scores) and
  its box is the evidence-weighted average of the views;
- ``max`` keeps, per cell, the contributor with the most evidence (F-Cooper's
  max-out fusion).

Then decode (peaks + NMS), add the late boxes received, rotated NMS again.
"""

from __future__ import annotations

import numpy as np

from .bev import E, CellSums, cell_sums
from .comm import Delivery, peer_slots
from .config import SENSOR_KINDS, Config
from .perception import FramePerception, decode, nms_keep


def _sensor_cells(delivery: Delivery, p: int, config: Config) -> np.ndarray:
    """(S, H, W) bool: cells in which each sensor's features came from peer slot p."""
    member = np.array([[s in config.type_sensors[t] for t in config.feature_types] for s in SENSOR_KINDS])  # (S, T)
    inter = delivery.inter[p]  # (T, H, W)
    out = np.zeros((len(SENSOR_KINDS),) + inter.shape[1:], dtype=bool)
    for s_idx in range(len(SENSOR_KINDS)):
        types = np.nonzero(member[s_idx])[0]
        if len(types):
            out[s_idx] = inter[types].any(axis=0)
    return out


def fused_entries(perc: FramePerception, i: int, delivery: Delivery, config: Config) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the splat entries receiver i fuses, and their contributor (0 = own, 1 + p = peer slot p)."""
    idx = [np.flatnonzero(perc.entry_agent == i)]
    who = [np.zeros(len(idx[0]), dtype=np.int64)]
    grid = perc.grids[i]
    sp = perc.splats
    for p, j in enumerate(peer_slots(len(perc.grids))[i]):
        if not delivery.inter[p].any():
            continue
        cells = _sensor_cells(delivery, p, config)
        mine = np.flatnonzero(perc.entry_agent == j)
        r = sp.row[mine] - grid.iy0
        c = sp.col[mine] - grid.ix0
        ok = (r >= 0) & (r < grid.height) & (c >= 0) & (c < grid.width)
        mine, r, c = mine[ok], r[ok], c[ok]
        sel = cells[perc.entry_sensor[mine], r, c]
        idx.append(mine[sel])
        who.append(np.full(int(sel.sum()), 1 + p, dtype=np.int64))
    return np.concatenate(idx), np.concatenate(who)


def _max_out(cs: CellSums, n_contrib: int) -> CellSums:
    """Per (receiver, cell), keep the contributor with the most evidence."""
    recv = cs.slot // n_contrib
    order = np.lexsort((-cs.values[:, E], cs.col, cs.row, recv))
    key = (recv * cs.height + cs.row) * cs.width + cs.col
    key = key[order]
    first = np.concatenate([[True], key[1:] != key[:-1]]) if len(key) else np.zeros(0, dtype=bool)
    o = order[first]
    return CellSums(recv[o], cs.row[o], cs.col[o], cs.values[o], cs.n_slots // n_contrib, cs.height, cs.width)


def fuse(perc: FramePerception, deliveries: list, config: Config) -> list:
    """Fused detections (K_i, 6) of every receiver (world frame, falling score)."""
    n_a = len(perc.grids)
    out = [perc.local_boxes[i] for i in range(n_a)]
    got_inter = [d.inter.any() for d in deliveries]
    receivers = [i for i in range(n_a) if got_inter[i]]
    if receivers:
        n_contrib = n_a  # own + P peers
        idx, slot = [], []
        for k, i in enumerate(receivers):
            e, who = fused_entries(perc, i, deliveries[i], config)
            idx.append(e)
            slot.append(k * n_contrib + who if config.comm.fusion == "max" else np.full(len(e), k))
        idx, slot = np.concatenate(idx), np.concatenate(slot)
        if config.comm.fusion == "max":
            grids = [perc.grids[i] for i in receivers for _ in range(n_contrib)]
            cs = _max_out(cell_sums(perc.splats.select(idx), slot, grids), n_contrib)
        else:
            cs = cell_sums(perc.splats.select(idx), slot, [perc.grids[i] for i in receivers])
        boxes = decode(cs, [perc.grids[i] for i in receivers], config.bev.det_threshold, config.bev.nms_iou)
        for k, i in enumerate(receivers):
            out[i] = boxes[k]
    merge = [i for i, d in enumerate(deliveries) if any(len(b) for b in d.late)]
    if merge:  # one batched NMS over every receiver's own + late boxes
        parts = [np.concatenate([out[i]] + deliveries[i].late, axis=0) for i in merge]
        group = np.repeat(np.arange(len(merge)), [len(b) for b in parts])
        boxes = np.concatenate(parts)
        order = np.lexsort((-boxes[:, 5], group))
        boxes, group = boxes[order], group[order]
        keep = nms_keep(boxes, group, config.bev.nms_iou)
        boxes, group = boxes[keep], group[keep]
        for k, i in enumerate(merge):
            out[i] = boxes[group == k]
    return out
