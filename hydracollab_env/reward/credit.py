"""Reward credit: which slot's messages, and which option of a slot, earned what.

- Peer credit (``reward.peer_credit``, :func:`leave_one_out`): for every (receiver i, slot p)
  that sent i anything, i's exchange without p's messages (p's features and late boxes), the
  peers' outputs O_j unchanged.
- Option credit (``reward.option_credit``, :func:`option_outcomes`): for every (receiver i,
  slot p with a choice) and every option (one type with its adaptive-mask cells at lambda =
  ``reward.option_threshold``, or nothing), i's exchange with slot p switched to it. On a shared
  channel each option goes through the channel's cut beside the frame's other requests (stage 1
  exactly as the frame's exchange would cut it; see :func:`counterfactual`), and its added air
  bytes are counted with multicast (:func:`channel.marginal_air`: what no other receiver gets from
  that sender anyway).
- The one value formula (:func:`value`): a gain in AP minus gamma * bytes / byte_scale, used by
  the reward's bytes term, the training losses and ``type_oracle``.

Counterfactuals run on what the peers sent (the round's ``sent``) and skip packet loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..comm.channel import marginal_air, schedule_features_alongside, schedule_late_alongside
from ..comm.delivery import cut_boxes, cut_cells, deliver_inter, deliver_late, delivered_boxes, delivered_cells
from ..comm.exchange import Exchange, Round
from ..comm.fusion import drop_own_vehicles, fuse_receivers, merge_receivers
from ..comm.geometry import box_bytes, feature_bytes
from ..decision.layout import available_types, peer_mask, receiver_view
from ..decision.options import n_options, slot_actions


def byte_cost(n_bytes, gamma: float, byte_scale: float):
    """gamma * bytes / byte_scale: what `n_bytes` (a float, array or tensor) cost in reward units."""
    return gamma * n_bytes / byte_scale


def value(gain, n_bytes, gamma: float, byte_scale: float):
    """The value of sending: an AP `gain` minus :func:`byte_cost` of its `n_bytes` (floats, arrays or tensors)."""
    return gain - byte_cost(n_bytes, gamma, byte_scale)


@dataclass(frozen=True)
class LeaveOneOut:
    """N counterfactuals: receiver ``receiver[n]``'s final detections without slot ``slot[n]``'s messages."""

    receiver: np.ndarray  # (N,) int agent index
    slot: np.ndarray  # (N,) int peer slot left out
    fused: list  # N x (K, 6) final detections, world frame


@dataclass(frozen=True)
class OptionOutcomes:
    """N counterfactuals: receiver ``receiver[n]`` with slot ``slot[n]`` switched to ``option[n]``
    (an index into :func:`decision.options.option_names`; the last is nothing), the other slots as the
    action had them."""

    receiver: np.ndarray  # (N,) int agent index
    slot: np.ndarray  # (N,) int peer slot switched
    option: np.ndarray  # (N,) int 0..O-1 (O options, nothing last)
    fused: list  # N x (K, 6) final detections, world frame
    slot_bytes: np.ndarray  # (N,) bytes slot[n] sends receiver[n] under option[n], both stages
    slot_air: np.ndarray | None = None  # (N,) air bytes option[n] adds on a shared channel (multicast)


def credit(rnd: Round, request: np.ndarray, regions: np.ndarray, x: Exchange) -> tuple:
    """The config's reward credit of the round's exchange `x` under (request, regions) ->
    (LeaveOneOut or None, OptionOutcomes or None); a slot's "nothing" option is its leave-one-out."""
    r = rnd.config.reward
    options = option_outcomes(rnd, request, regions, x) if r.option_credit else None
    without = None
    if r.peer_credit:
        if options is None:
            without = leave_one_out(rnd, request, regions, x)
        else:
            nothing = n_options(r.option_set, len(rnd.config.feature_types)) - 1
            without = silent_options(options, x.deliveries, rnd.receivers, nothing)
    return without, options


def silent_options(options: OptionOutcomes, deliveries: list, receivers: list, nothing: int) -> LeaveOneOut:
    """The leave-one-out of every (receiver, slot) that sent something, read off the option
    outcomes' "nothing" rows (option `nothing`, the last; the same counterfactual: the slot's request and
    cells cleared)."""
    sent = {(receivers[k], p) for k, d in enumerate(deliveries) for p in np.nonzero(d.peer_bytes > 0)[0]}
    rows = [n for n in np.nonzero(options.option == nothing)[0] if (options.receiver[n], options.slot[n]) in sent]
    return LeaveOneOut(options.receiver[rows], options.slot[rows], [options.fused[n] for n in rows])


def counterfactual(
    rnd: Round, request: np.ndarray, regions: np.ndarray, outputs: list, receivers: list, x: Exchange | None = None
) -> tuple:
    """Receivers (a list that may repeat an agent) each with its own request (R, P, T) and regions
    (R, P, H, W), against the frame's peer outputs O_j (A x (K, 6)), batched over what the round's
    peers sent: stage 1, the receiver's fusion, stage 2 from `outputs`, the merge, its own vehicle
    dropped -> (R x (K, 6) final detections, R x Delivery). On a shared channel, given the frame's
    exchange `x`, each stage's deliveries go through the channel's cut together with the frame's
    other requests (:func:`channel.schedule_features_alongside`, ``schedule_late_alongside``):
    stage 1 as the frame's exchange would cut it with that receiver's request replaced; stage 2
    against the frame's other late requests and outputs O_j (which the replaced request would
    change a little: another cut of the others' stage 1)."""
    perc, geo, config = rnd.sent, rnd.geo, rnd.config
    stage1 = deliver_inter(perc, geo, request, regions, config, receivers)
    cut = x is not None and x.requested is not None
    if cut:
        rec = np.asarray(receivers, dtype=np.int64)
        items = delivered_cells(stage1, perc, geo, receivers)
        kept, left = schedule_features_alongside(items, x.requested[0], geo, config, rnd.scene_size, rec)
        stage1 = cut_cells(stage1, items, ~kept, feature_bytes(config))
    own = fuse_receivers(perc, geo, stage1, config, receivers)
    stage2 = deliver_late(stage1, outputs, perc, geo, regions, config, receivers)
    if cut:
        items = delivered_boxes(stage2, geo, receivers)
        kept = schedule_late_alongside(items, x.requested[1], config, rnd.scene_size, rec, left)
        stage2 = cut_boxes(stage2, items, ~kept, box_bytes(config))
    return drop_own_vehicles(merge_receivers(own, stage2, config), perc.frame, receivers), stage2


def leave_one_out(rnd: Round, request: np.ndarray, regions: np.ndarray, x: Exchange) -> LeaveOneOut:
    """Each of the round's receivers' exchange without one slot's messages, for every slot that sent it
    something (features or late boxes), batched over all of them: stage 1 with the slot's request
    and cells cleared, the receiver's fusion, stage 2 from the same peer outputs O_j, the merge."""
    deliveries, receivers = x.deliveries, rnd.receivers
    pairs = [(k, p) for k, d in enumerate(deliveries) for p in np.nonzero(d.peer_bytes > 0)[0]]
    if not pairs:
        return LeaveOneOut(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), [])
    k_of, slot = np.array([k for k, _ in pairs]), np.array([p for _, p in pairs])
    rec = [receivers[k] for k in k_of]
    req, reg = request[k_of].copy(), regions[k_of].copy()
    n = np.arange(len(pairs))
    req[n, slot], reg[n, slot] = False, 0
    fused, _ = counterfactual(rnd, req, reg, x.late_sent, rec)
    return LeaveOneOut(np.array(rec, dtype=np.int64), slot.astype(np.int64), fused)


def option_outcomes(rnd: Round, request: np.ndarray, regions: np.ndarray, x: Exchange) -> OptionOutcomes:
    """For each of the round's receivers and every live slot whose peer carries a type, every option
    of ``reward.option_set`` (:mod:`decision.options`: one type with the adaptive-mask cells at lambda
    = ``reward.option_threshold``, with ``"modes"`` also on Where2comm's dense cells and late boxes
    only, or nothing), the other slots as in request / regions; one batched :func:`counterfactual`
    pass over them all. An option the action already took (same request and cells for the slot)
    reuses the exchange `x`'s own final detections and deliveries."""
    perc, geo, config, receivers = rnd.sent, rnd.geo, rnd.config, rnd.receivers
    threshold, real = config.reward.option_threshold, (x.fused, x.deliveries)
    obs = receiver_view(perc, geo, receivers)
    n_r, n_p, n_t = request.shape
    n_o = n_options(config.reward.option_set, n_t)
    peer_av = available_types(obs)[1] & peer_mask(obs)[..., None]
    opt_req = np.zeros((n_o, n_r, n_p, n_t), dtype=bool)  # option -> every slot's request and cells under it
    opt_reg = np.zeros((n_o, n_r, n_p) + regions.shape[2:], dtype=regions.dtype)
    for o in range(n_o - 1):
        opt_req[o], opt_reg[o] = slot_actions(obs, np.full((n_r, n_p), o), config.reward.option_set, threshold)
    k_of, slot = np.nonzero(peer_av.any(axis=-1))  # (receiver position, slot) with a choice
    opts = np.arange(n_o)
    k_of, slot, option = np.repeat(k_of, n_o), np.repeat(slot, n_o), np.tile(opts, len(k_of))
    if not len(k_of):
        empty = np.zeros(0, dtype=np.int64)
        return OptionOutcomes(empty, empty, empty, [], np.zeros(0), np.zeros(0))
    req, reg = request[k_of].copy(), regions[k_of].copy()
    n = np.arange(len(k_of))
    req[n, slot] = opt_req[option, k_of, slot]
    reg[n, slot] = opt_reg[option, k_of, slot]
    rec = np.array([receivers[k] for k in k_of], dtype=np.int64)
    same = (req[n, slot] == request[k_of, slot]).all(-1) & (reg[n, slot] == regions[k_of, slot]).all((-2, -1))
    todo = np.nonzero(~same)[0]
    got, deliveries = (
        ([], []) if not len(todo) else counterfactual(rnd, req[todo], reg[todo], x.late_sent, list(rec[todo]), x)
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
