"""Messages j -> i and their bytes (the paper's formulas, section V), in two stages (IV-C).

For receiver i and the peer in slot p (agent j), given i's action:

- stage 1, intermediate (:func:`deliver_inter`): every requested type l that j
  carries, in the cells of i's grid marked 2 that also lie in j's grid:
  ``|I^inter| · D_l · 32/8`` bytes;
- stage 2, late (:func:`deliver_late`): the boxes of O_j, j's output after its own
  intermediate collaboration this frame ("agent i first produces its own
  perception outputs O_i through intermediate collaboration", IV-C), whose centres
  fall in cells of i's grid marked 1: ``|O_{j->i}| · D_b · 32/8`` bytes;
- cells outside j's grid, peers out of comm range and types j lacks carry and
  cost nothing; the ego never pays for itself.

With a budget B per receiver and frame, stage 1 keeps the requested (peer, type,
cell) items in falling sender-confidence order (j's confidence of that type there)
while the running total stays <= B, i.e. the lowest-confidence cells are trimmed
first; stage 2 then fills what is left of B with late boxes, highest score first.
The pre-round exchange of confidence maps is reported apart (``bytes_premap``: T_j
maps of the overlapping cells, float32).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba
import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception, type_members
from .geometry import CommGeometry, box_bytes, feature_bytes


@dataclass
class Delivery:
    """What one receiver gets in one frame (P peer slots, T types, S sensors, its H x W grid).

    Intermediate cells are kept factorised, ``cells`` (P, H, W) times ``types`` (P, T),
    unless a budget trimmed single (peer, type, cell) items, in which case the
    trimmed (P, T, H, W) mask is kept as is; the dense view ``inter`` is built on demand.
    """

    cells: np.ndarray  # (P, H, W) bool cells marked 2 inside the peer's grid
    types: np.ndarray  # (P, T) bool requested types the live peer carries
    member: np.ndarray  # (S, T) bool sensor s is part of type t
    sensors: np.ndarray  # (P, S) bool sensors whose features arrive from each slot (somewhere)
    late: list  # P x (K_p, 6) delivered late boxes, world frame
    bytes_inter: float  # delivered intermediate bytes
    bytes_late: float  # delivered late bytes
    bytes_requested: float  # what the action asked for, before the budget
    bytes_premap: float  # pre-round confidence-map exchange (reported apart)
    peer_bytes_inter: np.ndarray  # (P,) delivered intermediate bytes from each slot
    peer_bytes_late: np.ndarray  # (P,) delivered late bytes from each slot
    trimmed: np.ndarray | None = None  # (P, T, H, W) bool delivered cells per type after a budget cut
    bytes_lost: float = 0.0  # sent to this receiver (on the air) but lost on the way (``channel.loss``)

    @property
    def bytes(self) -> float:
        return self.bytes_inter + self.bytes_late

    @property
    def peer_bytes(self) -> np.ndarray:
        """(P,) delivered bytes from each slot, both stages (they sum to ``bytes``)."""
        return self.peer_bytes_inter + self.peer_bytes_late

    @property
    def inter(self) -> np.ndarray:
        """(P, T, H, W) bool delivered intermediate cells per type."""
        if self.trimmed is not None:
            return self.trimmed
        return self.cells[:, None] & self.types[..., None, None]

    def slot_inter(self, p: int) -> np.ndarray:
        """(T, H, W) bool delivered intermediate cells per type from slot p (``inter[p]``)."""
        if self.trimmed is not None:
            return self.trimmed[p]
        return self.cells[p][None] & self.types[p][:, None, None]


@dataclass(frozen=True)
class ItemTable:
    """N delivered items of one stage, one row each, receiver by receiver: what the channel's
    scheduler, packet loss and the counterfactual cut read, and :func:`cut_cells` / :func:`cut_boxes`
    turn back into deliveries. Stage 1: one feature type in one cell; stage 2: one late box."""

    stage: int  # 1 (intermediate features) or 2 (late boxes)
    k: np.ndarray  # (N,) int receiver position (non-decreasing)
    slot: np.ndarray  # (N,) int peer slot the item comes from
    receiver: np.ndarray  # (N,) int receiver agent
    sender: np.ndarray  # (N,) int sender agent
    t: np.ndarray  # (N,) int feature type (stage 2: -1, the late stream)
    r: np.ndarray  # (N,) int cell row in the receiver's grid (stage 2: -1)
    c: np.ndarray  # (N,) int cell column in the receiver's grid (stage 2: -1)
    b: np.ndarray  # (N,) int row of the box in ``late[slot]`` (stage 1: -1)
    wy: np.ndarray  # (N,) int world lattice row of the cell (stage 2: of the box centre)
    wx: np.ndarray  # (N,) int world lattice column
    boxes: np.ndarray  # (N, 6) the late boxes, world frame (stage 1: (N, 0))
    key: np.ndarray  # (N, C) the air item each is: equal rows are one transmission (multicast)
    cost: np.ndarray  # (N,) float64 bytes
    conf: np.ndarray | None  # (N,) float64 the sender's confidence (stage 1: its map at the cell, as the
    #   receiver sees it; None without dense peer maps), stage 2: the box's score

    def __len__(self) -> int:
        return len(self.k)

    def where(self, mask: np.ndarray) -> "ItemTable":
        """The items of `mask` (N,) bool or indices, in order."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return ItemTable(**{n: v if n == "stage" or v is None else v[mask] for n, v in fields.items()})


def _empty_table(stage: int) -> ItemTable:
    z = np.zeros(0, dtype=np.int64)
    key = np.zeros((0, 4), dtype=np.int64) if stage == 1 else np.zeros((0, 7))
    return ItemTable(
        stage, z, z, z, z, z, z, z, z, z, z, np.zeros((0, 6 if stage == 2 else 0)), key, np.zeros(0), np.zeros(0)
    )


def deliver_inter(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    config: Config,
    receivers: list | None = None,
) -> list:
    """Stage 1: the requested features each receiver gets (no late boxes yet). request (R, P, T)
    bool, regions (R, P, H, W) for the receivers listed (default: every agent, in order). With a
    budget, the lowest sender-confidence (peer, type, cell) items are trimmed until the bytes fit."""
    receivers = list(range(len(perc.grids))) if receivers is None else list(receivers)
    slots = np.array([geo.slots[i] for i in receivers])  # (R, P)
    live = geo.live[receivers]
    d_l = feature_bytes(config)
    member = type_members(config)  # (S, T)
    want = request & perc.type_available[slots] & live[..., None]  # (R, P, T)
    cells = (regions == 2) & geo.inside[receivers]  # (R, P, H, W)
    n_cells = np.count_nonzero(cells, axis=(2, 3))  # (R, P)
    n_inter = n_cells[..., None] * want  # (R, P, T)
    sensors = (want[:, :, None, :] & member[None, None]).any(axis=-1) & (n_cells > 0)[..., None]  # (R, P, S)
    peer_inter = (n_inter * d_l).sum(axis=2)  # (R, P)
    inter_bytes = peer_inter.sum(axis=1)
    budget = config.comm.budget_bytes
    n_p = len(geo.slots[0])
    no_late = [np.zeros((0, 6))] * n_p  # no late boxes yet: one empty array serves every slot
    no_late_bytes = np.zeros((len(receivers), n_p))
    out = []
    for k, i in enumerate(receivers):
        trimmed, bytes_inter, sensors_k, peer_k = None, float(inter_bytes[k]), sensors[k], peer_inter[k]
        if budget is not None and bytes_inter > budget:
            trimmed = _trim_cells(geo, i, cells[k][:, None] & want[k][..., None, None], d_l, budget)
            kept = trimmed.sum(axis=(2, 3))  # (P, T)
            peer_k = (kept * d_l).sum(axis=1)
            bytes_inter = float(peer_k.sum())
            sensors_k = ((kept > 0)[:, None, :] & member[None]).any(axis=-1)
        out.append(
            Delivery(
                cells=cells[k],
                types=want[k],
                member=member,
                sensors=sensors_k,
                late=list(no_late),
                bytes_inter=bytes_inter,
                bytes_late=0.0,
                bytes_requested=float(inter_bytes[k]),
                bytes_premap=float(geo.premap[i]),
                peer_bytes_inter=np.asarray(peer_k, dtype=np.float64),
                peer_bytes_late=no_late_bytes[k],
                trimmed=trimmed,
            )
        )
    return out


def deliver_late(
    deliveries: list,
    outputs: list,
    perc: FramePerception,
    geo: CommGeometry,
    regions: np.ndarray,
    config: Config,
    receivers: list | None = None,
) -> list:
    """Stage 2: each listed receiver's stage-1 delivery (``deliveries[k]`` of ``receivers[k]``, default
    every agent) plus the boxes of each peer's output ``outputs[j]`` (A x (K, 6): O_j, after j's own
    intermediate collaboration, world frame) centred in the receiver's cells marked 1 (regions
    (R, P, H, W)). With a budget, they get what stage 1 left, highest score first: the budget bounds
    what is sent, so stage 1's bytes lost on the way (``bytes_lost``) stay spent."""
    receivers = list(range(len(perc.grids))) if receivers is None else list(receivers)
    d_b = box_bytes(config)
    late, counts = _late_boxes(outputs, perc.grids, geo, receivers, regions)
    n_late = counts.sum(axis=1)  # (R,)
    budget = config.comm.budget_bytes
    out = []
    for k, d in enumerate(deliveries):
        late_k, n_kept, peer_late = late[k], n_late[k], counts[k] * d_b
        spent = d.bytes_inter + d.bytes_lost
        if budget is not None and spent + n_late[k] * d_b > budget:
            late_k = _trim_boxes(late_k, d_b, max(budget - spent, 0.0))
            n_kept = sum(len(b) for b in late_k)
            peer_late = np.array([len(b) * d_b for b in late_k], dtype=np.float64)
        out.append(
            Delivery(
                cells=d.cells,
                types=d.types,
                member=d.member,
                sensors=d.sensors,
                late=late_k,
                bytes_inter=d.bytes_inter,
                bytes_late=float(n_kept * d_b),
                bytes_requested=d.bytes_requested + n_late[k] * d_b,
                bytes_premap=d.bytes_premap,
                peer_bytes_inter=d.peer_bytes_inter,
                peer_bytes_late=peer_late,
                trimmed=d.trimmed,
                bytes_lost=d.bytes_lost,
            )
        )
    return out


def keep_cells(
    d: Delivery, mask: np.ndarray, d_l: np.ndarray, lost: float = 0.0, per_type: np.ndarray | None = None
) -> Delivery:
    """`d` with only the cells of `mask` (P, T, H, W) bool (a subset of ``d.inter``) delivered, its
    bytes recounted (d_l (T,) per cell; `per_type` (P, T): the mask's cells per slot and type when
    the caller counted them) and `lost` more bytes lost."""
    per_type = mask.sum(axis=(2, 3)) if per_type is None else per_type  # (P, T)
    return keep_cells_rows([d], [mask], d_l, per_type[None], np.array([lost]))[0]


def keep_cells_rows(ds: list, masks: list, d_l: np.ndarray, per_type: np.ndarray, lost: np.ndarray) -> list:
    """:func:`keep_cells` of N deliveries at once: `masks` N x (P, T, H, W), `per_type` (N, P, T) their
    cells per slot and type, `lost` (N,) bytes; the bytes and sensors counted in one pass."""
    if not ds:
        return []
    peer = (per_type * d_l).sum(axis=2)  # (N, P)
    member = np.stack([d.member for d in ds])  # (N, S, T)
    sensors = ((per_type > 0)[:, :, None, :] & member[:, None]).any(axis=-1)  # (N, P, S)
    total = peer.sum(axis=1)
    return [
        dataclasses.replace(
            d,
            trimmed=m,
            bytes_inter=float(total[n]),
            peer_bytes_inter=peer[n],
            sensors=sensors[n],
            bytes_lost=d.bytes_lost + float(lost[n]),
        )
        for n, (d, m) in enumerate(zip(ds, masks))
    ]


def keep_late(d: Delivery, late: list, d_b: float, lost: float = 0.0) -> Delivery:
    """`d` with the late boxes `late` (P x (K_p, 6), a subset of ``d.late``), its late bytes recounted
    (d_b per box) and `lost` more bytes lost."""
    return dataclasses.replace(
        d,
        late=late,
        bytes_late=float(sum(len(x) for x in late) * d_b),
        peer_bytes_late=np.array([len(x) * d_b for x in late], dtype=np.float64),
        bytes_lost=d.bytes_lost + lost,
    )


def cut_cells(
    deliveries: list, items: ItemTable, drop: np.ndarray, d_l: np.ndarray, lost: np.ndarray | None = None
) -> list:
    """Stage 1's deliveries without the items `drop` (N,) bool of their item table `items`
    (:func:`delivered_cells`), bytes recounted (d_l (T,) per cell); the items of `lost` (a subset
    of `drop`: sent but lost on the way) count in ``bytes_lost``."""
    out = list(deliveries)
    start = np.searchsorted(items.k, np.arange(len(deliveries) + 1))  # items come receiver by receiver
    for kk in np.unique(items.k[drop]):
        d = deliveries[kk]
        span = slice(start[kk], start[kk + 1])
        rows = np.arange(start[kk], start[kk + 1])[drop[span]]
        mask = d.inter.copy()
        mask[items.slot[rows], items.t[rows], items.r[rows], items.c[rows]] = False
        gone = 0.0 if lost is None else float(d_l[items.t[np.arange(start[kk], start[kk + 1])[lost[span]]]].sum())
        out[kk] = keep_cells(d, mask, d_l, lost=gone)
    return out


def cut_boxes(deliveries: list, items: ItemTable, drop: np.ndarray, d_b: float, lost: np.ndarray | None = None) -> list:
    """Stage 2's deliveries without the late boxes `drop` (N,) bool of their item table `items`
    (:func:`delivered_boxes`), bytes recounted (d_b per box); those of `lost` count in ``bytes_lost``."""
    out = list(deliveries)
    k, q = items.k, items.slot
    for kk in np.unique(k[drop]):
        d = deliveries[kk]
        late = [d.late[qq][~drop[(k == kk) & (q == qq)]] for qq in range(len(d.late))]
        gone = 0.0 if lost is None else float(((k == kk) & lost).sum() * d_b)
        out[kk] = keep_late(d, late, d_b, lost=gone)
    return out


def factorised_nonzero(cells: np.ndarray, types: np.ndarray) -> tuple:
    """``np.nonzero(cells[:, None] & types[..., None, None])`` without the dense (U, T, H, W) mask:
    cells (U, H, W) bool, types (U, T) bool -> (u, t, r, c) in the same (C) order."""
    u_c, r_all, c_all = np.nonzero(cells)
    n_c = np.bincount(u_c, minlength=len(cells))  # cells of each unit
    start_c = np.concatenate([[0], np.cumsum(n_c)[:-1]]).astype(np.int64)
    ui, ti = np.nonzero(types)  # (unit, type) pairs, in order
    size = n_c[ui]
    pair = np.repeat(np.arange(len(ui)), size)
    cell = start_c[ui][pair] + np.arange(len(pair)) - np.repeat(np.cumsum(size) - size, size)
    return ui[pair], ti[pair], r_all[cell], c_all[cell]


def delivered_cells(
    deliveries: list,
    perc: FramePerception,
    geo: CommGeometry,
    receivers: list,
    config: Config,
    only_slot: np.ndarray | None = None,
) -> ItemTable:
    """Every delivered intermediate item of stage 1's `deliveries` (``deliveries[k]`` of ``receivers[k]``)
    as an :class:`ItemTable`, each delivery's cells in (slot, type, row, col) order (`only_slot` (R,):
    only slot ``only_slot[k]`` of delivery k); an item's air key is (sender, type, world cell) and its
    confidence the sender's map there (with dense peer maps)."""
    if not deliveries:
        return _empty_table(1)
    sensors = np.stack([d.sensors for d in deliveries])  # (R, P, S)
    if only_slot is None:
        got = np.flatnonzero(sensors.any(axis=(1, 2)))
    else:
        got = np.flatnonzero(sensors[np.arange(len(deliveries)), np.asarray(only_slot, dtype=np.int64)].any(axis=-1))
    if not len(got):
        return _empty_table(1)
    n_p = deliveries[0].cells.shape[0]
    ds = [deliveries[k] for k in got]
    if only_slot is None:  # a unit per (delivery, slot), in C order: items come (k, p, t, r, c), no sort
        unit_k, unit_p = np.divmod(np.arange(len(ds) * n_p), n_p)
    else:  # a unit per delivery: its one slot
        unit_k, unit_p = np.arange(len(ds)), np.asarray(only_slot, dtype=np.int64)[got]
    if all(d.trimmed is None for d in ds):  # factorised cells x types: no dense mask
        u, t, r, c = factorised_nonzero(np.stack([ds[g].cells[s] for g, s in zip(unit_k, unit_p)]),
                                        np.stack([ds[g].types[s] for g, s in zip(unit_k, unit_p)]))  # fmt: skip
    else:
        u, t, r, c = np.nonzero(np.stack([ds[g].slot_inter(s) for g, s in zip(unit_k, unit_p)]))
    kk, p = unit_k[u], unit_p[u]
    k = np.asarray(got, dtype=np.int64)[kk]
    rec = np.array(receivers, dtype=np.int64)[k]
    slots = np.array([geo.slots[i] for i in receivers], dtype=np.int64)  # (R, P)
    iy0 = np.array([g.iy0 for g in perc.grids], dtype=np.int64)[rec]
    ix0 = np.array([g.ix0 for g in perc.grids], dtype=np.int64)[rec]
    sender, wy, wx = slots[k, p], iy0 + r, ix0 + c
    conf = None if geo.peer_conf is None else geo.peer_conf[rec, p, t, r, c].astype(np.float64)
    none = np.full(len(k), -1, dtype=np.int64)
    key = np.stack([sender, t, wy, wx], axis=1)
    cost = feature_bytes(config)[t]
    return ItemTable(1, k, p, rec, sender, t, r, c, none, wy, wx, np.zeros((len(k), 0)), key, cost, conf)


def delivered_boxes(
    deliveries: list, geo: CommGeometry, receivers: list, config: Config, only_slot: np.ndarray | None = None
) -> ItemTable:
    """Every delivered late box of stage 2's `deliveries` as an :class:`ItemTable`, by receiver, slot and
    row (`only_slot` (R,): only slot ``only_slot[k]`` of delivery k); an item's air key is (sender, box:
    one sender's box is the same row of its O_j for every receiver), its confidence the box's score,
    its lattice cell that of its centre."""
    rows = [
        (k, q, b)
        for k, d in enumerate(deliveries)
        for q, boxes in enumerate(d.late)
        if only_slot is None or q == only_slot[k]
        for b in range(len(boxes))
    ]
    if not rows:
        return _empty_table(2)
    k, q, b = (np.array(x, dtype=np.int64) for x in zip(*rows))
    rec = np.array(receivers, dtype=np.int64)[k]
    slots = np.array([geo.slots[i] for i in receivers], dtype=np.int64)
    boxes = np.stack([deliveries[kk].late[qq][bb] for kk, qq, bb in rows])
    sender = slots[k, q]
    cell = config.bev.cell_m
    wy = np.floor(boxes[:, 1] / cell).astype(np.int64)
    wx = np.floor(boxes[:, 0] / cell).astype(np.int64)
    none = np.full(len(k), -1, dtype=np.int64)
    key = np.concatenate([sender[:, None].astype(np.float64), boxes], axis=1)
    cost = np.full(len(k), box_bytes(config))
    return ItemTable(
        2, k, q, rec, sender, none, none, none, b, wy, wx, boxes, key, cost, boxes[:, 5].astype(np.float64)
    )


def _late_boxes(outputs: list, grids: list, geo: CommGeometry, receivers: list, regions: np.ndarray) -> tuple:
    """Per receiver, per slot: the slot agent's boxes of `outputs` centred in cells of the receiver's grid
    marked 1 (R x P x (K, 6)), and how many (R, P)."""
    n_p = len(geo.slots[0])
    boxes = np.concatenate(outputs)
    bounds = np.cumsum([0] + [len(b) for b in outputs]).astype(np.int64)
    cell = grids[0].cell
    idx, cuts = _late_select(
        np.floor(boxes[:, 1] / cell).astype(np.int64),
        np.floor(boxes[:, 0] / cell).astype(np.int64),
        bounds,
        np.array([geo.slots[i] for i in receivers], dtype=np.int64).reshape(len(receivers), -1),
        np.array([grids[i].iy0 for i in receivers], dtype=np.int64),
        np.array([grids[i].ix0 for i in receivers], dtype=np.int64),
        geo.live[receivers],
        np.ascontiguousarray(regions),
    )
    chosen = boxes[idx]
    lists = [[chosen[cuts[k, q] : cuts[k, q + 1]] for q in range(n_p)] for k in range(len(receivers))]
    return lists, np.diff(cuts, axis=1)


@numba.njit(cache=True)
def _late_select(row, col, bounds, slot_agent, iy0, ix0, live, regions):
    """Kernel of :func:`_late_boxes`: boxes (K,) of agent j at bounds[j]:bounds[j + 1], global
    lattice cell (row, col) -> box indices grouped by (receiver k, slot q) in box order, and
    cuts (R, P + 1): group (k, q) is idx[cuts[k, q]:cuts[k, q + 1]]."""
    n_r, n_p, h, w = regions.shape
    idx = np.empty(n_r * row.shape[0], dtype=np.int64)
    cuts = np.zeros((n_r, n_p + 1), dtype=np.int64)
    n = 0
    for k in range(n_r):
        cuts[k, 0] = n
        for q in range(n_p):
            j = slot_agent[k, q]
            if live[k, q]:
                for b in range(bounds[j], bounds[j + 1]):
                    r, c = row[b] - iy0[k], col[b] - ix0[k]
                    if 0 <= r < h and 0 <= c < w and regions[k, q, r, c] == 1:
                        idx[n] = b
                        n += 1
            cuts[k, q + 1] = n
    return idx[:n], cuts


def most_confident(conf: np.ndarray, cost: np.ndarray, budget: float) -> np.ndarray:
    """Keep mask (K,): the most confident items (conf (K,), bytes cost (K,)) whose running
    byte total, in falling confidence order, stays within `budget`."""
    order = np.argsort(-conf, kind="stable")
    fits = np.cumsum(cost[order]) <= budget + 1e-9
    kept = np.zeros(len(order), dtype=bool)
    kept[order[: len(order) if fits.all() else int(np.argmin(fits))]] = True
    return kept


def _trim_cells(geo: CommGeometry, i: int, inter: np.ndarray, d_l: np.ndarray, budget: float) -> np.ndarray:
    """Receiver i's requested cells inter (P, T, H, W) bool cut to the budget by sender confidence."""
    pp, tt, rr, cc = np.nonzero(inter)
    kept = most_confident(geo.peer_conf[i, pp, tt, rr, cc].astype(np.float64), d_l[tt], budget)
    out = np.zeros_like(inter)
    out[pp[kept], tt[kept], rr[kept], cc[kept]] = True
    return out


def _trim_boxes(late: list, d_b: float, budget: float) -> list:
    """Late boxes P x (K_p, 6) cut to the budget by score."""
    n = [len(b) for b in late]
    every = np.concatenate(late)
    kept = most_confident(every[:, 5], np.full(len(every), d_b), max(budget, 0.0))
    cuts = np.cumsum([0] + n)
    return [b[kept[cuts[p] : cuts[p + 1]]] for p, b in enumerate(late)]
