"""The two-stage exchange of one frame (paper IV-C), in the one order every env uses.

1. stage 1: every receiver's requested features arrive (:func:`comm.deliver_inter`,
   budget-trimmed);
2. every agent fuses its own and received features: O_j (:func:`fusion.fuse_intermediate`);
3. stage 2: each receiver gets the boxes of its peers' O_j in its late cells, within
   what stage 1 left of its budget (:func:`comm.deliver_late`);
4. each receiver merges them into its O_i and drops boxes of its own vehicle
   (:func:`fusion.merge_late`).

With ``peer_credit`` it also runs each receiver's leave-one-out counterfactuals in one more
batched pass (:func:`leave_one_out`): for every (receiver i, slot p) that sent i anything, i's
exchange without p's messages (p's features and late boxes), the peers' outputs O_j unchanged.
On a shared channel (``channel.mode = "shared"``) each stage's requests then go through
:mod:`channel` (multicast, capacity, scheduler) per scene of ``scene_size`` agents. A `link`
(:mod:`link`) replaces what the peers send by the arriving messages (latency, pose error) and
drops the packets lost on the way after each stage.
With ``option_threshold`` set it runs every option's counterfactual (:func:`option_outcomes`):
for every (receiver i, slot p with a choice) and every option (one type with its adaptive-mask
cells at that lambda, or nothing), i's exchange with slot p switched to it. On a shared channel
the counterfactuals run on i's own links (the channel's cut is not re-run: where it binds they
are optimistic), and each option's added air bytes are counted with multicast
(:func:`channel.marginal_air`: what no other receiver gets from that sender anyway).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .channel import marginal_air, share_features, share_late
from .comm import CommGeometry, deliver_inter, deliver_late
from .config import Config
from .fusion import drop_own_vehicles, fuse_intermediate, fuse_receivers, merge_late, merge_receivers
from .link import Link, lose_features, lose_late, sent_boxes, with_message
from .masks import adaptive_regions
from .perception import FramePerception


@dataclass(frozen=True)
class Exchange:
    """The outcome of one frame's exchange for the receivers listed (R of the A agents)."""

    deliveries: list  # R x Delivery: both stages, bytes by the paper's formulas
    outputs: list  # A x (K, 6) O_j after stage 1 (world frame, falling score)
    fused: list  # A x (K, 6) final detections (O_i merged with its late boxes)
    without: LeaveOneOut | None = None  # the peer-credit counterfactuals (``peer_credit=True``)
    options: OptionOutcomes | None = None  # every option's counterfactual (``option_threshold`` given)
    air_bytes: np.ndarray | None = None  # (A,) bytes each agent put on the air as a sender (shared channel)
    channel_load: np.ndarray | None = None  # (n_scenes,) the frame's air bytes / capacity (shared channel)


@dataclass(frozen=True)
class LeaveOneOut:
    """N counterfactuals: receiver ``receiver[n]``'s final detections without slot ``slot[n]``'s messages."""

    receiver: np.ndarray  # (N,) int agent index
    slot: np.ndarray  # (N,) int peer slot left out
    fused: list  # N x (K, 6) final detections, world frame


@dataclass(frozen=True)
class OptionOutcomes:
    """N counterfactuals: receiver ``receiver[n]`` with slot ``slot[n]`` switched to ``option[n]``
    (a type index, or T for nothing), the other slots as the action had them."""

    receiver: np.ndarray  # (N,) int agent index
    slot: np.ndarray  # (N,) int peer slot switched
    option: np.ndarray  # (N,) int 0..T
    fused: list  # N x (K, 6) final detections, world frame
    slot_bytes: np.ndarray  # (N,) bytes slot[n] sends receiver[n] under option[n], both stages
    slot_air: np.ndarray | None = None  # (N,) air bytes option[n] adds on a shared channel (multicast)


def exchange(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    config: Config,
    receivers: list | None = None,
    peer_credit: bool = False,
    option_threshold: float | None = None,
    scene_size: int | None = None,
    link: Link | None = None,
) -> Exchange:
    """The frame's exchange. request (R, P, T) bool and regions (R, P, H, W) in {0, 1, 2} for the
    receivers listed (default: every agent, in order); agents not listed request nothing.
    `scene_size`: agents per scene when `perc` holds several (a shared channel is per scene).
    `link`: the link effects (:func:`link.frame_link`); None: exact delivery."""
    receivers = list(range(len(perc.grids))) if receivers is None else list(receivers)
    shared = config.channel.mode == "shared"
    lossy = link is not None and config.channel.loss > 0
    n_scene = scene_size or len(perc.grids)
    message = None if link is None else link.message
    sent = perc if message is None else with_message(perc, message)
    stage1 = deliver_inter(sent, geo, request, regions, config, receivers)
    if shared:
        stage1, air, left = share_features(stage1, sent, geo, config, receivers, scene_size)
    if lossy:
        stage1 = lose_features(stage1, perc, geo, config, receivers, link, n_scene)
    outputs = fuse_intermediate(sent, geo, stage1, config, receivers)
    late_src = outputs if message is None else sent_boxes(message, outputs)
    deliveries = deliver_late(stage1, late_src, sent, geo, regions, config, receivers)
    air_bytes = load = None
    if shared:
        deliveries, air_late, left = share_late(deliveries, geo, config, receivers, left, scene_size)
        air_bytes = air + air_late
        cap = config.channel.capacity_bytes
        load = (cap - left) / cap
    if lossy:
        deliveries = lose_late(deliveries, perc, geo, config, receivers, link, n_scene)
    fused = merge_late(outputs, deliveries, perc.frame, config, receivers)
    without = options = None
    if option_threshold is not None:
        real = (fused, deliveries)
        options = option_outcomes(sent, geo, request, regions, late_src, config, receivers, option_threshold, real)
    if peer_credit:
        if options is None:
            without = leave_one_out(sent, geo, request, regions, late_src, deliveries, config, receivers)
        else:  # a slot's "nothing" option is its leave-one-out
            without = silent_options(options, deliveries, receivers, len(config.feature_types))
    return Exchange(deliveries, outputs, fused, without, options, air_bytes, load)


def silent_options(options: OptionOutcomes, deliveries: list, receivers: list, n_t: int) -> LeaveOneOut:
    """The leave-one-out of every (receiver, slot) that sent something, read off the option
    outcomes' "nothing" rows (option `n_t`, the same counterfactual: the slot's request and cells cleared)."""
    sent = {(receivers[k], p) for k, d in enumerate(deliveries) for p in np.nonzero(d.peer_bytes > 0)[0]}
    rows = [n for n in np.nonzero(options.option == n_t)[0] if (options.receiver[n], options.slot[n]) in sent]
    return LeaveOneOut(options.receiver[rows], options.slot[rows], [options.fused[n] for n in rows])


def credit_options(config: Config) -> dict:
    """The :func:`exchange` arguments of the config's reward credit (peer and option counterfactuals)."""
    r = config.reward
    return {"peer_credit": r.peer_credit, "option_threshold": r.option_threshold if r.option_credit else None}


def counterfactual(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    outputs: list,
    config: Config,
    receivers: list,
) -> tuple:
    """Receivers (a list that may repeat an agent) each with its own request (R, P, T) and regions
    (R, P, H, W), against the frame's peer outputs O_j (A x (K, 6)), batched: stage 1, the
    receiver's fusion, stage 2 from `outputs`, the merge, its own vehicle dropped ->
    (R x (K, 6) final detections, R x Delivery)."""
    stage1 = deliver_inter(perc, geo, request, regions, config, receivers)
    own = fuse_receivers(perc, geo, stage1, config, receivers)
    stage2 = deliver_late(stage1, outputs, perc, geo, regions, config, receivers)
    return drop_own_vehicles(merge_receivers(own, stage2, config), perc.frame, receivers), stage2


def leave_one_out(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    outputs: list,
    deliveries: list,
    config: Config,
    receivers: list,
) -> LeaveOneOut:
    """Each listed receiver's exchange without one slot's messages, for every slot that sent it
    something (features or late boxes), batched over all of them: stage 1 with the slot's request
    and cells cleared, the receiver's fusion, stage 2 from the same peer outputs O_j, the merge."""
    pairs = [(k, p) for k, d in enumerate(deliveries) for p in np.nonzero(d.peer_bytes > 0)[0]]
    if not pairs:
        return LeaveOneOut(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), [])
    k_of, slot = np.array([k for k, _ in pairs]), np.array([p for _, p in pairs])
    rec = [receivers[k] for k in k_of]
    req, reg = request[k_of].copy(), regions[k_of].copy()
    n = np.arange(len(pairs))
    req[n, slot], reg[n, slot] = False, 0
    fused, _ = counterfactual(perc, geo, req, reg, outputs, config, rec)
    return LeaveOneOut(np.array(rec, dtype=np.int64), slot.astype(np.int64), fused)


def option_observations(perc: FramePerception, geo: CommGeometry, receivers: list) -> dict:
    """The observation arrays the adaptive masks read, for the listed receivers (the env's own,
    peers, peer_mask, available); needs the dense peer maps (``geo.peer_conf``)."""
    slots = np.array([geo.slots[i] for i in receivers], dtype=np.int64)
    avail = perc.type_available[np.concatenate([np.array(receivers)[:, None], slots], axis=1)]  # (R, P + 1, T)
    return {
        "own": perc.type_confidence[receivers],
        "peers": geo.peer_conf[receivers],
        "peer_mask": geo.live[receivers],
        "available": avail.reshape(len(receivers), -1),
    }


def option_outcomes(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    outputs: list,
    config: Config,
    receivers: list,
    threshold: float,
    real: tuple,
) -> OptionOutcomes:
    """For every listed receiver and live slot whose peer carries a type, every option: the slot
    asked for that one type with the adaptive-mask cells at lambda = `threshold` (or nothing), the
    other slots as in request / regions; one batched :func:`counterfactual` pass over them all.
    An option the action already took (same request and cells for the slot) reuses `real`, the
    exchange's own (final detections A x (K, 6), deliveries R x Delivery)."""
    obs = option_observations(perc, geo, receivers)
    n_r, n_p, n_t = request.shape
    peer_av = obs["available"].reshape(n_r, n_p + 1, n_t)[:, 1:].astype(bool) & obs["peer_mask"][..., None]
    cells = np.zeros((n_t + 1, n_r, n_p) + regions.shape[2:], dtype=regions.dtype)  # option -> regions
    for o in range(n_t):
        one = np.zeros((n_r, n_p, n_t), dtype=bool)
        one[..., o] = peer_av[..., o]
        cells[o] = adaptive_regions(obs, one, threshold)
    k_of, slot = np.nonzero(peer_av.any(axis=-1))  # (receiver position, slot) with a choice
    opts = np.arange(n_t + 1)
    k_of, slot, option = np.repeat(k_of, n_t + 1), np.repeat(slot, n_t + 1), np.tile(opts, len(k_of))
    if not len(k_of):
        empty = np.zeros(0, dtype=np.int64)
        return OptionOutcomes(empty, empty, empty, [], np.zeros(0), np.zeros(0))
    req, reg = request[k_of].copy(), regions[k_of].copy()
    n = np.arange(len(k_of))
    req[n, slot] = False
    typed = option < n_t
    req[n[typed], slot[typed], option[typed]] = True
    req[n, slot] &= peer_av[k_of, slot]
    reg[n, slot] = cells[option, k_of, slot]
    rec = np.array([receivers[k] for k in k_of], dtype=np.int64)
    same = (req[n, slot] == request[k_of, slot]).all(-1) & (reg[n, slot] == regions[k_of, slot]).all((-2, -1))
    todo = np.nonzero(~same)[0]
    got, deliveries = (
        ([], []) if not len(todo) else counterfactual(perc, geo, req[todo], reg[todo], outputs, config, list(rec[todo]))
    )
    fused = [real[0][r] for r in rec]
    slot_bytes = np.array([real[1][k].peer_bytes[p] for k, p in zip(k_of, slot)], dtype=np.float64)
    delivered = [real[1][k] for k in k_of]
    for m, boxes, d in zip(todo, got, deliveries):
        fused[m], slot_bytes[m], delivered[m] = boxes, d.peer_bytes[slot[m]], d
    air = None
    if config.channel.mode == "shared":
        rows = [(int(r), int(p), d) for r, p, d in zip(rec, slot, delivered)]
        air = marginal_air(rows, real[1], perc, geo, config, receivers)
    return OptionOutcomes(rec, slot, option, fused, slot_bytes, air)
