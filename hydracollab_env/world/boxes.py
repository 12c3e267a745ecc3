"""Box geometry of the BEV plane: corners, rotated IoU (compiled kernel and plain reference), near pairs.

Boxes are ``[x, y, length, width, yaw, ...]`` in metres / radians, yaw counter-clockwise
from +x (world frame); extra columns (a score) are ignored. Sensors, perception,
metrics and rendering all take their geometry from here.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(N, >=5) boxes -> (N, 4, 2) corners, counter-clockwise."""
    b = np.asarray(boxes, dtype=np.float64)
    c, s = np.cos(b[:, 4]), np.sin(b[:, 4])
    hl, hw = b[:, 2] / 2, b[:, 3] / 2
    sx = np.array([1.0, -1.0, -1.0, 1.0])
    sy = np.array([1.0, 1.0, -1.0, -1.0])
    dx = sx[None] * hl[:, None]
    dy = sy[None] * hw[:, None]
    x = b[:, 0:1] + dx * c[:, None] - dy * s[:, None]
    y = b[:, 1:2] + dx * s[:, None] + dy * c[:, None]
    return np.stack([x, y], axis=-1)


@numba.njit(cache=True)
def corners_into(box: np.ndarray, cx: float, cy: float, out: np.ndarray) -> None:
    """Corners (4, 2) of one box [x, y, l, w, yaw, ...] relative to (cx, cy), ccw, as :func:`box_corners`."""
    c, s = math.cos(box[4]), math.sin(box[4])
    hl, hw = box[2] / 2, box[3] / 2
    for k, (sx, sy) in enumerate(((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))):
        dx, dy = sx * hl, sy * hw
        out[k, 0] = (box[0] + dx * c - dy * s) - cx
        out[k, 1] = (box[1] + dx * s + dy * c) - cy


@numba.njit(cache=True)
def _edges_inside(p: np.ndarray, q: np.ndarray, keep_shared: bool) -> float:
    """Green's-theorem contribution of the parts of p's edges inside q.

    p, q: (4, 2) convex ccw quads (metres). Each edge of p is clipped to q's four
    half-planes (Cyrus-Beck); the kept sub-segment (a, b) adds cross(a, b) / 2. An
    edge of p lying on an edge of q counts only where `keep_shared` (p is A) and both run
    the same way, so a shared boundary counts once.
    """
    total = 0.0
    for i in range(4):
        ax, ay = p[i, 0], p[i, 1]
        dx, dy = p[(i + 1) % 4, 0] - ax, p[(i + 1) % 4, 1] - ay
        t_lo, t_hi, dead = 0.0, 1.0, False
        for m in range(4):
            ex, ey = q[(m + 1) % 4, 0] - q[m, 0], q[(m + 1) % 4, 1] - q[m, 1]
            num = ex * (ay - q[m, 1]) - ey * (ax - q[m, 0])  # side at t = 0; inside: >= 0
            den = ex * dy - ey * dx  # change of side per unit t
            if abs(den) <= 1e-12:  # parallel: wholly inside or outside this half-plane
                # collinear? judged on A's start against B's line in both passes (the same numbers in
                # the same order), so a boundary piece counts once even where the lines lie ~1e-9 apart
                sep = num if keep_shared else dx * (q[m, 1] - ay) - dy * (q[m, 0] - ax)
                if abs(sep) <= 1e-9:
                    dead |= not (keep_shared and dx * ex + dy * ey > 0)
                else:
                    dead |= num < 0
            elif den > 0:
                t_lo = max(t_lo, -num / den)
            else:
                t_hi = min(t_hi, -num / den)
        t_lo, t_hi = min(max(t_lo, 0.0), 1.0), min(max(t_hi, 0.0), 1.0)
        if not dead and t_hi > t_lo:
            x0, y0, x1, y1 = ax + t_lo * dx, ay + t_lo * dy, ax + t_hi * dx, ay + t_hi * dy
            total += x0 * y1 - y0 * x1
    return 0.5 * total


@numba.njit(cache=True)
def box_pair_iou(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> float:
    """Rotated IoU of two boxes (>=5,), scratch corners pa, pb (4, 2).

    The intersection's boundary is made of the parts of A's edges inside B and of
    B's edges inside A; its area is the boundary integral of x dy (Green). Corners
    are taken relative to A's centre for precision.
    """
    corners_into(a, a[0], a[1], pa)
    corners_into(b, a[0], a[1], pb)
    inter = max(_edges_inside(pa, pb, True) + _edges_inside(pb, pa, False), 0.0)
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / max(union, 1e-12) if union > 0 else 0.0


@numba.njit(cache=True)
def _iou_pairs_kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(a.shape[0])
    pa, pb = np.empty((4, 2)), np.empty((4, 2))
    for k in range(a.shape[0]):
        out[k] = box_pair_iou(a[k], b[k], pa, pb)
    return out


def _radius(boxes: np.ndarray) -> np.ndarray:
    return 0.5 * np.hypot(boxes[:, 2], boxes[:, 3])


def rotated_iou_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise rotated BEV IoU of aligned boxes a[k], b[k] (K, >=5) -> (K,)."""
    if len(a) == 0:
        return np.zeros(0)
    return _iou_pairs_kernel(np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64))


def candidate_pairs(
    a: np.ndarray, b: np.ndarray, group_a: np.ndarray | None = None, group_b: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), sorted by i then j, whose bounding circles touch (the only
    pairs with IoU > 0) and, if groups are given, whose groups agree."""
    return near_pairs(a, b, _radius(a), _radius(b), group_a, group_b)


def near_pairs(
    a: np.ndarray,
    b: np.ndarray,
    ra: np.ndarray,
    rb: np.ndarray,
    group_a: np.ndarray | None = None,
    group_b: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), sorted by i then j, of points a (N, >=2) and b (M, >=2) closer
    than ra[i] + rb[j] and, if groups are given, whose groups agree.

    Sort-and-sweep along x: each point of `a` only looks at the points of `b` (sorted
    by group, then x) within its reach, so the cost grows with the pairs found.
    """
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    reach = ra + rb.max()
    span = 4.0 * (np.abs(a[:, 0]).max() + np.abs(b[:, 0]).max() + reach.max() + 1.0)  # separates groups
    ga = np.zeros(n) if group_a is None else group_a * span
    gb = np.zeros(m) if group_b is None else group_b * span
    key_b = gb + b[:, 0]
    order = np.argsort(key_b, kind="stable")
    key_sorted = key_b[order]
    key_a = ga + a[:, 0]
    lo = np.searchsorted(key_sorted, key_a - reach, side="left")
    hi = np.searchsorted(key_sorted, key_a + reach, side="right")
    cnt = hi - lo
    ii = np.repeat(np.arange(n), cnt)
    pos = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)
    jj = order[pos]
    d2 = (a[ii, 0] - b[jj, 0]) ** 2 + (a[ii, 1] - b[jj, 1]) ** 2
    ok = d2 < (ra[ii] + rb[jj]) ** 2
    if group_a is not None:
        ok &= group_a[ii] == group_b[jj]
    ii, jj = ii[ok], jj[ok]
    srt = np.lexsort((jj, ii))
    return ii[srt], jj[srt]


def rotated_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotated BEV IoU matrix of boxes a (N, >=5) and b (M, >=5) -> (N, M)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.zeros((len(a), len(b)))
    if len(a) == 0 or len(b) == 0:
        return out
    ii, jj = candidate_pairs(a, b)
    out[ii, jj] = rotated_iou_pairs(a[ii], b[jj])
    return out


def rotated_iou_reference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Plain-loop Sutherland-Hodgman reference of :func:`rotated_iou`."""

    def clip(poly: list, e0: tuple, e1: tuple) -> list:
        def side(p: tuple) -> float:
            return (e1[0] - e0[0]) * (p[1] - e0[1]) - (e1[1] - e0[1]) * (p[0] - e0[0])

        out = []
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            sp, sq = side(p), side(q)
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        return out

    def area(poly: list) -> float:
        return 0.5 * abs(
            sum(
                poly[k][0] * poly[(k + 1) % len(poly)][1] - poly[(k + 1) % len(poly)][0] * poly[k][1]
                for k in range(len(poly))
            )
        )

    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    out = np.zeros((len(a), len(b)))
    for i, ba in enumerate(a):
        pa = [tuple(p) for p in box_corners(ba[None])[0]]
        for j, bb in enumerate(b):
            pb = [tuple(p) for p in box_corners(bb[None])[0]]
            poly = pa
            for k in range(4):
                if not poly:
                    break
                poly = clip(poly, pb[k], pb[(k + 1) % 4])
            inter = area(poly) if len(poly) >= 3 else 0.0
            union = ba[2] * ba[3] + bb[2] * bb[3] - inter
            out[i, j] = inter / union if union > 0 else 0.0
    return out
