"""The two-stage exchange of one frame (paper IV-C), in the one order every env uses.

1. stage 1: every receiver's requested features arrive (:func:`delivery.deliver_inter`,
   budget-trimmed);
2. every agent fuses its own and received features: O_j (:func:`fusion.fuse_intermediate`);
3. stage 2: each receiver gets the boxes of its peers' O_j in its late cells, within
   what stage 1 left of its budget (:func:`delivery.deliver_late`);
4. each receiver merges them into its O_i and drops boxes of its own vehicle
   (:func:`fusion.merge_late`).

Each stage's deliveries become one item table (:func:`delivery.delivered_cells` /
:func:`delivery.delivered_boxes`); on a shared channel (``channel.mode = "shared"``) the
channel's scheduler keeps some of its items (:mod:`channel`: multicast, capacity, scheduler, per
scene of ``scene_size`` agents), then packet loss drops some of the kept ones (:mod:`link`), and
the table becomes the stage's deliveries once (:func:`delivery.cut_cells` / :func:`delivery.cut_boxes`).
A link also replaces what the peers send by the arriving messages (latency, pose error). The
round's inputs travel as one :class:`Round`; the reward credit's counterfactuals
(``reward/credit.py``) re-run parts of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from .channel import schedule_features, schedule_late
from .delivery import cut_boxes, cut_cells, deliver_inter, deliver_late, delivered_boxes, delivered_cells
from .fusion import fuse_intermediate, merge_late
from .geometry import CommGeometry, box_bytes, feature_bytes
from .link import Link, lost_features, lost_late, sent_boxes, with_message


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
class Exchange:
    """The outcome of one frame's exchange for the receivers listed (R of the A agents)."""

    deliveries: list  # R x Delivery: both stages, bytes by the paper's formulas
    outputs: list  # A x (K, 6) O_j after stage 1 (world frame, falling score)
    late_sent: list  # A x (K, 6) the boxes each sender's late stage sent from (O_j, or its message's)
    fused: list  # A x (K, 6) final detections (O_i merged with its late boxes)
    air_bytes: np.ndarray | None = None  # (A,) bytes each agent put on the air as a sender (shared channel)
    channel_load: np.ndarray | None = None  # (n_scenes,) the frame's air bytes / capacity (shared channel)
    requested: tuple | None = None  # (stage 1, stage 2) item tables before the channel's cut (shared channel)


def exchange(rnd: Round, request: np.ndarray, regions: np.ndarray) -> Exchange:
    """The frame's exchange: request (R, P, T) bool and regions (R, P, H, W) in {0, 1, 2} for the
    round's receivers; agents not listed request nothing."""
    perc, sent, geo, config, receivers = rnd.perc, rnd.sent, rnd.geo, rnd.config, rnd.receivers
    shared = config.channel.mode == "shared"
    lossy = rnd.link is not None and config.channel.loss > 0
    n_a = len(perc.grids)
    stage1 = deliver_inter(sent, geo, request, regions, config, receivers)
    air = left = None
    requested: list = [None, None]
    if shared or lossy:  # one item table: the channel's scheduler, then packet loss, then one cut
        items = requested[0] = delivered_cells(stage1, sent, geo, receivers)
        drop, lost = np.zeros(len(items["k"]), dtype=bool), None
        if shared:
            kept, air, left = schedule_features(items, geo, config, n_a, rnd.scene_size)
            drop |= ~kept
        if lossy:
            lost = lost_features(items, perc, config, rnd.link, rnd.scene_size) & ~drop
            drop |= lost
        stage1 = cut_cells(stage1, items, drop, feature_bytes(config), lost)
    outputs = fuse_intermediate(sent, geo, stage1, config, receivers)
    message = None if rnd.link is None else rnd.link.message
    late_sent = outputs if message is None else sent_boxes(message, outputs)
    deliveries = deliver_late(stage1, late_sent, sent, geo, regions, config, receivers)
    air_bytes = load = None
    if shared or lossy:
        items = requested[1] = delivered_boxes(deliveries, geo, receivers)
        drop, lost = np.zeros(len(items["k"]), dtype=bool), None
        if shared:
            kept, air_late, left = schedule_late(items, config, n_a, rnd.scene_size, left)
            drop |= ~kept
            air_bytes = air + air_late
            cap = config.channel.capacity_bytes
            load = (cap - left) / cap
        if lossy:
            lost = lost_late(items, perc, config, rnd.link, rnd.scene_size) & ~drop
            drop |= lost
        deliveries = cut_boxes(deliveries, items, drop, box_bytes(config), lost)
    fused = merge_late(outputs, deliveries, perc.frame, config, receivers)
    return Exchange(deliveries, outputs, late_sent, fused, air_bytes, load, tuple(requested) if shared else None)
