"""Who hears whom in one frame, and where their grids overlap: the comm geometry (world frame,
cells of each receiver's grid), and the pre-round exchange of confidence maps it allows.

Agent j is receiver i's peer in slot p (``peer_slots``: every other agent, in order; with
``comm.max_peers = K``, ``nearest_slots``: its K nearest agents within range, nearest first, an
empty slot holding the receiver itself); it is live when within ``comm.range_m`` (an empty slot
never is); the pre-round exchange sends each live peer's T_j maps over the cells
where the two grids overlap (``premap`` bytes, float32 each), and with ``comm.sensor_info`` each live
peer's sensor report (``sensing/self_report.py``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba
import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from ..sensing.self_report import report_bytes

BYTES_PER_FLOAT = 32 // 8


def feature_bytes(config: Config) -> np.ndarray:
    """(T,) bytes one cell of each feature type costs: D_l · 32/8."""
    return np.array([config.comm.feature_channels[t] for t in config.feature_types], dtype=np.float64) * BYTES_PER_FLOAT


def box_bytes(config: Config) -> float:
    """Bytes one late box costs: D_b · 32/8 (x, y, z, l, w, h, yaw, score by default)."""
    return float(config.comm.box_dim * BYTES_PER_FLOAT)


def peer_slots(n_agents: int) -> list[list[int]]:
    """slots[i][p] = agent index of receiver i's peer slot p (all others, in order)."""
    return [[j for j in range(n_agents) if j != i] for i in range(n_agents)]


def nearest_slots(pose: np.ndarray, range_m: float, k: int) -> np.ndarray:
    """(A, K) int: receiver i's K nearest other agents within `range_m` of its pose (A, >= 2) (world
    frame, m), nearest first (ties: lower index first); a slot with no such agent holds i (empty)."""
    n_a = len(pose)
    d = np.hypot(pose[:, None, 0] - pose[None, :, 0], pose[:, None, 1] - pose[None, :, 1])
    d[np.arange(n_a), np.arange(n_a)] = np.inf
    order = np.argsort(d, axis=1, kind="stable")[:, :k]  # (A, min(K, A))
    near = np.take_along_axis(d, order, axis=1) <= range_m
    slots = np.repeat(np.arange(n_a)[:, None], k, axis=1)
    slots[:, : order.shape[1]] = np.where(near, order, np.arange(n_a)[:, None])
    return slots


def nearest_slots_reference(pose: np.ndarray, range_m: float, k: int) -> np.ndarray:
    """Plain-loop reference of :func:`nearest_slots`."""
    n_a = len(pose)
    out = np.zeros((n_a, k), dtype=np.int64)
    for i in range(n_a):
        dist = [(float(np.hypot(*(pose[j, :2] - pose[i, :2]))), j) for j in range(n_a) if j != i]
        near = sorted(x for x in dist if x[0] <= range_m)[:k]
        out[i] = [j for _, j in near] + [i] * (k - len(near))
    return out


def slot_agents(config: Config, pose: np.ndarray) -> list[list[int]]:
    """slots[i][p] for `config` and the frame's agent poses (A, >= 2): :func:`peer_slots`, or
    :func:`nearest_slots` with ``comm.max_peers``."""
    k = config.comm.max_peers
    if k is None:
        return peer_slots(len(pose))
    return nearest_slots(np.asarray(pose, dtype=np.float64), float(config.comm.range_m), int(k)).tolist()


@dataclass
class CommGeometry:
    """How the agents' grids and ranges relate in one frame (A agents, P slots each)."""

    slots: list  # slots[i][p] = agent index of receiver i's slot p
    live: np.ndarray  # (A, P) bool: peer within comm range
    inside: np.ndarray  # (A, P, H, W) bool: cell of i's grid lies in the slot's grid (live slots only)
    premap: np.ndarray  # (A,) bytes of the pre-round confidence-map exchange
    window: np.ndarray  # (A, P, 4) int [r0, r1, c0, c1]: the slot's grid within i's grid, cells (empty if not live)
    shift: np.ndarray  # (A, P, 2) int: slot grid origin minus i's grid origin, cells (rows, cols)
    own_maps: np.ndarray  # (A, T, H, W) float32 each agent's confidence maps in its own grid (shared, read only)
    peer_conf: np.ndarray | None = None  # dense (A, P, T, H, W) float32 maps (0 if not live); see with_maps

    def dense_peer_maps(self, out: np.ndarray | None = None) -> np.ndarray:
        """A fresh dense copy of the peers' maps in each receiver's grid: cell (r, c) of
        i's grid is cell (r - dr, c - dc) of the slot's grid (lossless: one lattice).
        `out`: an (A, P, T, H, W) float32 buffer to fill instead (it is zeroed first)."""
        n_a, n_t, h, w = self.own_maps.shape
        if out is None:
            out = np.empty((n_a, len(self.slots[0]), n_t, h, w), dtype=np.float32)
        slot_agent = np.array(self.slots, dtype=np.int64).reshape(n_a, -1)
        _dense_maps(
            np.ascontiguousarray(self.own_maps, dtype=np.float32), self.live, self.window, self.shift, slot_agent, out
        )
        return out

    def dense_peer_maps_reference(self) -> np.ndarray:
        """Plain-loop reference of :meth:`dense_peer_maps`: a slice copy per live slot."""
        n_a, n_t, h, w = self.own_maps.shape
        out = np.zeros((n_a, len(self.slots[0]), n_t, h, w), dtype=np.float32)
        for i, p in zip(*np.nonzero(self.live)):
            r0, r1, c0, c1 = self.window[i, p]
            dr, dc = self.shift[i, p]
            out[i, p, :, r0:r1, c0:c1] = self.own_maps[self.slots[i][p], :, r0 - dr : r1 - dr, c0 - dc : c1 - dc]
        return out

    def with_maps(self, out: np.ndarray | None = None) -> "CommGeometry":
        """This geometry with fresh dense peer maps (what observations hand out)."""
        return dataclasses.replace(self, peer_conf=self.dense_peer_maps(out))


def comm_geometry(perc: FramePerception, config: Config, maps: bool = True) -> CommGeometry:
    """The frame's grid and range relations; with `maps`, the dense peer maps too (see with_maps)."""
    grids = perc.grids
    h, w = grids[0].height, grids[0].width
    slots = slot_agents(config, perc.frame.agent_pose)
    slot_arr = np.array(slots, dtype=np.int64).reshape(len(grids), -1)  # (A, P)
    origin = np.array([[g.iy0, g.ix0] for g in grids], dtype=np.int64)
    live, inside, window, shift = _slot_windows(
        perc.frame.agent_pose, origin, slot_arr, float(config.comm.range_m), h, w
    )
    n_cells = (window[..., 1] - window[..., 0]) * (window[..., 3] - window[..., 2])
    premap = (n_cells * perc.type_available[slot_arr].sum(axis=-1) * BYTES_PER_FLOAT).sum(axis=1).astype(np.float64)
    premap = premap + live.sum(axis=1) * report_bytes(config)  # each live peer's sensor report, if sent
    geo = CommGeometry(slots, live, inside, premap, window, shift, perc.type_confidence)
    return geo.with_maps() if maps else geo


@numba.njit(cache=True)
def _slot_windows(pose, origin, slot_agent, range_m, h, w):
    """Kernel of :func:`comm_geometry`: live (A, P), inside (A, P, H, W), window (A, P, 4) and
    shift (A, P, 2) from agent poses (A, >=2), grid origins (A, 2) [iy0, ix0] in cells."""
    n_a, n_p = slot_agent.shape
    live = np.zeros((n_a, n_p), dtype=np.bool_)
    inside = np.zeros((n_a, n_p, h, w), dtype=np.bool_)
    window = np.zeros((n_a, n_p, 4), dtype=np.int64)
    shift = np.zeros((n_a, n_p, 2), dtype=np.int64)
    for i in range(n_a):
        for p in range(n_p):
            j = slot_agent[i, p]
            dr, dc = origin[j, 0] - origin[i, 0], origin[j, 1] - origin[i, 1]  # slot grid offset in cells
            shift[i, p, 0], shift[i, p, 1] = dr, dc
            live[i, p] = j != i and np.hypot(pose[i, 0] - pose[j, 0], pose[i, 1] - pose[j, 1]) <= range_m
            if not live[i, p]:
                continue
            r0, r1 = min(max(dr, 0), h), min(max(dr + h, 0), h)
            c0, c1 = min(max(dc, 0), w), min(max(dc + w, 0), w)
            window[i, p, 0], window[i, p, 1], window[i, p, 2], window[i, p, 3] = r0, r1, c0, c1
            inside[i, p, r0:r1, c0:c1] = True
    return live, inside, window, shift


@numba.njit(cache=True)
def _dense_maps(own, live, window, shift, slot_agent, out):
    """Kernel of :meth:`CommGeometry.dense_peer_maps`: every cell of `out` (A, P, T, H, W) written once,
    the slot agent's map where its grid overlaps (live slots), else zero."""
    n_a, n_p, n_t, h, w = out.shape
    for i in range(n_a):
        for p in range(n_p):
            r0, r1, c0, c1 = window[i, p, 0], window[i, p, 1], window[i, p, 2], window[i, p, 3]
            if not live[i, p]:
                r0, r1 = 0, 0
            dr, dc = shift[i, p, 0], shift[i, p, 1]
            j = slot_agent[i, p]
            for t in range(n_t):
                for r in range(h):
                    if r < r0 or r >= r1:
                        out[i, p, t, r, :] = 0.0
                        continue
                    for c in range(w):
                        out[i, p, t, r, c] = own[j, t, r - dr, c - dc] if c0 <= c < c1 else 0.0
