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

import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from .channel import on_channel
from .channel_beside import cut_beside
from .delivery import ItemTable, cut_boxes, cut_cells, deliver_inter, deliver_late, delivered_boxes, delivered_cells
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

    active = False  # whether the stages build item tables for this cut at all

    def features(self, items: ItemTable) -> tuple:
        """(drop (N,), lost (N,) or None) of stage 1's item table."""
        return np.zeros(len(items), dtype=bool), None

    def boxes(self, items: ItemTable) -> tuple:
        return np.zeros(len(items), dtype=bool), None


class FrameCut(NoCut):
    """The frame's cut: the shared channel's scheduler (its air bytes and load kept here), then packet loss."""

    def __init__(self, rnd: Round):
        self.rnd = rnd
        self.shared = rnd.config.channel.mode == "shared"
        self.lossy = rnd.link is not None and rnd.config.channel.loss > 0
        self.active = self.shared or self.lossy
        self.requested: list = [None, None]
        self.air = self.left = None
        self.air_bytes = self.load = None

    def _cut(self, items: ItemTable) -> tuple:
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

    features = boxes = _cut


class BesideCut(NoCut):
    """Counterfactual rows on the shared channel, each beside the frame's other requests (`frame`: its
    exchange); stage 2 gets what each row's stage 1 left."""

    def __init__(self, rnd: Round, frame: Exchange, receivers: np.ndarray):
        self.rnd, self.frame, self.receivers = rnd, frame, np.asarray(receivers, dtype=np.int64)
        self.left = np.full(len(receivers), rnd.config.channel.capacity_bytes)
        self.active = True

    def _cut(self, items: ItemTable) -> tuple:
        base = self.frame.requested[items.stage - 1]
        kept, self.left = cut_beside(items, base, self.receivers, self.rnd.scene_size, self.left, self.rnd.config)
        return ~kept, None

    features = boxes = _cut


def two_stages(
    rnd: Round, receivers: list, request: np.ndarray, regions: np.ndarray, cut: NoCut, late_from
) -> tuple[list, list, list, list]:
    """The exchange's one order for the listed receivers (request (R, P, T), regions (R, P, H, W)):
    stage 1 and its cut, each receiver's fusion O_i, stage 2 from the senders' boxes
    ``late_from(O)`` (A x (K, 6); `O` the R receivers' outputs), its cut, the merge, the own vehicle
    dropped -> (stage-1 outputs O (R), boxes sent from (A), deliveries (R), final detections (R))."""
    sent, geo, config = rnd.sent, rnd.geo, rnd.config
    stage1 = deliver_inter(sent, geo, request, regions, config, receivers)
    if cut.active:
        items = delivered_cells(stage1, sent, geo, receivers, config)
        drop, lost = cut.features(items)
        if drop.any():
            stage1 = cut_cells(stage1, items, drop, feature_bytes(config), lost)
    received = fuse_receivers(sent, geo, stage1, config, receivers)
    late_sent = late_from(received)
    stage2 = deliver_late(stage1, late_sent, sent, geo, regions, config, receivers)
    if cut.active:
        items = delivered_boxes(stage2, geo, receivers, config)
        drop, lost = cut.boxes(items)
        if drop.any():
            stage2 = cut_boxes(stage2, items, drop, box_bytes(config), lost)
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
    _, late_sent, deliveries, fused_rows = two_stages(rnd, receivers, request, regions, cut, late_from)
    fused = drop_own_vehicles(outputs, perc.frame, range(n_a))  # agents not listed keep their O_j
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
    row_cut = BesideCut(rnd, x, rows.receiver) if cut.shared and rows.beside else NoCut()
    _, _, row_deliveries, row_fused = two_stages(rnd, rec, rows.request, rows.regions, row_cut, lambda _: late_sent)
    return _with_rows(x, RowOutcomes(row_fused, row_deliveries))


def _with_rows(x: Exchange, rows: RowOutcomes) -> Exchange:
    return Exchange(x.deliveries, x.outputs, x.late_sent, x.fused, x.air_bytes, x.channel_load, x.requested, rows)
