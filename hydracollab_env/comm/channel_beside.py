"""A counterfactual row on the shared channel: its items cut beside the frame's other requests.

A counterfactual row (the reward credit's: one receiver with another request, the other receivers
as the frame had them; :class:`exchange.Rows`) shares its scene's channel with what the frame's
other receivers asked for. :func:`cut_beside` schedules each row's item table together with the
frame's other requests before the channel's cut (stage 1 exactly as the frame's exchange would cut
it with that receiver's request replaced; stage 2 against the frame's other late requests and
outputs O_j), and :func:`marginal_air` counts the air bytes a row's slot would add with multicast
(what no other receiver gets from that sender anyway).
"""

from __future__ import annotations

import numba
import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from .channel import on_air, row_ids
from .delivery import ItemTable, delivered_boxes, delivered_cells
from .geometry import CommGeometry


def alongside(receivers: np.ndarray, base: ItemTable, scene_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The frame's other requests beside each of N counterfactual receivers (agents `receivers` (N,)):
    (rows of `base`, the frame's item table before the channel's cut, and the counterfactual n each
    copy serves): for counterfactual n, the base rows of its scene that other receivers asked for."""
    b_scene = base.sender // scene_size
    order = np.argsort(b_scene, kind="stable")
    bounds = np.searchsorted(b_scene[order], np.arange(int(np.max(receivers, initial=0)) // scene_size + 2))
    rows, group = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    for n, i in enumerate(receivers):
        s = i // scene_size
        mine = order[bounds[s] : bounds[s + 1]]
        mine = mine[base.receiver[mine] != i]
        rows.append(mine)
        group.append(np.full(len(mine), n, dtype=np.int64))
    return np.concatenate(rows), np.concatenate(group)


def cut_beside(
    opt: ItemTable, base: ItemTable, receivers: np.ndarray, scene_size: int, left: np.ndarray, config: Config
) -> tuple[np.ndarray, np.ndarray]:
    """Counterfactual rows' items, each row scheduled on its scene's channel with the frame's other
    requests, as the frame's exchange would schedule them with that receiver's request replaced.

    `opt`: the rows' item table (``k``: which row); `base`: the frame's item table of the same stage
    before the cut; `receivers` (R,) each row's agent; `left` (R,) the capacity each has -> (kept (N,),
    capacity left (R,)). The confidence scheduler with multicast keeps a prefix of the items in
    falling confidence (ties by key) within the capacity, so one ranking of the scene's items serves
    every row (:func:`_beside_ranked`); otherwise each gets a copy of the others' items
    (:func:`_beside_copied`, also the reference of the ranked form)."""
    if config.channel.scheduler == "confidence" and config.channel.multicast:
        return _beside_ranked(opt, base, receivers, scene_size, left)
    return _beside_copied(opt, base, receivers, scene_size, left, config)


def _beside_copied(opt: ItemTable, base: ItemTable, receivers, scene_size: int, left: np.ndarray, config: Config):
    """:func:`cut_beside` by one scheduling pass over a copy of the others' items per row."""
    rows, group = alongside(receivers, base, scene_size)
    g = np.concatenate([opt.k, group])
    if config.channel.multicast:
        key = np.concatenate([opt.key, base.key[rows]]).astype(np.float64)
        key = np.concatenate([g[:, None].astype(np.float64), key], axis=1)
    else:  # every request its own item, in the exchange's order: by receiver, then as each asked
        receiver = np.concatenate([np.asarray(receivers)[opt.k], base.receiver[rows]])
        key = np.stack([g, receiver, np.concatenate([np.arange(len(opt)), rows])], axis=1)
    sender = np.concatenate([opt.sender, base.sender[rows]])
    conf = np.concatenate([opt.conf, base.conf[rows]])
    cost = np.concatenate([opt.cost, base.cost[rows]])
    left = left.copy()
    kept = on_air(key, sender, conf, cost, g, left, np.zeros(int(sender.max(initial=0)) + 1), config.channel.scheduler)
    return kept[: len(opt)], left


def _beside_ranked(opt: ItemTable, base: ItemTable, receivers, scene_size: int, left: np.ndarray):
    """:func:`cut_beside` for the confidence scheduler with multicast: the scene's air items ranked once
    by falling confidence (ties by key, as :func:`delivery.most_confident` breaks them); row n keeps
    its items whose running cost, over the union of its items and the others' in rank order, stays
    within its capacity."""
    n_b = len(base)
    n_u, ids = row_ids(np.concatenate([base.key, opt.key]))
    conf_u = np.full(n_u, -np.inf)
    np.maximum.at(conf_u, ids, np.concatenate([base.conf, opt.conf]))
    cost_u = np.zeros(n_u)
    cost_u[ids] = np.concatenate([base.cost, opt.cost])
    order = np.lexsort((np.arange(n_u), -conf_u))
    rank = np.empty(n_u, dtype=np.int64)
    rank[order] = np.arange(n_u)
    cost_r = cost_u[order]  # cost by rank
    b_rank, o_rank = rank[ids[:n_b]], rank[ids[n_b:]]
    b_scene = base.sender // scene_size
    kept = np.zeros(len(opt), dtype=bool)
    left = left.astype(np.float64).copy()
    bounds = np.searchsorted(opt.k, np.arange(len(receivers) + 1))  # items come row by row
    others_of: dict = {}
    for n, i in enumerate(receivers):
        if i not in others_of:
            others = _sorted_set(b_rank[(b_scene == i // scene_size) & (base.receiver != i)])
            others_of[i] = (others, np.concatenate([[0.0], np.cumsum(cost_r[others])]))
        others, s_cum = others_of[i]
        cap = max(left[n], 0.0) + 1e-9
        if cap <= 1e-9:  # nothing left on the channel: nothing more goes on the air
            continue
        mine = _sorted_set(o_rank[bounds[n] : bounds[n + 1]])
        at = np.minimum(np.searchsorted(others, mine), max(len(others) - 1, 0))
        new = mine[~(others[at] == mine)] if len(others) else mine
        t_cum = np.concatenate([[0.0], np.cumsum(cost_r[new])])
        if s_cum[-1] + t_cum[-1] <= cap:  # everything fits
            kept[bounds[n] : bounds[n + 1]] = True
            left[n] -= s_cum[-1] + t_cum[-1]
            continue
        at_mine = s_cum[np.searchsorted(others, mine, "right")] + t_cum[np.searchsorted(new, mine, "right")]
        kept[bounds[n] : bounds[n + 1]] = (at_mine <= cap)[np.searchsorted(mine, o_rank[bounds[n] : bounds[n + 1]])]
        at_others = s_cum[1:] + t_cum[np.searchsorted(new, others, "right")]
        at_new = t_cum[1:] + s_cum[np.searchsorted(others, new, "right")]
        used = np.concatenate([[0.0], at_others[at_others <= cap], at_new[at_new <= cap]]).max()
        left[n] -= used
    return kept, left


def _sorted_set(x: np.ndarray) -> np.ndarray:
    """The distinct values of the int array `x`, ascending (``np.unique`` by one sort)."""
    x = np.sort(x)
    return x[np.concatenate([[True], x[1:] != x[:-1]])] if len(x) else x


def marginal_air(
    receivers: np.ndarray,
    slots: np.ndarray,
    rows: list,
    real: list,
    perc: FramePerception,
    geo: CommGeometry,
    config: Config,
    frame_receivers: list,
) -> np.ndarray:
    """(N,) the air bytes each of N rows' slot would add on the shared channel (multicast), the other
    receivers' requests as the frame had them: row n is receiver agent ``receivers[n]``'s delivery
    ``rows[n]`` (after the cut), its slot ``slots[n]``; `real` the frame's deliveries (of
    `frame_receivers`, after the channel). A cell of one type (or a late box) that another receiver
    gets from that sender anyway costs nothing more; without multicast every item is new."""
    rec, slots = list(np.asarray(receivers, dtype=np.int64)), np.asarray(slots, dtype=np.int64)
    cells = delivered_cells(rows, perc, geo, rec, config, only_slot=slots)
    late = delivered_boxes(rows, geo, rec, config, only_slot=slots)
    out = np.zeros(len(rows))
    if not config.channel.multicast:
        np.add.at(out, cells.k, cells.cost)
        np.add.at(out, late.k, late.cost)
        return out
    n_a = len(perc.grids)
    for mine, got in (
        (cells, delivered_cells(real, perc, geo, frame_receivers, config)),
        (late, delivered_boxes(real, geo, frame_receivers, config)),
    ):
        new = _unshared(got.key, got.receiver, mine.key, mine.receiver, n_a)
        np.add.at(out, mine.k[new], mine.cost[new])
    return out


def _unshared(got: np.ndarray, got_by: np.ndarray, ask: np.ndarray, ask_by: np.ndarray, n_a: int) -> np.ndarray:
    """(M,) bool: item rows `ask` (M, C) asked by receivers `ask_by` that no other receiver gets
    (`got` (K, C) rows received by `got_by`)."""
    if not len(ask):
        return np.zeros(0, dtype=bool)
    _, ids = row_ids(np.concatenate([got, ask]).astype(got.dtype if len(got) else ask.dtype))
    g_id, a_id = ids[: len(got)], ids[len(got) :]
    pair = np.unique(g_id * n_a + got_by)  # (item, receiver) pairs that arrived
    takers = np.bincount(pair // n_a, minlength=ids.max() + 1)  # distinct receivers per item
    own = np.isin(a_id * n_a + ask_by, pair)
    return takers[a_id] - own == 0


def ranked_rows(
    opt: ItemTable,
    base: ItemTable,
    receivers: np.ndarray,
    senders: np.ndarray,
    scene_size: int,
    left: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`cut_beside` (confidence scheduler, multicast) for rows that differ from the frame in one
    slot each and whose other slots ask what the frame's receiver asked (no budget trim): `opt` holds
    only each row's items from that slot (``k``: the row; their sender ``senders[k]``), `base` the
    frame's items before the cut. The frame's items are ranked once; a row keeps a prefix of its union
    with the others' items in rank order, so only its last kept rank is sought, by a walk over its
    scene's items that stops at the capacity (:func:`_walk_prefix`) -> (last kept rank (R,) (-1: none),
    capacity left (R,), the base items' ranks, the opt items' ranks)."""
    n_b = len(base)
    n_u, ids = row_ids(np.concatenate([base.key, opt.key]))
    conf_u = np.full(n_u, -np.inf)
    np.maximum.at(conf_u, ids, np.concatenate([base.conf, opt.conf]))
    cost_u = np.zeros(n_u)
    cost_u[ids] = np.concatenate([base.cost, opt.cost])
    rank = np.empty(n_u, dtype=np.int64)
    rank[np.lexsort((np.arange(n_u), -conf_u))] = np.arange(n_u)
    b_rank, o_rank = rank[ids[:n_b]], rank[ids[n_b:]]
    # the scene's distinct requested items, by scene then rank: cost, requesters (how many, the first), sender
    u_rank, u_nreq, u_req1 = requesters(b_rank, base.receiver, n_u, scene_size)
    sender_of = np.zeros(n_u, dtype=np.int64)
    sender_of[b_rank] = base.sender
    u_sender = sender_of[u_rank]
    u_scene = u_sender // scene_size
    order = by_scene(u_scene)  # stable: ranks stay ascending within a scene
    u_rank, u_req1, u_nreq, u_sender, u_scene = (
        u_rank[order],
        u_req1[order],
        u_nreq[order],
        u_sender[order],
        u_scene[order],
    )
    n_scenes = int(max(u_scene.max(initial=0), np.max(receivers, initial=0) // scene_size)) + 1
    scene_start = np.searchsorted(u_scene, np.arange(n_scenes + 1))
    o_order = np.lexsort((o_rank, opt.k))
    opt_start = np.searchsorted(opt.k[o_order], np.arange(len(receivers) + 1))
    last, used = _walk_prefix(
        np.asarray(receivers, dtype=np.int64) // scene_size,
        np.asarray(receivers, dtype=np.int64),
        np.asarray(senders, dtype=np.int64),
        np.maximum(left, 0.0) + 1e-9,
        scene_start,
        u_rank,
        cost_u[u_rank],
        u_nreq,
        u_req1,
        u_sender,
        opt_start,
        o_rank[o_order],
        opt.cost[o_order].astype(np.float64),
    )
    return last, left - used, b_rank, o_rank


#: :func:`requesters` marks (item, receiver) pairs without a sort up to this many possible pairs
PAIR_MARKS = 1 << 26


def requesters(rank: np.ndarray, receiver: np.ndarray, n_items: int, scene_size: int) -> tuple:
    """The distinct items requested (`rank` (N,) an item number < `n_items`, asked by agent `receiver`
    (N,), the same (item, receiver) possibly more than once; an item's receivers are all in its
    sender's scene of `scene_size` agents) -> (items ascending (U,), distinct receivers of each (U,),
    the least of them (U,)). A marker per (item, agent of its scene) (no sort; above
    :data:`PAIR_MARKS` possible pairs, ``np.unique`` of the pairs, its reference)."""
    rank, receiver = np.asarray(rank, dtype=np.int64), np.asarray(receiver, dtype=np.int64)
    if not len(rank):
        z = np.zeros(0, dtype=np.int64)
        return z, z, z
    if n_items * scene_size > PAIR_MARKS:
        return requesters_reference(rank, receiver)
    mark = np.zeros((n_items, scene_size), dtype=bool)
    mark[rank, receiver % scene_size] = True
    n_req = mark.sum(axis=1)
    items = np.flatnonzero(n_req)
    scene = np.zeros(n_items, dtype=np.int64)
    scene[rank] = receiver // scene_size
    return items, n_req[items].astype(np.int64), scene[items] * scene_size + mark[items].argmax(axis=1)


def requesters_reference(rank: np.ndarray, receiver: np.ndarray) -> tuple:
    """:func:`requesters` by ``np.unique`` over the (item, receiver) pairs (any receivers)."""
    if not len(rank):
        z = np.zeros(0, dtype=np.int64)
        return z, z, z
    n_a = int(receiver.max()) + 1
    pair = np.unique(rank * n_a + receiver)
    p_rank, p_rec = pair // n_a, pair % n_a
    starts = np.flatnonzero(np.concatenate([[True], p_rank[1:] != p_rank[:-1]]))
    return p_rank[starts], np.diff(np.concatenate([starts, [len(pair)]])), p_rec[starts]


def by_scene(scene: np.ndarray) -> np.ndarray:
    """The stable order of `scene` (U,) ints >= 0 (a counting sort where they fit in int16)."""
    if len(scene) and scene.max() < (1 << 15):
        return np.argsort(scene.astype(np.int16), kind="stable")  # NumPy: a radix sort for 16-bit ints
    return np.argsort(scene, kind="stable")


@numba.njit(cache=True)
def _walk_prefix(
    scene, receiver, sender, cap, scene_start, u_rank, u_cost, u_nreq, u_req1, u_sender, opt_start, o_rank, o_cost
):
    """Kernel of :func:`ranked_rows`: for row n (receiver ``receiver[n]``, its one slot's sender
    ``sender[n]``), walk its scene's requested items (by rank; one counts when another receiver asks
    for it, or the row's receiver does from another slot) merged with the row's own items (by rank;
    an item in both counts once), adding costs while they fit in ``cap[n]`` -> (last rank that fits
    (-1: none), bytes used)."""
    n_rows = receiver.shape[0]
    last = np.full(n_rows, -1, dtype=np.int64)
    used = np.zeros(n_rows)
    big = np.iinfo(np.int64).max
    for n in range(n_rows):
        if cap[n] <= 1e-9:  # nothing left on the channel: nothing more goes on the air
            continue
        a, a_end = scene_start[scene[n]], scene_start[scene[n] + 1]
        b, b_end = opt_start[n], opt_start[n + 1]
        cum = 0.0
        while True:
            while a < a_end and not (u_nreq[a] > 1 or u_req1[a] != receiver[n] or u_sender[a] != sender[n]):
                a += 1  # only the row's receiver asked for it, from the slot the row replaces
            ra = u_rank[a] if a < a_end else big
            rb = o_rank[b] if b < b_end else big
            if ra == big and rb == big:
                break
            if ra <= rb:
                r, c = ra, u_cost[a]
                a += 1
                if ra == rb:
                    b += 1
            else:
                r, c = rb, o_cost[b]
                b += 1
            if cum + c > cap[n]:
                break
            cum += c
            last[n] = r
        used[n] = cum
    return last, used
