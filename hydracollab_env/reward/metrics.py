"""Detection metrics: matching, VOC all-points AP, accumulators, communication volume.

The rotated IoU they match by is :func:`world.boxes.rotated_iou`.

Boxes are ``[x, y, length, width, yaw]`` in metres / radians, yaw counter-clockwise
from +x (world frame); predictions carry a sixth column, the score.

Matching (OpenCOOD protocol): per frame, predictions in falling score order, each
to the still unmatched ground-truth box of highest IoU; a true positive when that
IoU >= the threshold. Dataset AP sorts all frames' predictions together by score,
makes precision monotone and sums it over the recall steps (VOC all-points).

Distance matching (``metric="distance"``, nuScenes style, the drone scenario):
the same greedy rule with centre distance in place of IoU, each prediction taking
the nearest still unmatched ground truth, a true positive within 0.5 / 1 / 2 / 4 m;
mAP is the mean of the four APs (same VOC all-points AP; nuScenes' extra clipping
of low recall / precision is not applied).

Per-frame AP (the reward's): a frame without ground truth scores 1.0 when it also
has no predictions (nothing to find, nothing claimed) and 0.0 otherwise; with
several thresholds it is the mean over them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from ..world.boxes import box_pair_iou, rotated_iou_reference

IOU_THRESHOLDS = (0.3, 0.5, 0.7)
DISTANCE_THRESHOLDS = (0.5, 1.0, 2.0, 4.0)  # m


def thresholds_of(metric: str) -> tuple:
    return IOU_THRESHOLDS if metric == "iou" else DISTANCE_THRESHOLDS


def metric_names(metric: str) -> list[str]:
    """Column names of a metric's APs, e.g. ``ap@0.7`` (IoU) or ``ap@2m`` and ``map`` (distance)."""
    if metric == "iou":
        return [f"ap@{t:g}" for t in IOU_THRESHOLDS]
    return [f"ap@{t:g}m" for t in DISTANCE_THRESHOLDS] + ["map"]


def named_aps(ap: dict, metric: str) -> dict:
    """{threshold: AP} -> {column name: AP}, with the mean for the distance metric."""
    names = metric_names(metric)
    out = {n: float(ap[t]) for n, t in zip(names, thresholds_of(metric))}
    if metric == "distance":
        out["map"] = float(np.mean([ap[t] for t in DISTANCE_THRESHOLDS]))
    return out


def _match_all(
    preds: list, gts: list, thresholds: tuple, metric: str
) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """Predictions sorted per frame (falling score), their frame bounds (G + 1,), GT
    counts (G,) and tp (N, T) over all frames' predictions in that order."""
    preds = [np.asarray(p, dtype=np.float64).reshape(-1, 6) for p in preds]
    preds = [p[np.argsort(-p[:, 5], kind="stable")] for p in preds]
    gts = [np.asarray(g, dtype=np.float64).reshape(-1, np.shape(g)[-1] if np.size(g) else 5)[:, :5] for g in gts]
    n_g = np.array([len(g) for g in gts], dtype=np.int64)
    p_bounds = np.cumsum([0] + [len(p) for p in preds]).astype(np.int64)
    g_bounds = np.cumsum(np.concatenate([[0], n_g])).astype(np.int64)
    allp = np.concatenate(preds) if preds else np.zeros((0, 6))
    allg = np.ascontiguousarray(np.concatenate(gts)) if gts else np.zeros((0, 5))
    cut = np.asarray(thresholds, dtype=np.float64)
    tp = _greedy_match(allp, p_bounds, allg, g_bounds, cut if metric == "iou" else -cut, metric == "iou")
    return preds, p_bounds, n_g, tp


def match_batch(preds: list, gts: list, thresholds: tuple = IOU_THRESHOLDS, metric: str = "iou") -> list:
    """Greedy matching of G frames at once.

    preds: G x (N_g, 6) with score last; gts: G x (M_g, >=5). Returns G x
    (scores (N_g,), tp (N_g, len(thresholds)) bool), predictions in falling score order.
    """
    preds, bounds, _, tp = _match_all(preds, gts, thresholds, metric)
    return [(p[:, 5].copy(), tp[bounds[g] : bounds[g + 1]]) for g, p in enumerate(preds)]


@numba.njit(cache=True)
def _greedy_match(
    pred: np.ndarray, p_bounds: np.ndarray, gt: np.ndarray, g_bounds: np.ndarray, cut: np.ndarray, iou: bool
) -> np.ndarray:
    """tp (N, T) bool of predictions (N, 6) against GT (M, 5), frame g holding rows
    p_bounds[g]:p_bounds[g + 1] (falling score) and g_bounds[g]:g_bounds[g + 1].

    Similarity: IoU (pairs whose bounding circles do not touch: none), or minus the
    centre distance, with `cut` on the same scale. Per threshold, each prediction in
    turn takes the still unmatched GT of highest similarity (the first on ties) and is
    a true positive when that similarity reaches the threshold.
    """
    tp = np.zeros((pred.shape[0], cut.shape[0]), dtype=np.bool_)
    pa, pb = np.empty((4, 2)), np.empty((4, 2))
    for g in range(p_bounds.shape[0] - 1):
        p0, n = p_bounds[g], p_bounds[g + 1] - p_bounds[g]
        g0, m = g_bounds[g], g_bounds[g + 1] - g_bounds[g]
        if n == 0 or m == 0:
            continue
        sim = np.full((n, m), -np.inf)
        for i in range(n):
            a = pred[p0 + i]
            for j in range(m):
                b = gt[g0 + j]
                d2 = (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2
                if not iou:
                    sim[i, j] = -math.sqrt(d2)
                elif d2 < (0.5 * (math.hypot(a[2], a[3]) + math.hypot(b[2], b[3]))) ** 2:
                    sim[i, j] = box_pair_iou(a, b, pa, pb)
        for t in range(cut.shape[0]):
            used = np.zeros(m, dtype=np.bool_)
            for i in range(n):
                best, best_j = -np.inf, -1
                for j in range(m):
                    if not used[j] and sim[i, j] > best:
                        best, best_j = sim[i, j], j
                if best_j >= 0 and best >= cut[t]:
                    used[best_j] = True
                    tp[p0 + i, t] = True
    return tp


def match_frame(
    pred: np.ndarray, gt: np.ndarray, thresholds: tuple = IOU_THRESHOLDS, metric: str = "iou"
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching of one frame (see :func:`match_batch`)."""
    return match_batch([pred], [gt], thresholds, metric)[0]


def match_frame_reference(
    pred: np.ndarray, gt: np.ndarray, thresholds: tuple = IOU_THRESHOLDS, metric: str = "iou"
) -> tuple[np.ndarray, np.ndarray]:
    """Plain-loop reference of :func:`match_frame` over the full IoU / distance matrix."""
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 6)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 5)
    pred = pred[np.argsort(-pred[:, 5], kind="stable")]
    tp = np.zeros((len(pred), len(thresholds)), dtype=bool)
    if metric == "iou":
        sim = rotated_iou_reference(pred[:, :5], gt) if len(pred) and len(gt) else np.zeros((len(pred), len(gt)))
        cut = list(thresholds)
    else:
        sim = -np.array([[math.hypot(p[0] - g[0], p[1] - g[1]) for g in gt] for p in pred]).reshape(len(pred), len(gt))
        cut = [-t for t in thresholds]
    for t_idx, thr in enumerate(cut):
        free = [True] * len(gt)
        for k in range(len(pred)):
            best, best_j = -np.inf, -1
            for j in range(len(gt)):
                if free[j] and sim[k, j] > best:
                    best, best_j = sim[k, j], j
            if best_j >= 0 and best >= thr:
                tp[k, t_idx] = True
                free[best_j] = False
    return pred[:, 5].copy(), tp


def voc_ap(scores: np.ndarray, tp: np.ndarray, n_gt: int) -> float:
    """VOC all-points AP of predictions (any order) against n_gt ground-truth boxes."""
    if n_gt <= 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores), kind="stable")
    tp = np.asarray(tp, dtype=np.float64)[order]
    if len(tp) == 0:
        return 0.0
    ctp = np.cumsum(tp)
    cfp = np.cumsum(1.0 - tp)
    rec = ctp / n_gt
    prec = ctp / np.maximum(ctp + cfp, 1e-12)
    mrec = np.concatenate([[0.0], rec, [1.0]])
    mpre = np.concatenate([[0.0], prec, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


def frame_ap_batch(preds: list, gts: list, iou: float | tuple = 0.5, metric: str = "iou") -> np.ndarray:
    """Per-frame AP of G frames with the no-ground-truth rule -> (G,). `iou` is one
    threshold or a tuple of them (then the mean over them, e.g. the distance mAP)."""
    thresholds = tuple(iou) if isinstance(iou, (tuple, list)) else (iou,)
    _, bounds, n_gt, tp = _match_all(preds, gts, thresholds, metric)
    return _frame_aps(tp, bounds, n_gt)


@numba.njit(cache=True)
def _frame_aps(tp: np.ndarray, bounds: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """(G,) per-frame VOC all-points AP, mean over the T columns of tp (N, T), frame g
    holding rows bounds[g]:bounds[g + 1] in falling score order. AP = sum over its true
    positives of (1 / n_gt) times the precision envelope (max precision from there on).
    A frame without GT scores 1 with no predictions, else 0."""
    n_frames, n_t = n_gt.shape[0], tp.shape[1]
    out = np.zeros(n_frames)
    for g in range(n_frames):
        p0, n = bounds[g], bounds[g + 1] - bounds[g]
        if n_gt[g] == 0:
            out[g] = 1.0 if n == 0 else 0.0
            continue
        prec = np.empty(n)
        for t in range(n_t):
            hits = 0
            for k in range(n):
                hits += tp[p0 + k, t]
                prec[k] = hits / (k + 1)
            ap, envelope = 0.0, 0.0
            for k in range(n - 1, -1, -1):
                envelope = max(envelope, prec[k])
                if tp[p0 + k, t]:
                    ap += envelope / n_gt[g]
            out[g] += min(max(ap, 0.0), 1.0) / n_t
    return out


def frame_ap(pred: np.ndarray, gt: np.ndarray, iou: float | tuple = 0.5, metric: str = "iou") -> float:
    """Per-frame AP: 1.0 for a frame with neither GT nor predictions, 0.0 for
    predictions without GT, VOC all-points AP (mean over thresholds) otherwise."""
    return float(frame_ap_batch([pred], [gt], iou, metric)[0])


@dataclass
class APAccumulator:
    """Dataset-level AP over many frames: predictions of all frames sorted together."""

    thresholds: tuple = IOU_THRESHOLDS
    metric: str = "iou"
    _scores: list = field(default_factory=list)
    _tp: list = field(default_factory=list)
    _frame_gt: list = field(default_factory=list)
    n_gt: int = 0
    n_frames: int = 0

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        scores, tp = match_frame(pred, gt, self.thresholds, self.metric)
        self._scores.append(scores)
        self._tp.append(tp)
        self._frame_gt.append(int(np.size(gt) and len(np.asarray(gt).reshape(-1, 5))))
        self.n_gt += self._frame_gt[-1]
        self.n_frames += 1

    def select(self, frames: list[int]) -> APAccumulator:
        """The accumulator of the given frames only (indices in the order added): the same AP as
        adding just those frames, without matching them again."""
        sub = APAccumulator(self.thresholds, self.metric)
        for k in frames:
            sub._scores.append(self._scores[k])
            sub._tp.append(self._tp[k])
            sub._frame_gt.append(self._frame_gt[k])
            sub.n_gt += self._frame_gt[k]
            sub.n_frames += 1
        return sub

    def pooled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every frame's predictions in the order added: scores (N,), tp (N, T), predictions per
        frame (G,), ground-truth boxes per frame (G,)."""
        scores = np.concatenate(self._scores).astype(np.float64) if self._scores else np.zeros(0)
        tp = np.concatenate(self._tp) if self._tp else np.zeros((0, len(self.thresholds)), dtype=bool)
        sizes = np.array([len(s) for s in self._scores], dtype=np.int64)
        return scores, tp.astype(bool), sizes, np.array(self._frame_gt, dtype=np.int64)

    def ap(self) -> dict[float, float]:
        """{threshold: AP}; NaN where no ground truth was seen."""
        scores, tp, _, _ = self.pooled()
        return {thr: voc_ap(scores, tp[:, k], self.n_gt) for k, thr in enumerate(self.thresholds)}


def comm_log2(n_bytes: float) -> float:
    """The paper's "Comm (log2)": log2 of bytes, 0 for no communication."""
    return math.log2(n_bytes) if n_bytes > 0 else 0.0
