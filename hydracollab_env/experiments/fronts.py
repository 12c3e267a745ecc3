"""Accuracy / bandwidth fronts: which points no other beats, and the best AP a sweep reaches within a
byte budget."""

from __future__ import annotations

import numpy as np


def pareto_front(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats (lower x and higher y), by x."""
    order = np.lexsort((-y, x))
    front, best = [], -np.inf
    for k in order:
        if y[k] > best:
            front.append(k)
            best = y[k]
    return np.array(front, dtype=int)


def ap_at_bytes(points: list, budget: float) -> float | None:
    """The best headline AP a lambda sweep reaches with at most `budget` bytes per receiver per frame:
    the sweep's points (bytes, AP), joined linearly in AP over log-bytes, read at the budget and below;
    None when every point costs more."""
    pts = sorted(points)
    best = [ap for b, ap in pts if b <= budget]
    for (b0, a0), (b1, a1) in zip(pts, pts[1:]):
        if 0 < b0 <= budget < b1:
            best.append(a0 + (a1 - a0) * (np.log(budget) - np.log(b0)) / (np.log(b1) - np.log(b0)))
    return max(best) if best else None
