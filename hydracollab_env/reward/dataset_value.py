"""A frame's value to the dataset-level AP the tables score (``reward.ap_value = "dataset"``).

Per-frame AP ranks boxes only within their frame: it is indifferent to a score that is too
high or too low compared with the other frames', where dataset-level AP (every frame's boxes
sorted together, :class:`metrics.APAccumulator`) is not. This module values a frame's boxes by
their first-order contribution to the dataset AP of a reference pool (:class:`MarginalTable`:
the boxes of every receiver-frame of a reference split, their true-positive flags and the
ground-truth count G over F receiver-frames).

With the pool sorted by falling score, c_j and n_j the true positives and boxes at ranks 1..j,
the non-interpolated AP is ``(1 / G) sum_TP c_j / n_j``. A box at score s with flag t, inserted,
changes it to first order by

    (1 / G) [ t (p(s) + S1(s)) - S2(s) ]

with p(s) the pool's precision above s (the box included), S1(s) the sum of 1 / n_j and S2(s)
the sum of c_j / n_j^2 over the pool's true positives below s (each gains a box above: a TP lifts
their precision, a false positive lowers it). A frame's value (:func:`frame_values`) is the sum
over its boxes, times F: its share of the split's AP in per-frame units, so the mean over the
pool's own frames is exactly the pool's non-interpolated AP, and the mean over a policy's frames
is its dataset AP to first order in what it changes. A frame without boxes is worth 0; a false
positive costs what it takes from the true positives ranked below it. The mean over thresholds
(``reward.iou``'s one, or the distance mAP's four) is the value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import match_batch


@dataclass(frozen=True)
class MarginalTable:
    """The reference pool's rank structure, per threshold q (N boxes, Q thresholds; read only)."""

    thresholds: tuple  # (Q,) IoU (or centre-distance) thresholds, the reward's
    metric: str  # "iou" | "distance"
    scores_asc: np.ndarray  # (N,) the pool's scores, ascending
    tp_above: np.ndarray  # (Q, N + 1) true positives among the k highest-scored boxes, k = 0..N
    s1_below: np.ndarray  # (Q, N + 1) sum of 1 / n_j over the true positives among the N - k lowest
    s2_below: np.ndarray  # (Q, N + 1) sum of c_j / n_j^2 over the same
    n_gt: int  # G: ground-truth boxes of the pool's receiver-frames
    n_frames: int  # F: its receiver-frames

    @property
    def gt_per_frame(self) -> float:
        return self.n_gt / max(self.n_frames, 1)


def marginal_table(scores: np.ndarray, tp: np.ndarray, n_gt: int, n_frames: int, thresholds: tuple, metric: str):
    """The :class:`MarginalTable` of a pool: scores (N,), true-positive flags (N, Q) at `thresholds`."""
    scores = np.asarray(scores, dtype=np.float64)
    tp = np.asarray(tp, dtype=bool).reshape(len(scores), len(thresholds))
    if n_gt < 1 or n_frames < 1:
        raise ValueError(f"marginal_table: the pool needs ground truth and frames, got n_gt={n_gt}, frames={n_frames}")
    order = np.argsort(-scores, kind="stable")  # rank 1 first
    t = tp[order].T.astype(np.float64)  # (Q, N) in falling score
    n = np.arange(1, len(scores) + 1, dtype=np.float64)
    c = np.cumsum(t, axis=1)
    tp_above = np.concatenate([np.zeros((len(thresholds), 1)), c], axis=1)
    a, b = t / n, t * c / n**2  # each TP's d(c/n)/dc and -d(c/n)/dn

    def below(x):  # (Q, N + 1): sum over ranks k+1..N
        suffix = np.cumsum(x[:, ::-1], axis=1)[:, ::-1]
        return np.concatenate([suffix, np.zeros((len(thresholds), 1))], axis=1)

    out = MarginalTable(
        tuple(thresholds), metric, scores[order][::-1].copy(), tp_above, below(a), below(b), int(n_gt), int(n_frames)
    )
    for x in (out.scores_asc, out.tp_above, out.s1_below, out.s2_below):
        x.flags.writeable = False
    return out


def box_values(scores: np.ndarray, tp: np.ndarray, table: MarginalTable) -> np.ndarray:
    """(K,) each box's first-order value, in per-frame units (times F / G): scores (K,), flags (K, Q)."""
    scores = np.asarray(scores, dtype=np.float64)
    tp = np.asarray(tp, dtype=bool).reshape(len(scores), len(table.thresholds))
    n_pool = len(table.scores_asc)
    above = n_pool - np.searchsorted(table.scores_asc, scores, side="right")  # pool boxes ranked above
    out = np.zeros(len(scores))
    for q in range(len(table.thresholds)):
        p = (table.tp_above[q, above] + 1.0) / (above + 1.0)
        out += tp[:, q] * (p + table.s1_below[q, above]) - table.s2_below[q, above]
    return out / len(table.thresholds) / table.gt_per_frame


def frame_values(preds: list, gts: list, table: MarginalTable) -> np.ndarray:
    """(G,) each frame's value to the pool's dataset AP: the sum of its boxes' :func:`box_values`
    (boxes (K, 6) [.., score] matched to their ground truth (M, >=5) as the AP matches them)."""
    matched = match_batch(preds, gts, table.thresholds, table.metric)
    sizes = [len(s) for s, _ in matched]
    if not sum(sizes):
        return np.zeros(len(preds))
    scores, tp = np.concatenate([s for s, _ in matched]), np.concatenate([t for _, t in matched])
    frame = np.repeat(np.arange(len(preds)), sizes)
    return np.bincount(frame, weights=box_values(scores, tp, table), minlength=len(preds))


def frame_values_reference(preds: list, gts: list, table: MarginalTable) -> np.ndarray:
    """Plain-loop reference of :func:`frame_values`: one frame, one box, one threshold at a time."""
    out = np.zeros(len(preds))
    asc = list(table.scores_asc)
    for g, (scores, tp) in enumerate(match_batch(preds, gts, table.thresholds, table.metric)):
        for k, s in enumerate(scores):
            above = sum(1 for x in asc if x > s)
            v = 0.0
            for q in range(len(table.thresholds)):
                p = (table.tp_above[q, above] + 1.0) / (above + 1.0)
                v += (p + table.s1_below[q, above]) * tp[k, q] - table.s2_below[q, above]
            out[g] += v / len(table.thresholds) / table.gt_per_frame
    return out


def non_interpolated_ap(scores: np.ndarray, tp: np.ndarray, n_gt: int) -> float:
    """Plain-loop reference: ``(1 / G) sum_TP c_j / n_j`` of boxes (N,) with flags (N,) in falling score."""
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    hits, total = 0, 0.0
    for rank, j in enumerate(order, start=1):
        if tp[j]:
            hits += 1
            total += hits / rank
    return total / n_gt
