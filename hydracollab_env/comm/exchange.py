"""The two-stage exchange of one frame (paper IV-C), in the one order every env and every
counterfactual uses (:func:`two_stages`):

1. stage 1: every receiver's requested features arrive (:func:`delivery.deliver_inter`,
   budget-trimmed), then the stage's cut;
2. every receiver fuses its own and received features: O_i (:func:`fusion.fuse_receivers`);
3. stage 2: each receiver gets the boxes of its peers' O_j in its late cells, within what
   stage 1 left of its budget (:func:`delivery.deliver_late`), then the stage's cut;
4. each receiver merges them into its O_i (:func:`fusion.merge_receivers`) and drops the boxes
   of its own vehicle (:func:`fusion.drop_own_vehicles`).

A stage's cut works on its item table (:class:`delivery.ItemTable`) and turns it into the stage's
deliveries once (:func:`delivery.cut_cells` / :func:`delivery.cut_boxes`). The frame's cut
(:class:`FrameCut`): on a shared channel (``channel.mode = "shared"``) the channel's scheduler
keeps some items (:func:`channel.on_channel`: multicast, capacity, scheduler, per scene of
``scene_size`` agents), then packet loss drops some of the kept ones (:func:`link.lost_items`).
A link also replaces what the peers send by the arriving messages (latency, pose error).

The reward credit's counterfactuals are extra rows of the same exchange (:class:`Rows`: a receiver
with another request, the others as the frame had them): they run through :func:`two_stages` too,
after the frame, against its peer outputs O_j, each cut beside the frame's other requests on a
shared channel (:class:`BesideCut`, :mod:`channel_beside`) and otherwise only by its budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from .channel import on_channel
from .channel_beside import cut_beside, ranked_rows
from .delivery import (
    ItemTable,
    cut_boxes,
    cut_cells,
    deliver_inter,
    deliver_late,
    delivered_boxes,
    delivered_cells,
    keep_cells_rows,
    keep_late,
)
from .fusion import drop_own_vehicles, fuse_receivers, merge_receivers
from .geometry import CommGeometry, box_bytes, feature_bytes
from .link import Link, lost_items, sent_boxes, with_message


@dataclass(frozen=True)
class Round:
    """The inputs of one frame's exchange that no action changes (A agents, possibly B scenes)."""

    perc: FramePerception  # the receivers' own perception (their fusion and own boxes)
    sent: FramePerception  # what the peers send from: `perc`, or the link's arriving messages
    geo: CommGeometry  # who hears whom, grid overlaps
    config: Config
    receivers: list  # agent indices whose requests the round serves, in order
    scene_size: int  # agents per scene (a shared channel and the link are per scene)
    link: Link | None = None  # loss, latency and pose error of the frame (None: exact delivery)


def make_round(
    perc: FramePerception,
    geo: CommGeometry,
    config: Config,
    receivers: list | None = None,
    scene_size: int | None = None,
    link: Link | None = None,
) -> Round:
    """The round of `perc`'s frame (default receivers: every agent, in order; one scene)."""
    n_a = len(perc.grids)
    receivers = list(range(n_a)) if receivers is None else list(receivers)
    sent = perc if link is None or link.message is None else with_message(perc, link.message)
    return Round(perc, sent, geo, config, receivers, scene_size or n_a, link)


@dataclass(frozen=True)
class Rows:
    """N counterfactual rows of one frame's exchange: receiver ``receiver[n]`` with the request and
    regions of row n, every other receiver as the frame had it (a receiver may have many rows)."""

    receiver: np.ndarray  # (N,) int agent index
    request: np.ndarray  # (N, P, T) bool
    regions: np.ndarray  # (N, P, H, W) int in {0, 1, 2}
    beside: bool = True  # on a shared channel, cut beside the frame's other requests (False: no channel)
    slot: np.ndarray | None = None  # (N,) the one slot where row n differs from the frame's request (None: unknown)


@dataclass(frozen=True)
class RowOutcomes:
    """What each of N counterfactual rows' receivers gets and detects."""

    fused: list  # N x (K, 6) final detections, world frame
    deliveries: list  # N x Delivery, both stages after the cut


@dataclass(frozen=True)
class Exchange:
    """The outcome of one frame's exchange for the receivers listed (R of the A agents)."""

    deliveries: list  # R x Delivery: both stages, bytes by the paper's formulas
    outputs: list  # A x (K, 6) O_j after stage 1 (world frame, falling score)
    late_sent: list  # A x (K, 6) the boxes each sender's late stage sent from (O_j, or its message's)
    fused: list  # A x (K, 6) final detections (O_i merged with its late boxes)
    air_bytes: np.ndarray | None = None  # (A,) bytes each agent put on the air as a sender (shared channel)
    channel_load: np.ndarray | None = None  # (n_scenes,) the frame's air bytes / capacity (shared channel)
    requested: tuple | None = None  # (stage 1, stage 2) ItemTables before the channel's cut (shared channel)
    rows: RowOutcomes | None = None  # the counterfactual rows' outcomes, when asked for


class NoCut:
    """No cut beyond each receiver's budget: exact delivery."""

    def features(self, deliveries: list, receivers: list) -> list:
        """Stage 1's `deliveries` (of `receivers`) after the cut."""
        return deliveries

    def boxes(self, deliveries: list, receivers: list) -> list:
        """Stage 2's `deliveries` after the cut."""
        return deliveries


class TableCut(NoCut):
    """A cut that drops items of each stage's item table (:meth:`drop`), then rebuilds the deliveries once."""

    def __init__(self, rnd: Round):
        self.rnd = rnd

    def drop(self, items: ItemTable) -> tuple:
        """(drop (N,), lost (N,) or None) of a stage's item table."""
        raise NotImplementedError

    def features(self, deliveries: list, receivers: list) -> list:
        rnd = self.rnd
        items = delivered_cells(deliveries, rnd.sent, rnd.geo, receivers, rnd.config)
        drop, lost = self.drop(items)
        return cut_cells(deliveries, items, drop, feature_bytes(rnd.config), lost) if drop.any() else deliveries

    def boxes(self, deliveries: list, receivers: list) -> list:
        items = delivered_boxes(deliveries, self.rnd.geo, receivers, self.rnd.config)
        drop, lost = self.drop(items)
        return cut_boxes(deliveries, items, drop, box_bytes(self.rnd.config), lost) if drop.any() else deliveries


class FrameCut(TableCut):
    """The frame's cut: the shared channel's scheduler (its air bytes and load kept here), then packet loss."""

    def __init__(self, rnd: Round):
        super().__init__(rnd)
        self.shared = rnd.config.channel.mode == "shared"
        self.lossy = rnd.link is not None and rnd.config.channel.loss > 0
        self.requested: list = [None, None]
        self.air = self.left = None
        self.air_bytes = self.load = None

    def drop(self, items: ItemTable) -> tuple:
        rnd, config = self.rnd, self.rnd.config
        self.requested[items.stage - 1] = items
        drop, lost = np.zeros(len(items), dtype=bool), None
        if self.shared:
            kept, air, self.left = on_channel(items, config, len(rnd.perc.grids), rnd.scene_size, self.left)
            drop |= ~kept
            self.air = air if items.stage == 1 else self.air + air
        if self.lossy:
            lost = lost_items(items, rnd.perc, config, rnd.link, rnd.scene_size) & ~drop
            drop |= lost
        if self.shared and items.stage == 2:
            cap = config.channel.capacity_bytes
            self.air_bytes, self.load = self.air, (cap - self.left) / cap
        return drop, lost


class BesideCut(TableCut):
    """Counterfactual rows on the shared channel, each beside the frame's other requests (`frame`: its
    exchange); stage 2 gets what each row's stage 1 left. Rows that differ from the frame in one known
    slot (``Rows.slot``; no budget, the confidence scheduler with multicast) take the ranked walk
    (:func:`channel_beside.ranked_rows`) over the frame's item tables and their own slot's items only;
    the others, and the walk's reference, cut their whole item tables (:func:`channel_beside.cut_beside`)."""

    def __init__(self, rnd: Round, frame: Exchange, rows: Rows):
        super().__init__(rnd)
        self.frame, self.rows = frame, rows
        self.receivers = np.asarray(rows.receiver, dtype=np.int64)
        self.left = np.full(len(rows.receiver), rnd.config.channel.capacity_bytes)
        ch = rnd.config.channel
        self.walk = (
            rows.slot is not None
            and set(self.receivers.tolist()) <= set(rnd.receivers)  # their other slots ask what the frame's did
            and rnd.config.comm.budget_bytes is None
            and ch.scheduler == "confidence"
            and ch.multicast
        )

    def drop(self, items: ItemTable) -> tuple:
        base = self.frame.requested[items.stage - 1]
        kept, self.left = cut_beside(items, base, self.receivers, self.rnd.scene_size, self.left, self.rnd.config)
        return ~kept, None

    def features(self, deliveries: list, receivers: list) -> list:
        if not self.walk:
            return super().features(deliveries, receivers)
        rnd, slot = self.rnd, self.rows.slot
        opt = delivered_cells(deliveries, rnd.sent, rnd.geo, receivers, rnd.config, only_slot=slot)
        base = self.frame.requested[0]
        last, b_rank, o_rank = self._walk(opt, base)
        mask = np.zeros((len(deliveries),) + deliveries[0].cells.shape[:1] + (len(rnd.config.feature_types),)
                        + deliveries[0].cells.shape[1:], dtype=bool)  # fmt: skip
        n, mine, asked = self._kept_base(base, b_rank, last)
        mask[n, base.slot[mine], base.t[mine], base.r[mine], base.c[mine]] = True
        ok = o_rank <= last[opt.k]
        mask[opt.k[ok], opt.slot[ok], opt.t[ok], opt.r[ok], opt.c[ok]] = True
        n_rows, (n_p, n_t) = len(deliveries), mask.shape[1:3]
        kept = np.bincount(n, minlength=n_rows) + np.bincount(opt.k[ok], minlength=n_rows)
        asked = asked + np.bincount(opt.k, minlength=n_rows)  # the row's items: its other slots' and its own
        cell = np.concatenate(
            [(n * n_p + base.slot[mine]) * n_t + base.t[mine], ((opt.k * n_p + opt.slot) * n_t + opt.t)[ok]]
        )
        per_type = np.bincount(cell, minlength=n_rows * n_p * n_t).reshape(n_rows, n_p, n_t)  # kept cells
        d_l = feature_bytes(rnd.config)
        out = list(deliveries)
        cut = np.nonzero(kept < asked)[0]
        for k, d in zip(cut, keep_cells_rows([deliveries[k] for k in cut], [mask[k] for k in cut], d_l, per_type[cut],
                                              np.zeros(len(cut)))):  # fmt: skip
            out[k] = d
        return out

    def boxes(self, deliveries: list, receivers: list) -> list:
        if not self.walk:
            return super().boxes(deliveries, receivers)
        rnd, slot = self.rnd, self.rows.slot
        opt = delivered_boxes(deliveries, rnd.geo, receivers, rnd.config, only_slot=slot)
        base = self.frame.requested[1]
        last, b_rank, o_rank = self._walk(opt, base)
        n, mine, asked = self._kept_base(base, b_rank, last)
        n_p = len(deliveries[0].late)
        counts = np.array([[len(b) for b in d.late] for d in deliveries], dtype=np.int64).reshape(-1)  # (R P,)
        start = np.concatenate([[0], np.cumsum(counts)])  # flat box index of (row, slot)'s first box
        keep = np.zeros(start[-1], dtype=bool)
        keep[start[n * n_p + base.slot[mine]] + base.b[mine]] = True
        ok = o_rank <= last[opt.k]
        keep[start[opt.k * n_p + opt.slot] + opt.b] = ok
        kept = np.bincount(n, minlength=len(deliveries)) + np.bincount(opt.k[ok], minlength=len(deliveries))
        asked = asked + np.bincount(opt.k, minlength=len(deliveries))
        d_b = box_bytes(rnd.config)
        out = list(deliveries)
        for k in np.nonzero(kept < asked)[0]:
            d = deliveries[k]
            late = [b[keep[start[k * n_p + q] : start[k * n_p + q + 1]]] for q, b in enumerate(d.late)]
            out[k] = keep_late(d, late, d_b)
        return out

    def _walk(self, opt: ItemTable, base: ItemTable) -> tuple:
        """The rows' last kept ranks (updating what each has left), and the base and opt items' ranks."""
        senders = np.array([self.rnd.geo.slots[i][p] for i, p in zip(self.receivers, self.rows.slot)], dtype=np.int64)
        last, self.left, b_rank, o_rank = ranked_rows(
            opt, base, self.receivers, senders, self.rnd.scene_size, self.left
        )
        return last, b_rank, o_rank

    def _kept_base(self, base: ItemTable, b_rank: np.ndarray, last: np.ndarray) -> tuple:
        """(row n, base item index) of every frame item a row keeps (its receiver's, from another slot
        than the row's, ranked within the row's prefix), and how many such items each row asks (R,)."""
        by_rec = np.argsort(base.receiver, kind="stable")
        bounds = np.searchsorted(base.receiver[by_rec], np.arange(len(self.rnd.perc.grids) + 1))
        rec, slot = np.asarray(self.receivers, dtype=np.int64), np.asarray(self.rows.slot, dtype=np.int64)
        return _kept_items(by_rec, bounds, base.slot.astype(np.int64), b_rank, rec, slot, last)


def two_stages(
    rnd: Round, receivers: list, request: np.ndarray, regions: np.ndarray, cut: NoCut, late_from
) -> tuple[list, list, list, list]:
    """The exchange's one order for the listed receivers (request (R, P, T), regions (R, P, H, W)):
    stage 1 and its cut, each receiver's fusion O_i, stage 2 from the senders' boxes
    ``late_from(O)`` (A x (K, 6); `O` the R receivers' outputs), its cut, the merge, the own vehicle
    dropped -> (stage-1 outputs O (R), boxes sent from (A), deliveries (R), final detections (R))."""
    sent, geo, config = rnd.sent, rnd.geo, rnd.config
    stage1 = cut.features(deliver_inter(sent, geo, request, regions, config, receivers), receivers)
    received = fuse_receivers(sent, geo, stage1, config, receivers)
    late_sent = late_from(received)
    stage2 = cut.boxes(deliver_late(stage1, late_sent, sent, geo, regions, config, receivers), receivers)
    fused = drop_own_vehicles(merge_receivers(received, stage2, config), rnd.perc.frame, receivers)
    return received, late_sent, stage2, fused


def exchange(rnd: Round, request: np.ndarray, regions: np.ndarray, rows: Rows | None = None) -> Exchange:
    """The frame's exchange: request (R, P, T) bool and regions (R, P, H, W) in {0, 1, 2} for the
    round's receivers; agents not listed request nothing. With `rows`, each counterfactual row's
    outcome too (``Exchange.rows``), through the same order against the frame's outputs O_j."""
    perc, sent, receivers = rnd.perc, rnd.sent, rnd.receivers
    n_a = len(perc.grids)
    message = None if rnd.link is None else rnd.link.message
    outputs = [sent.local_boxes[j] for j in range(n_a)]  # O_j: own detections unless the agent receives

    def late_from(received: list) -> list:
        for i, boxes in zip(receivers, received):
            outputs[i] = boxes
        return outputs if message is None else sent_boxes(message, outputs)

    cut = FrameCut(rnd)
    frame_cut = cut if cut.shared or cut.lossy else NoCut()  # exact delivery builds no item tables
    _, late_sent, deliveries, fused_rows = two_stages(rnd, receivers, request, regions, frame_cut, late_from)
    fused = [None] * n_a  # the receivers' final detections; the agents not listed keep their O_j
    others = sorted(set(range(n_a)) - set(receivers))
    for j, boxes in zip(others, drop_own_vehicles([outputs[j] for j in others], perc.frame, others)):
        fused[j] = boxes
    for i, boxes in zip(receivers, fused_rows):
        fused[i] = boxes
    x = Exchange(
        deliveries,
        outputs,
        late_sent,
        fused,
        cut.air_bytes,
        cut.load,
        tuple(cut.requested) if cut.shared else None,
    )
    if rows is None or not len(rows.receiver):
        return x if rows is None else _with_rows(x, RowOutcomes([], []))
    rec = list(np.asarray(rows.receiver, dtype=np.int64))
    row_cut = BesideCut(rnd, x, rows) if cut.shared and rows.beside else NoCut()
    _, _, row_deliveries, row_fused = two_stages(rnd, rec, rows.request, rows.regions, row_cut, lambda _: late_sent)
    return _with_rows(x, RowOutcomes(row_fused, row_deliveries))


def _with_rows(x: Exchange, rows: RowOutcomes) -> Exchange:
    return Exchange(x.deliveries, x.outputs, x.late_sent, x.fused, x.air_bytes, x.channel_load, x.requested, rows)


def kept_items_reference(by_rec, bounds, item_slot, item_rank, receiver, slot, last) -> tuple:
    """Plain-loop reference of :func:`_kept_items`."""
    rows, items = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    asked = np.zeros(len(receiver), dtype=np.int64)
    for n, (i, p) in enumerate(zip(receiver, slot)):
        mine = by_rec[bounds[i] : bounds[i + 1]]
        mine = mine[item_slot[mine] != p]
        asked[n] = len(mine)
        mine = mine[item_rank[mine] <= last[n]]
        rows.append(np.full(len(mine), n, dtype=np.int64))
        items.append(mine)
    return np.concatenate(rows), np.concatenate(items), asked


@numba.njit(cache=True)
def _kept_items(by_rec, bounds, item_slot, item_rank, receiver, slot, last):
    """Kernel of :meth:`BesideCut._kept_base`: for row n (receiver ``receiver[n]``, replacing slot
    ``slot[n]``), its receiver's items (``by_rec[bounds[i]:bounds[i + 1]]``, in that order) from
    another slot, and those of them ranked at most ``last[n]`` -> (row, item) of the kept, asked (R,)."""
    asked = np.zeros(receiver.shape[0], dtype=np.int64)
    none = np.empty(0, dtype=np.int64)
    n_kept = _kept_pass(by_rec, bounds, item_slot, item_rank, receiver, slot, last, asked, none, none, False)
    rows, items = np.empty(n_kept, dtype=np.int64), np.empty(n_kept, dtype=np.int64)
    _kept_pass(by_rec, bounds, item_slot, item_rank, receiver, slot, last, asked, rows, items, True)
    return rows, items, asked


@numba.njit(cache=True)
def _kept_pass(by_rec, bounds, item_slot, item_rank, receiver, slot, last, asked, rows, items, fill):
    """One walk of :func:`_kept_items`: without `fill` it counts (each row's asked items into `asked`,
    the kept ones returned), with it it writes the kept (row, item) pairs into `rows` / `items`."""
    j = 0
    for n in range(receiver.shape[0]):
        i = receiver[n]
        for q in range(bounds[i], bounds[i + 1]):
            m = by_rec[q]
            if item_slot[m] == slot[n]:
                continue
            if not fill:
                asked[n] += 1
            if item_rank[m] <= last[n]:
                if fill:
                    rows[j], items[j] = n, m
                j += 1
    return j
