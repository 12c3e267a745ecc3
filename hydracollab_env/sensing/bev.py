"""Bird's-eye-view grids and the feature encoder.

Every agent's grid is world-axis aligned and its origin snapped to one global
lattice of ``cell_m`` cells, so a peer's grid is an integer shift of the ego's and
warping between them is an exact slice copy. Array layout is ``(rows, cols) =
(H, W)``: row ``r`` spans world y in ``[(iy0 + r)·cell, (iy0 + r + 1)·cell)``,
column ``c`` world x in ``[(ix0 + c)·cell, ...)``.

A feature map has :data:`N_CHANNELS` channels per cell, accumulated from
detections splatted over the 3x3 cells around their centre with the normalised
Gaussian weight k of each cell:

``E``   evidence ``-ln(1 - score)·k``;
``G``   position weight ``k·w_pos``, then ``G·dx, G·dy`` with ``dx, dy`` the box
        centre relative to the cell centre;
``GZ``  size weight ``k·w_size``, then ``GZ·l, GZ·w``;
``GC, GS``  ``k·w_yaw·cos2θ, k·w_yaw·sin2θ``.

``w_pos, w_size, w_yaw`` are each detection's geometry weights (:func:`splat`): the
inverse variances of its sensor's noise model ("precision" fusion) or its evidence
times a per-sensor factor ("evidence" fusion; see ``bev.geometry``). Sums of
features are sums of evidence and weighted box averages, so fusing two views
accumulates confidence (``c = 1 - exp(-E)`` is the noisy-OR of the views' scores)
while the box follows the more precise view.
(The byte model still charges the configured ``D_l`` channels per cell.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..config import BevConfig

N_CHANNELS = 9
E, G, GX, GY, GZ, GL, GW, GC, GS = range(N_CHANNELS)
SPLAT_SIGMA_CELLS = 1.0


@dataclass(frozen=True)
class Grid:
    """One agent's BEV grid on the global lattice."""

    ix0: int  # lattice column of cell (0, 0)
    iy0: int  # lattice row of cell (0, 0)
    height: int  # H rows (y)
    width: int  # W columns (x)
    cell: float  # m

    @classmethod
    def around(cls, centre_xy: np.ndarray, bev: BevConfig) -> "Grid":
        ix0 = int(np.floor((centre_xy[0] - bev.x_range_m) / bev.cell_m + 0.5))
        iy0 = int(np.floor((centre_xy[1] - bev.y_range_m) / bev.cell_m + 0.5))
        return cls(ix0, iy0, bev.height, bev.width, bev.cell_m)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in world metres."""
        c = self.cell
        return (self.ix0 * c, (self.ix0 + self.width) * c, self.iy0 * c, (self.iy0 + self.height) * c)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 2) world points -> (rows, cols) int arrays (may lie outside the grid)."""
        cols = np.floor(xy[:, 0] / self.cell).astype(np.int64) - self.ix0
        rows = np.floor(xy[:, 1] / self.cell).astype(np.int64) - self.iy0
        return rows, cols

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x of each column (W,), world y of each row (H,)."""
        xs = (self.ix0 + np.arange(self.width) + 0.5) * self.cell
        ys = (self.iy0 + np.arange(self.height) + 0.5) * self.cell
        return xs, ys

    def overlap(self, other: "Grid") -> tuple[slice, slice, slice, slice] | None:
        """Slices (rows_self, cols_self, rows_other, cols_other) of the common cells, or None."""
        dr, dc = other.iy0 - self.iy0, other.ix0 - self.ix0
        r0, r1 = max(0, dr), min(self.height, dr + other.height)
        c0, c1 = max(0, dc), min(self.width, dc + other.width)
        if r0 >= r1 or c0 >= c1:
            return None
        return slice(r0, r1), slice(c0, c1), slice(r0 - dr, r1 - dr), slice(c0 - dc, c1 - dc)


def warp(src: np.ndarray, src_grid: Grid, dst_grid: Grid) -> np.ndarray:
    """Maps (..., H, W) on `src_grid` -> the same maps on `dst_grid` (zeros outside src).

    Plain reference of the sparse scatter in :func:`comm.geometry.comm_geometry`."""
    out = np.zeros(src.shape[:-2] + (dst_grid.height, dst_grid.width), dtype=src.dtype)
    ov = dst_grid.overlap(src_grid)
    if ov is not None:
        rd, cd, rs, cs = ov
        out[..., rd, cd] = src[..., rs, cs]
    return out


@dataclass(frozen=True)
class Splats:
    """Detections spread over the 3x3 lattice cells around their centres (9 entries each).

    A feature map is the per-cell sum of its entries (:func:`accumulate`), so any
    sum of features (local fusion of sensors, intermediate fusion of agents) is
    the sum over a union of entries, computed once with one ``bincount``.
    """

    row: np.ndarray  # (M,) int global lattice row (y)
    col: np.ndarray  # (M,) int global lattice column (x)
    source: np.ndarray  # (M,) int index of the detection the entry comes from
    values: np.ndarray  # (M, N_CHANNELS) float64 channel contributions

    def select(self, mask: np.ndarray, channels: int = N_CHANNELS) -> "Splats":
        """The entries picked by `mask` (bool or indices), with their first `channels` channels."""
        return Splats(self.row[mask], self.col[mask], self.source[mask], self.values[mask, :channels])

    @staticmethod
    def concat(parts: list) -> "Splats":
        """The entries of every part, in order (e.g. several scenes' or a frame's and a message's)."""
        return Splats(*(np.concatenate([getattr(sp, f) for sp in parts]) for f in ("row", "col", "source", "values")))


def splat(det: np.ndarray, cell: float, geometry_weight: np.ndarray) -> Splats:
    """Detections (K, 6) world frame, geometry weights (K, 3) [position, size, yaw] (or one
    weight (K,) for all three) -> their 9·K splat entries."""
    det = np.ascontiguousarray(det, dtype=np.float64)
    w = np.asarray(geometry_weight, dtype=np.float64)
    weight = np.ascontiguousarray(np.broadcast_to(w if w.ndim == 2 else w[..., None], (len(det), 3)))
    row, col, values = _splat_entries(det, float(cell), weight, SPLAT_SIGMA_CELLS)
    return Splats(row, col, np.repeat(np.arange(len(det)), 9), values)


@numba.njit(cache=True)
def _splat_entries(det, cell, weight, sigma_cells):
    """Kernel of :func:`splat`: rows, cols (9K,) and channel values (9K, N_CHANNELS); entry
    9k + 3(dr + 1) + (dc + 1) is detection k's cell offset (dr, dc)."""
    k_n = det.shape[0]
    row = np.empty(9 * k_n, dtype=np.int64)
    col = np.empty(9 * k_n, dtype=np.int64)
    values = np.empty((9 * k_n, 9))
    d2 = np.empty(9)
    s2 = (sigma_cells * cell) ** 2
    for k in range(k_n):
        x, y = det[k, 0], det[k, 1]
        r0, c0 = np.int64(np.floor(y / cell)), np.int64(np.floor(x / cell))
        for o in range(9):
            dx = x - (c0 + o % 3 - 1 + 0.5) * cell
            dy = y - (r0 + o // 3 - 1 + 0.5) * cell
            d2[o] = (dx**2 + dy**2) / s2
        d_min = d2.min()
        ev0 = -np.log1p(-det[k, 5])
        cos2, sin2 = np.cos(2.0 * det[k, 4]), np.sin(2.0 * det[k, 4])
        for o in range(9):
            m = 9 * k + o
            row[m], col[m] = r0 + o // 3 - 1, c0 + o % 3 - 1
            dx = x - (col[m] + 0.5) * cell
            dy = y - (row[m] + 0.5) * cell
            kern = np.exp(-0.5 * (d2[o] - d_min))
            g, gz, ga = kern * weight[k, 0], kern * weight[k, 1], kern * weight[k, 2]
            values[m, 0], values[m, 1] = ev0 * kern, g
            values[m, 2], values[m, 3] = g * dx, g * dy
            values[m, 4], values[m, 5], values[m, 6] = gz, gz * det[k, 2], gz * det[k, 3]
            values[m, 7], values[m, 8] = ga * cos2, ga * sin2
    return row, col, values


@dataclass(frozen=True)
class CellSums:
    """Sparse feature maps: the summed entries of every occupied cell."""

    slot: np.ndarray  # (U,) int map index
    row: np.ndarray  # (U,) int row within the map's grid
    col: np.ndarray  # (U,) int column within the map's grid
    values: np.ndarray  # (U, C) float64 summed channels
    n_slots: int
    height: int
    width: int


def cell_sums(
    sp: Splats, slot: np.ndarray, grids: list, channels: int = N_CHANNELS, entries: np.ndarray | None = None
) -> CellSums:
    """Sparse form of :func:`accumulate`: per occupied (map, cell), the sum of its entries. With
    `entries` (M,) indices into `sp`, the entries are ``sp.select(entries)`` (`slot` (M,) theirs),
    read in place (a fusion's entries are many: their channel values are never copied)."""
    h, w = grids[0].height, grids[0].width
    iy0 = np.array([g.iy0 for g in grids], dtype=np.int64)
    ix0 = np.array([g.ix0 for g in grids], dtype=np.int64)
    entries = np.arange(len(sp.row)) if entries is None else np.asarray(entries, dtype=np.int64)
    row, col = sp.row[entries], sp.col[entries]
    composite = np.sort(_cell_keys(row, col, np.asarray(slot, dtype=np.int64), iy0, ix0, h, w))
    u_slot, u_row, u_col, sums = _sum_sorted(composite, len(row), sp.values, entries, channels, h, w)
    return CellSums(u_slot, u_row, u_col, sums, len(grids), h, w)


@numba.njit(cache=True)
def _cell_keys(row, col, slot, iy0, ix0, h, w):
    """Composite keys ``cell key * M + m`` (cell key = (slot, row, col) flattened) of the
    M entries that fall inside their map's grid."""
    n = row.shape[0]
    out = np.empty(n, dtype=np.int64)
    k = 0
    for m in range(n):
        r, c = row[m] - iy0[slot[m]], col[m] - ix0[slot[m]]
        if 0 <= r < h and 0 <= c < w:
            out[k] = ((slot[m] * h + r) * w + c) * n + m
            k += 1
    return out[:k]


@numba.njit(cache=True)
def _sum_sorted(composite, n, values, entries, channels, h, w):
    """Per distinct cell of the sorted composite keys (see :func:`_cell_keys`; entry m is row
    ``entries[m]`` of `values`): its slot, row, col (U,) and the sum of its entries' first
    `channels` values (U, channels), added in entry order."""
    n_u, prev = 0, -1
    for k in range(composite.shape[0]):
        if composite[k] // n != prev:
            n_u += 1
            prev = composite[k] // n
    u_slot = np.empty(n_u, dtype=np.int64)
    u_row = np.empty(n_u, dtype=np.int64)
    u_col = np.empty(n_u, dtype=np.int64)
    sums = np.zeros((n_u, channels))
    u, prev = -1, -1
    for k in range(composite.shape[0]):
        key, m = composite[k] // n, composite[k] % n
        if key != prev:
            u += 1
            u_slot[u], u_row[u], u_col[u] = key // (h * w), (key // w) % h, key % w
            prev = key
        for ch in range(channels):
            sums[u, ch] += values[entries[m], ch]
    return u_slot, u_row, u_col, sums


def accumulate(sp: Splats, slot: np.ndarray, grids: list, channels: int = N_CHANNELS) -> np.ndarray:
    """Entries into dense feature maps: entry m adds to map `slot[m]` on `grids[slot[m]]`.

    Returns (S, channels, H, W) float64; entries outside their map's grid are dropped.
    All grids share shape and cell size.
    """
    cs = cell_sums(sp, slot, grids, channels)
    out = np.zeros((cs.n_slots, channels, cs.height, cs.width))
    out[cs.slot, :, cs.row, cs.col] = cs.values
    return out


def rasterise(det: np.ndarray, grid: Grid, geometry_weight: np.ndarray) -> np.ndarray:
    """Detections (K, 6) world frame, geometry weights (K, 3) -> feature map (N_CHANNELS, H, W) float64."""
    sp = splat(det, grid.cell, geometry_weight)
    return accumulate(sp, np.zeros(len(sp.row), dtype=np.int64), [grid])[0]


def rasterise_reference(det: np.ndarray, grid: Grid, geometry_weight: np.ndarray) -> np.ndarray:
    """Plain-loop reference of :func:`rasterise`."""
    out = np.zeros((N_CHANNELS, grid.height, grid.width))
    s2 = (SPLAT_SIGMA_CELLS * grid.cell) ** 2
    for (x, y, length, width, yaw, score), (w_pos, w_size, w_yaw) in zip(det, geometry_weight):
        col = int(np.floor(x / grid.cell)) - grid.ix0
        row = int(np.floor(y / grid.cell)) - grid.iy0
        cells = []
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                xc = (grid.ix0 + col + dc + 0.5) * grid.cell
                yc = (grid.iy0 + row + dr + 0.5) * grid.cell
                cells.append((row + dr, col + dc, x - xc, y - yc, ((x - xc) ** 2 + (y - yc) ** 2) / s2))
        dmin = min(cell[4] for cell in cells)
        for r, c, dx, dy, d2 in cells:
            if not (0 <= r < grid.height and 0 <= c < grid.width):
                continue
            kern = np.exp(-0.5 * (d2 - dmin))
            g, gz, ga = kern * w_pos, kern * w_size, kern * w_yaw
            ev = -np.log(1.0 - score) * kern
            out[:, r, c] += [
                ev,
                g,
                g * dx,
                g * dy,
                gz,
                gz * length,
                gz * width,
                ga * np.cos(2 * yaw),
                ga * np.sin(2 * yaw),
            ]
    return out


@numba.vectorize(["float64(float64)"], cache=True)
def confidence(evidence: float) -> float:
    """Evidence -> confidence 1 - exp(-E) in [0, 1) (a ufunc: elementwise on arrays, callable from kernels)."""
    return -np.expm1(-evidence)
