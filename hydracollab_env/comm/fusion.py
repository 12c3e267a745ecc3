"""Fusion at the receiver: own features (+) received features, decode, merge late boxes.

Intermediate fusion works on feature entries (:class:`bev.Splats`): the receiver
takes its own entries plus, for each peer, the entries of the sensors behind the
delivered types in the delivered cells (a sensor requested through two types is
counted once).

- ``sum`` (default) adds them: evidence accumulates, so two weak views of one car
  make one confident detection (confidence is the noisy-OR of their scores) and
  its box is the evidence-weighted average of the views;
- ``max`` keeps, per cell, the contributor with the most evidence (F-Cooper's
  max-out fusion);
- ``"module:Class"``: a user's :class:`Fusion` subclass (its combine, decode or merge).

Decoding them (peaks + NMS) gives O_i, the receiver's output after its
intermediate collaboration (:func:`fuse_receivers`); the late boxes received in
stage 2 are merged into it with one more rotated NMS (:func:`merge_receivers`), and
an agent drops the boxes centred on its own vehicle (:func:`drop_own_vehicles`).
Everything is batched over receivers and peers.
"""

from __future__ import annotations

import numba
import numpy as np

from ..config import Config, ConfigError
from ..plugins import load
from ..sensing.bev import CellSums, E, cell_sums
from ..sensing.perception import FramePerception, decode, nms_by_group
from ..world.scene import Frame
from .geometry import CommGeometry


def fused_entries(
    perc: FramePerception, geo: CommGeometry, receivers: list, deliveries: list
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Splat entries each receiver fuses: (entry index, receiver position k, contributor: 0 own, 1 + p peer slot p).
    Peer j's entries are those of entry agent ``j + perc.sent_offset`` (the message it sent, see :mod:`link`).

    ``deliveries[k]`` is what ``receivers[k]`` got. Own entries of every receiver first, then
    per (receiver, slot) the slot agent's entries whose sensor's features arrive in their
    cell, each in entry order.
    """
    ds = list(deliveries)
    n_r = len(ds)
    trimmed_of = np.full(n_r, -1, dtype=np.int64)
    cut = [k for k, d in enumerate(ds) if d.trimmed is not None]
    n_p, h, w = ds[0].cells.shape
    trimmed, trimmed_of[cut] = stacked([ds[k].trimmed for k in cut], (n_p, ds[0].types.shape[1], h, w))
    order = np.argsort(perc.entry_agent, kind="stable")
    bounds = np.searchsorted(perc.entry_agent[order], np.arange(len(perc.grids) + perc.sent_offset + 1))
    gi = [perc.grids[i] for i in receivers]
    return _select_entries(
        order,
        bounds,
        perc.entry_sensor,
        perc.splats.row,
        perc.splats.col,
        np.array(receivers, dtype=np.int64),
        np.array([geo.slots[i] for i in receivers], dtype=np.int64).reshape(n_r, -1) + perc.sent_offset,
        np.array([g.iy0 for g in gi], dtype=np.int64),
        np.array([g.ix0 for g in gi], dtype=np.int64),
        np.stack([d.cells for d in ds]),
        np.stack([d.types for d in ds]),
        trimmed,
        trimmed_of,
        ds[0].member,
    )


def stacked(arrays: list, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    """N arrays of `shape` as one (M, *shape) array and each one's row in it: their common parent when
    every one is a row of the same C-contiguous parent (the counterfactual cut's masks: no copy of
    M x P x T x H x W cells), else ``np.stack`` (rows 0..N-1)."""
    if not arrays:
        return np.zeros((0,) + tuple(shape), dtype=bool), np.zeros(0, dtype=np.int64)
    parent = arrays[0].base
    if (
        isinstance(parent, np.ndarray)
        and parent.shape[1:] == tuple(shape)
        and parent.flags.c_contiguous
        and all(a.base is parent and a.shape == parent.shape[1:] and a.flags.c_contiguous for a in arrays)
    ):
        start, step = parent.__array_interface__["data"][0], parent.strides[0]
        offset = np.array([a.__array_interface__["data"][0] - start for a in arrays], dtype=np.int64)
        if ((offset % step) == 0).all():
            return parent, offset // step
    return np.stack(arrays), np.arange(len(arrays), dtype=np.int64)


def fused_entries_reference(
    perc: FramePerception, geo: CommGeometry, receivers: list, deliveries: list
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain-loop reference of :func:`fused_entries` on the dense delivered cells per type."""
    out: list = []
    for k, i in enumerate(receivers):
        out += [(m, k, 0) for m in range(len(perc.entry_agent)) if perc.entry_agent[m] == i]
    for k, i in enumerate(receivers):
        d, g = deliveries[k], perc.grids[i]
        inter = d.inter
        for p, j in enumerate(geo.slots[i]):
            for m in range(len(perc.entry_agent)):
                r, c = perc.splats.row[m] - g.iy0, perc.splats.col[m] - g.ix0
                if perc.entry_agent[m] != j + perc.sent_offset or not (0 <= r < g.height and 0 <= c < g.width):
                    continue
                if any(inter[p, t, r, c] and d.member[perc.entry_sensor[m], t] for t in range(inter.shape[1])):
                    out.append((m, k, 1 + p))
    e, k, w = (np.array(x, dtype=np.int64) for x in zip(*out)) if out else (np.zeros(0, dtype=np.int64),) * 3
    return e, k, w


@numba.njit(cache=True)
def _select_entries(
    order, bounds, sensor, row, col, receivers, slot_agent, iy0, ix0, cells, types, trimmed, trimmed_of, member
):
    """Kernel of :func:`fused_entries`. order/bounds: entries sorted by agent (stable) and
    each agent's range; cells (R, P, H, W), types (R, P, T): factorised deliveries;
    trimmed (R', P, T, H, W) for receivers with trimmed_of[k] >= 0; member (S, T)."""
    n_r, n_p, h, w = cells.shape
    n_t = types.shape[2]
    cap = n_r * order.shape[0]
    out_e = np.empty(cap, dtype=np.int64)
    out_k = np.empty(cap, dtype=np.int64)
    out_w = np.empty(cap, dtype=np.int64)
    n = 0
    for k in range(n_r):
        for q in range(bounds[receivers[k]], bounds[receivers[k] + 1]):
            out_e[n], out_k[n], out_w[n] = order[q], k, 0
            n += 1
    for k in range(n_r):
        tk = trimmed_of[k]
        for p in range(n_p):
            j = slot_agent[k, p]
            for q in range(bounds[j], bounds[j + 1]):
                m = order[q]
                r, c = row[m] - iy0[k], col[m] - ix0[k]
                if r < 0 or r >= h or c < 0 or c >= w or (tk < 0 and not cells[k, p, r, c]):
                    continue
                arrives = False
                for t in range(n_t):
                    if member[sensor[m], t] and (trimmed[tk, p, t, r, c] if tk >= 0 else types[k, p, t]):
                        arrives = True
                        break
                if arrives:
                    out_e[n], out_k[n], out_w[n] = m, k, 1 + p
                    n += 1
    return out_e[:n], out_k[:n], out_w[:n]


def _max_out(cs: CellSums, n_contrib: int) -> CellSums:
    """Per (receiver, cell), keep the contributor with the most evidence."""
    recv = cs.slot // n_contrib
    order = np.lexsort((-cs.values[:, E], cs.col, cs.row, recv))
    key = ((recv * cs.height + cs.row) * cs.width + cs.col)[order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    o = order[first]
    return CellSums(recv[o], cs.row[o], cs.col[o], cs.values[o], cs.n_slots // n_contrib, cs.height, cs.width)


class Fusion:
    """What a receiver's fusion is (``comm.fusion`` names one: ``"sum"``, ``"max"`` or a user's
    ``"module:Class"``): :meth:`fuse_receivers` turns each listed receiver's own and received feature
    entries into its boxes O_i; :meth:`merge_receivers` settles its boxes with the late boxes it got.

    The built-in evidence fusion runs in three steps a subclass may override one at a time:
    :meth:`combine` (the entries -> sparse cell sums), :meth:`decode` (cell sums -> boxes: the
    detector's head) and :meth:`merge_receivers`. Boxes are (K, 6) [x, y, length, width, yaw,
    score], world frame, falling score."""

    name = "sum"

    def fuse_receivers(
        self, perc: FramePerception, geo: CommGeometry, deliveries: list, config: Config, receivers: list
    ) -> list:
        """Per listed receiver (R x (K, 6); a receiver may be listed more than once, e.g. with
        counterfactual deliveries): its own + received entries decoded, batched over receivers; a
        receiver that got no features keeps its own boxes."""
        out = [perc.local_boxes[i] for i in receivers]
        got = [k for k, d in enumerate(deliveries) if d.sensors.any()]
        if not got:
            return out
        touched = [receivers[k] for k in got]
        grids = [perc.grids[i] for i in touched]
        idx, rec, who = fused_entries(perc, geo, touched, [deliveries[k] for k in got])
        cs = self.combine(perc, grids, idx, rec, who, len(geo.slots[0]) + 1)
        for k, boxes in zip(got, self.decode(cs, grids, config)):
            out[k] = boxes
        return out

    def combine(
        self, perc: FramePerception, grids: list, idx: np.ndarray, rec: np.ndarray, who: np.ndarray, n_contrib: int
    ) -> CellSums:
        """The fused cell sums of R receivers (`grids` R): entries ``perc.splats[idx]`` (M,) of
        receiver position `rec` (M,) from contributor `who` (M,: 0 own, 1 + p peer slot p, of
        `n_contrib`). The sum: every entry of a cell adds (evidence accumulates)."""
        return cell_sums(perc.splats, rec, grids, entries=idx)

    def decode(self, cs: CellSums, grids: list, config: Config) -> list:
        """Cell sums -> per receiver boxes: confidence peaks >= ``bev.det_threshold``, then rotated NMS
        at ``bev.nms_iou`` (:func:`perception.decode`, the detector every agent runs on its own maps)."""
        return decode(cs, grids, config.bev.det_threshold, config.bev.nms_iou)

    def merge_receivers(self, bases: list, deliveries: list, config: Config) -> list:
        """Per listed receiver k: its boxes ``bases[k]`` (K, 6) and the late boxes of ``deliveries[k]``,
        settled by one rotated NMS batched over receivers (R x (K', 6), falling score)."""
        out = list(bases)
        got = [k for k, d in enumerate(deliveries) if any(len(b) for b in d.late)]
        if got:
            parts = [np.concatenate([bases[k]] + list(deliveries[k].late)) for k in got]
            group = np.repeat(np.arange(len(parts)), [len(b) for b in parts])
            for k, boxes in zip(got, nms_by_group(np.concatenate(parts), group, len(parts), config.bev.nms_iou)):
                out[k] = boxes
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class MaxFusion(Fusion):
    """F-Cooper's max-out fusion: per (receiver, cell), the contributor with the most evidence."""

    name = "max"

    def combine(self, perc, grids, idx, rec, who, n_contrib) -> CellSums:
        cells = [g for g in grids for _ in range(n_contrib)]
        return _max_out(cell_sums(perc.splats, rec * n_contrib + who, cells, entries=idx), n_contrib)


BUILT_IN_FUSIONS = {"sum": Fusion(), "max": MaxFusion()}
_USER_FUSIONS: dict = {}  # "module:Class" -> its instance


def fusion_of(config: Config) -> Fusion:
    """The :class:`Fusion` ``comm.fusion`` names: a built-in, or a user's ``"module:Class"`` (a
    :class:`Fusion` subclass, imported once, from the current folder too); a :class:`ConfigError`
    naming ``comm.fusion`` otherwise."""
    name = config.comm.fusion
    if name in BUILT_IN_FUSIONS:
        return BUILT_IN_FUSIONS[name]
    if name not in _USER_FUSIONS:
        cls = load(name, f"config comm.fusion {name!r}", ConfigError)
        if not (isinstance(cls, type) and issubclass(cls, Fusion)):
            raise ConfigError(f"config comm.fusion {name!r}: expected a subclass of comm.fusion.Fusion, got {cls!r}")
        _USER_FUSIONS[name] = cls()
    return _USER_FUSIONS[name]


def fuse_receivers(perc: FramePerception, geo: CommGeometry, deliveries: list, config: Config, receivers: list) -> list:
    """Per listed receiver its fused boxes O_i (R x (K, 6)): :meth:`Fusion.fuse_receivers` of ``comm.fusion``."""
    return fusion_of(config).fuse_receivers(perc, geo, deliveries, config, receivers)


def drop_own_vehicles(boxes: list, frame: Frame, agents) -> list:
    """Each entry of `boxes` (K, 6) without the boxes centred on agents[k]'s own vehicle (RSUs keep all):
    one footprint test over all entries; :func:`drop_own_vehicles_reference` is its plain loop."""
    agents = np.asarray(list(agents), dtype=np.int64)
    n = np.array([len(b) for b in boxes], dtype=np.int64)
    if not n.sum():
        return list(boxes)
    owner = np.repeat(agents, n)
    own = frame.agent_vehicle[owner]
    every = np.concatenate([b for b in boxes if len(b)])
    fp = frame.boxes[np.maximum(own, 0)]  # (K, 5) footprint of each box's receiver (unused for RSUs)
    vehicles = np.unique(frame.agent_vehicle[agents][frame.agent_vehicle[agents] >= 0])
    cos, sin = np.zeros(len(frame.boxes)), np.zeros(len(frame.boxes))
    for v in vehicles:  # per vehicle, as the reference computes them (scalar cos / sin)
        cos[v], sin[v] = np.cos(frame.boxes[v, 4]), np.sin(frame.boxes[v, 4])
    c, s = cos[np.maximum(own, 0)], sin[np.maximum(own, 0)]
    dx, dy = every[:, 0] - fp[:, 0], every[:, 1] - fp[:, 1]
    along = dx * c + dy * s
    across = -dx * s + dy * c
    drop = (own >= 0) & (np.abs(along) <= fp[:, 2] / 2) & (np.abs(across) <= fp[:, 3] / 2)
    cuts = np.cumsum(np.concatenate([[0], n]))
    return [b[~drop[cuts[k] : cuts[k + 1]]] if len(b) else b for k, b in enumerate(boxes)]


def drop_own_vehicles_reference(boxes: list, frame: Frame, agents) -> list:
    """Plain-loop reference of :func:`drop_own_vehicles`: one footprint test per entry."""
    return [b[~on_own_vehicle(b, frame, a)] if frame.agent_vehicle[a] >= 0 else b for a, b in zip(agents, boxes)]


def merge_receivers(bases: list, deliveries: list, config: Config) -> list:
    """Per listed receiver its boxes merged with its late boxes: :meth:`Fusion.merge_receivers` of ``comm.fusion``."""
    return fusion_of(config).merge_receivers(bases, deliveries, config)


def on_own_vehicle(boxes: np.ndarray, frame: Frame, agent: int) -> np.ndarray:
    """(K,) bool: box centre (boxes (K, >=2), world frame) inside `agent`'s own vehicle footprint."""
    x, y, length, width, yaw = frame.boxes[frame.agent_vehicle[agent]]
    dx, dy = boxes[:, 0] - x, boxes[:, 1] - y
    along = dx * np.cos(yaw) + dy * np.sin(yaw)
    across = -dx * np.sin(yaw) + dy * np.cos(yaw)
    return (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
