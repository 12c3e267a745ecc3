"""Fusion at the receiver: own features (+) received features, decode, merge late boxes.

Intermediate fusion works on feature entries (:class:`bev.Splats`): the receiver
takes its own entries plus, for each peer, the entries of the sensors behind the
delivered types in the delivered cells (a sensor requested through two types is
counted once).

- ``sum`` (default) adds them: evidence accumulates, so two weak views of one car
  make one confident detection (confidence is the noisy-OR of their scores) and
  its box is the evidence-weighted average of the views;
- ``max`` keeps, per cell, the contributor with the most evidence (F-Cooper's
  max-out fusion).

Then decode (peaks + NMS), add the late boxes received, rotated NMS again.
Everything is batched over receivers and peers.
"""

from __future__ import annotations

import numpy as np

from .bev import E, CellSums, cell_sums
from .comm import CommGeometry, arrivals
from .config import Config
from .perception import FramePerception, decode


def fused_entries(perc: FramePerception, geo: CommGeometry, receivers: list, deliveries: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Splat entries each receiver fuses: (entry index, receiver position k, contributor: 0 own, 1 + p peer slot p)."""
    order = np.argsort(perc.entry_agent, kind="stable")
    bounds = np.searchsorted(perc.entry_agent[order], np.arange(len(perc.grids) + 1))

    def of(agent: int) -> np.ndarray:
        return order[bounds[agent] : bounds[agent + 1]]

    idx = [of(i) for i in receivers]
    rec = [np.full(len(e), k) for k, e in enumerate(idx)]
    who = [np.zeros(len(e), dtype=np.int64) for e in idx]
    sent = np.stack([deliveries[i].sensors.any(axis=1) for i in receivers])  # (R, P)
    ks, ps = np.nonzero(sent)
    if len(ks):
        peer_idx = [of(geo.slots[receivers[k]][p]) for k, p in zip(ks.tolist(), ps.tolist())]
        cnt = [len(e) for e in peer_idx]
        e = np.concatenate(peer_idx)
        pk, pp = np.repeat(ks, cnt), np.repeat(ps, cnt)
        gi = [perc.grids[i] for i in receivers]
        iy0 = np.array([g.iy0 for g in gi])[pk]
        ix0 = np.array([g.ix0 for g in gi])[pk]
        h, w = gi[0].height, gi[0].width
        r = perc.splats.row[e] - iy0
        c = perc.splats.col[e] - ix0
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        e, pk, pp, r, c = e[ok], pk[ok], pp[ok], r[ok], c[ok]
        sel = arrivals([deliveries[i] for i in receivers], pk, pp, perc.entry_sensor[e], r, c)
        idx.append(e[sel])
        rec.append(pk[sel])
        who.append(1 + pp[sel])
    return np.concatenate(idx), np.concatenate(rec), np.concatenate(who)


def _max_out(cs: CellSums, n_contrib: int) -> CellSums:
    """Per (receiver, cell), keep the contributor with the most evidence."""
    recv = cs.slot // n_contrib
    order = np.lexsort((-cs.values[:, E], cs.col, cs.row, recv))
    key = ((recv * cs.height + cs.row) * cs.width + cs.col)[order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    o = order[first]
    return CellSums(recv[o], cs.row[o], cs.col[o], cs.values[o], cs.n_slots // n_contrib, cs.height, cs.width)


def fuse(perc: FramePerception, geo: CommGeometry, deliveries: list, config: Config) -> list:
    """Fused detections (K_i, 6) of every receiver (world frame, falling score).

    Each receiver that got anything decodes its own + received entries, adds its
    late boxes, and one rotated NMS (batched over receivers) settles overlaps.
    Receivers that got nothing keep their own detections.
    """
    n_a = len(perc.grids)
    out = [perc.local_boxes[i] for i in range(n_a)]
    touched = [i for i, d in enumerate(deliveries) if d.sensors.any() or any(len(b) for b in d.late)]
    if not touched:
        return out
    grids = [perc.grids[i] for i in touched]
    idx, rec, who = fused_entries(perc, geo, touched, deliveries)
    sp = perc.splats.select(idx)
    if config.comm.fusion == "max":
        cs = _max_out(cell_sums(sp, rec * n_a + who, [g for g in grids for _ in range(n_a)]), n_a)
    else:
        cs = cell_sums(sp, rec, grids)
    late = [np.concatenate(deliveries[i].late) for i in touched]
    for k, boxes in enumerate(decode(cs, grids, config.bev.det_threshold, config.bev.nms_iou, late)):
        out[touched[k]] = boxes
    return out
