"""Reward credit: which slot's messages, and which option of a slot, earned what.

The credit is a set of counterfactual rows of the frame's own exchange (:func:`credit_rows`:
:class:`~hydracollab_env.comm.exchange.Rows`, run by ``exchange(..., rows)`` in the exchange's
one order, against the frame's peer outputs O_j), read back by :func:`credit`:

- Peer credit (``reward.peer_credit``, :class:`LeaveOneOut`): for every (receiver i, slot p)
  that sent i anything, i's exchange without p's messages (p's features and late boxes).
- Option credit (``reward.option_credit``, :class:`OptionOutcomes`): for every (receiver i,
  slot p with a choice) and every option (one type with its adaptive-mask cells at lambda =
  ``reward.option_threshold``, or nothing), i's exchange with slot p switched to it. On a shared
  channel each option goes through the channel's cut beside the frame's other requests (stage 1
  exactly as the frame's exchange would cut it; :mod:`~hydracollab_env.comm.channel_beside`), and
  its added air bytes are counted with multicast (:func:`channel_beside.marginal_air`: what no
  other receiver gets from that sender anyway).
- The one value formula (:func:`value`): a gain in AP minus gamma * bytes / byte_scale, used by
  the reward's bytes term, the training losses and ``type_oracle``.

Counterfactuals run on what the peers sent (the round's ``sent``) and skip packet loss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..comm.channel_beside import marginal_air
from ..comm.exchange import Exchange, Round, Rows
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


@dataclass(frozen=True)
class CreditRows:
    """The counterfactual rows of one frame's credit (``rows``, for ``exchange``) and how to read them
    back: each credit's (receiver position k, slot p[, option o]) per row of its own."""

    rows: Rows | None  # every row to run, option rows first, then leave-one-out rows
    option_k: np.ndarray | None = None  # (N,) receiver position of each (slot, option) with a choice
    option_slot: np.ndarray | None = None  # (N,)
    option: np.ndarray | None = None  # (N,) option index (nothing last)
    option_todo: np.ndarray | None = None  # (M,) the option rows that differ from the action (rows 0..M-1)
    loo_k: np.ndarray | None = None  # (L,) receiver position of each leave-one-out candidate (rows M..)
    loo_slot: np.ndarray | None = None  # (L,)


def credit_rows(rnd: Round, request: np.ndarray, regions: np.ndarray) -> CreditRows:
    """The config's reward credit of the round under (request, regions) as counterfactual rows of its
    exchange (none: ``rows`` None). With option credit the leave-one-out is read off its "nothing"
    rows; alone, its candidates are the (receiver, live slot) pairs the action asks anything of."""
    r = rnd.config.reward
    if not (r.option_credit or r.peer_credit):
        return CreditRows(None)
    parts, plan = [], {}
    if r.option_credit:
        k_of, slot, option, opt_req, opt_reg = _option_rows(rnd, request, regions)
        same = (opt_req == request[k_of, slot]).all(-1) & (opt_reg == regions[k_of, slot]).all((-2, -1))
        todo = np.nonzero(~same)[0]
        k_t, s_t, n = k_of[todo], slot[todo], np.arange(len(todo))
        req, reg = request[k_t], regions.astype(np.int8)[k_t]  # a row's regions: int8 (N x P x H x W of them)
        req[n, s_t], reg[n, s_t] = opt_req[todo], opt_reg[todo]
        parts.append((k_t, req, reg, s_t))
        plan.update(option_k=k_of, option_slot=slot, option=option, option_todo=todo)
    else:
        live = np.array([rnd.geo.live[i] for i in rnd.receivers]).reshape(request.shape[:2])
        k_of, slot = np.nonzero(live & (request.any(axis=-1) | (regions > 0).any(axis=(-2, -1))))
        req, reg = request[k_of].copy(), regions[k_of].copy()
        n = np.arange(len(k_of))
        req[n, slot], reg[n, slot] = False, 0
        parts.append((k_of, req, reg, slot))
        plan.update(loo_k=k_of, loo_slot=slot)
    k_all = np.concatenate([p[0] for p in parts]).astype(np.int64)
    rec = np.array(rnd.receivers, dtype=np.int64)[k_all] if len(k_all) else np.zeros(0, dtype=np.int64)
    rows = Rows(
        rec, *(np.concatenate([p[m] for p in parts]) for m in (1, 2)), slot=np.concatenate([p[3] for p in parts])
    )
    return CreditRows(rows, **plan)


def credit(rnd: Round, plan: CreditRows, x: Exchange) -> tuple:
    """The credit of the round's exchange `x` (run with ``plan.rows``) -> (LeaveOneOut or None,
    OptionOutcomes or None); a slot's "nothing" option is its leave-one-out."""
    r = rnd.config.reward
    options = option_outcomes(rnd, plan, x) if r.option_credit else None
    without = None
    if r.peer_credit:
        if options is None:
            without = leave_one_out(rnd, plan, x)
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


def leave_one_out(rnd: Round, plan: CreditRows, x: Exchange) -> LeaveOneOut:
    """Each receiver's exchange without one slot's messages (its request and cells cleared), for every
    slot that sent it something (features or late boxes): the candidate rows of ``plan`` whose slot
    the frame's deliveries show sending."""
    k_of, slot = plan.loo_k, plan.loo_slot
    sent = np.array([x.deliveries[k].peer_bytes[p] > 0 for k, p in zip(k_of, slot)], dtype=bool)
    keep = np.nonzero(sent)[0]
    rec = np.array([rnd.receivers[k] for k in k_of[keep]], dtype=np.int64)
    return LeaveOneOut(rec, slot[keep].astype(np.int64), [x.rows.fused[n] for n in keep])


def _option_rows(rnd: Round, request: np.ndarray, regions: np.ndarray) -> tuple:
    """Every (receiver position k, live slot p whose peer carries a type) x option o of
    ``reward.option_set`` (:mod:`decision.options`: one type with the adaptive-mask cells at lambda
    = ``reward.option_threshold``, with ``"modes"`` also on Where2comm's dense cells and late boxes
    only, or nothing) -> (k, p, o (N,), the slot's request (N, T) and regions (N, H, W) int8 under it)."""
    perc, geo, config, receivers = rnd.sent, rnd.geo, rnd.config, rnd.receivers
    threshold = config.reward.option_threshold
    obs = receiver_view(perc, geo, receivers)
    n_r, n_p, n_t = request.shape
    n_o = n_options(config.reward.option_set, n_t)
    peer_av = available_types(obs)[1] & peer_mask(obs)[..., None]
    opt_req = np.zeros((n_o, n_r, n_p, n_t), dtype=bool)  # option -> every slot's request and cells under it
    opt_reg = np.zeros((n_o, n_r, n_p) + regions.shape[2:], dtype=np.int8)
    for o in range(n_o - 1):
        opt_req[o], opt_reg[o] = slot_actions(obs, np.full((n_r, n_p), o), config.reward.option_set, threshold)
    k_of, slot = np.nonzero(peer_av.any(axis=-1))  # (receiver position, slot) with a choice
    k_of, slot, option = np.repeat(k_of, n_o), np.repeat(slot, n_o), np.tile(np.arange(n_o), len(k_of))
    return k_of, slot, option, opt_req[option, k_of, slot], opt_reg[option, k_of, slot]


def option_outcomes(rnd: Round, plan: CreditRows, x: Exchange) -> OptionOutcomes:
    """Every option row of ``plan`` read back from the exchange `x` (run with its rows): an option the
    action already took (same request and cells for the slot) is the frame's own outcome."""
    k_of, slot, option, todo = plan.option_k, plan.option_slot, plan.option, plan.option_todo
    if not len(k_of):
        empty = np.zeros(0, dtype=np.int64)
        return OptionOutcomes(empty, empty, empty, [], np.zeros(0), np.zeros(0))
    rec = np.array([rnd.receivers[k] for k in k_of], dtype=np.int64)
    fused = [x.fused[r] for r in rec]
    slot_bytes = np.array([x.deliveries[k].peer_bytes[p] for k, p in zip(k_of, slot)], dtype=np.float64)
    delivered = [x.deliveries[k] for k in k_of]
    for j, m in enumerate(todo):
        d = x.rows.deliveries[j]
        fused[m], slot_bytes[m], delivered[m] = x.rows.fused[j], d.peer_bytes[slot[m]], d
    air = None
    if rnd.config.channel.mode == "shared":
        air = marginal_air(rec, slot, delivered, x.deliveries, rnd.sent, rnd.geo, rnd.config, rnd.receivers)
    return OptionOutcomes(rec, slot, option, fused, slot_bytes, air)
