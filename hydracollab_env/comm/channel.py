"""The shared radio channel (``channel.mode = "shared"``): what goes on the air, and what fits.

Each stage of the exchange first computes what every receiver asked for (its own budget
applied, :mod:`delivery`); then, per scene, the senders' transmissions are counted on one medium:

- with ``multicast`` a sender transmits each (world cell, feature type) once per frame, and each
  of its late boxes once, however many receivers asked; without it, once per receiver;
- if the frame's air bytes exceed ``channel.capacity_bytes`` the scheduler keeps items
  (``confidence``: most confident first across all senders; ``fair``: an equal share per sender,
  what a sender leaves unused going to the others, most confident first within each share),
  and every receiver gets only the kept items it asked for.

Stage 1 (features, :func:`schedule_features`) is on the air before stage 2 (late boxes,
:func:`schedule_late`), which gets what stage 1 left. Grids are cells of one world lattice (a
grid's cell (r, c) is world cell (iy0 + r, ix0 + c)), so a cell asked for by two receivers is
one item. Sender confidence is the sender's own map at that cell; a box's is its score.
"""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..sensing.perception import FramePerception
from .delivery import (
    delivered_boxes,
    delivered_cells,
    most_confident,
)
from .geometry import CommGeometry, box_bytes, feature_bytes


def scene_blocks(n_agents: int, scene_size: int | None) -> np.ndarray:
    """(A,) scene index of every agent: blocks of `scene_size` agents (None: one scene)."""
    return np.arange(n_agents) // (scene_size or n_agents)


def schedule(conf: np.ndarray, cost: np.ndarray, sender: np.ndarray, capacity: float, scheduler: str) -> np.ndarray:
    """Keep mask (K,) of air items (conf, cost in bytes, sender index) within `capacity` bytes."""
    if cost.sum() <= capacity + 1e-9:
        return np.ones(len(cost), dtype=bool)
    if scheduler == "confidence":
        return most_confident(conf, cost, capacity)
    keep = np.zeros(len(cost), dtype=bool)
    senders = list(np.unique(sender))
    demand = {s: float(cost[sender == s].sum()) for s in senders}
    left = capacity
    for k, s in enumerate(sorted(senders, key=lambda s: demand[s])):  # water-filling: smallest demand first
        share = left / (len(senders) - k)
        mine = np.nonzero(sender == s)[0]
        kept = mine[most_confident(conf[mine], cost[mine], share)]
        keep[kept] = True
        left -= float(cost[kept].sum())
    return keep


def row_ids(key: np.ndarray) -> tuple[int, np.ndarray]:
    """(number of distinct rows, each row's id (K,)) of `key` (K, C), ids in the rows' lexicographic
    order, as ``np.unique(key, axis=0, return_inverse=True)`` gives them: each column is ranked on
    its own (integers: offset from their least) and the ranks flattened into one int64 key (a 1-d
    sort instead of a row sort)."""
    key = np.asarray(key)
    if np.issubdtype(key.dtype, np.integer) and len(key):
        lo = key.min(axis=0)
        span = key.max(axis=0) - lo + 1
        if np.prod(span.astype(np.float64)) < 2.0**62:
            flat = np.ravel_multi_index(tuple((key - lo).T), tuple(int(x) for x in span))
            uniq, item = np.unique(flat, return_inverse=True)
            return len(uniq), item.ravel()
    ids, n = np.zeros(len(key), dtype=np.int64), 1
    for col in key.T:  # fold the columns in one at a time, re-ranking: ids stay below K
        values, rank = np.unique(col, return_inverse=True)
        uniq, ids = np.unique(ids * len(values) + rank.ravel(), return_inverse=True)
        ids, n = ids.ravel(), len(uniq)
    return n, ids


def on_air(
    key: np.ndarray,
    sender: np.ndarray,
    conf: np.ndarray,
    cost: np.ndarray,
    group: np.ndarray,
    left: np.ndarray,
    air: np.ndarray,
    scheduler: str,
) -> np.ndarray:
    """Requested items (K rows: `key` rows naming the air item, equal rows one transmission; its
    sender, confidence, bytes and channel `group`: a scene, or one counterfactual) scheduled per
    group within `left` (n_groups,) bytes -> kept (K,). Updates `left` (what stays free) and `air`
    (A,) (bytes each sender put on the air) in place. Rows of one air item share its group."""
    n_u, item = row_ids(key)
    u_sender = np.zeros(n_u, dtype=np.int64)
    u_sender[item] = sender
    u_group = np.zeros(n_u, dtype=np.int64)
    u_group[item] = group
    u_conf = np.full(n_u, -np.inf)
    np.maximum.at(u_conf, item, conf)
    u_cost = np.zeros(n_u)
    u_cost[item] = cost
    kept_u = np.zeros(n_u, dtype=bool)
    order = np.argsort(u_group, kind="stable")
    bounds = np.searchsorted(u_group[order], np.arange(len(left) + 1))
    for s in range(len(left)):
        mine = order[bounds[s] : bounds[s + 1]]
        kept_u[mine] = schedule(u_conf[mine], u_cost[mine], u_sender[mine], max(left[s], 0.0), scheduler)
        left[s] -= float(u_cost[mine][kept_u[mine]].sum())
    np.add.at(air, u_sender[kept_u], u_cost[kept_u])
    return kept_u[item]


def _cell_table(items: dict, geo: CommGeometry, config: Config) -> dict:
    """Stage 1's items (:func:`delivery.delivered_cells`) as air items: ``key`` (sender, t, wy, wx), ``conf``
    (the sender's map at the cell, as its receiver sees it), ``cost`` (bytes)."""
    key = np.stack([items["sender"], items["t"], items["wy"], items["wx"]], axis=1)
    conf = geo.peer_conf[items["receiver"], items["p"], items["t"], items["r"], items["c"]].astype(np.float64)
    return {**items, "key": key, "conf": conf, "cost": feature_bytes(config)[items["t"]]}


def _box_table(items: dict, config: Config) -> dict:
    """Stage 2's items (:func:`delivery.delivered_boxes`) as air items: ``key`` (sender, box: one sender's box
    is the same row of its output O_j for every receiver), ``conf`` (its score), ``cost`` (bytes)."""
    key = np.concatenate([items["sender"][:, None].astype(np.float64), items["boxes"]], axis=1)
    cost = np.full(len(items["k"]), box_bytes(config))
    return {**items, "key": key, "conf": items["boxes"][:, 5].astype(np.float64), "cost": cost}


def schedule_features(
    items: dict, geo: CommGeometry, config: Config, n_a: int, scene_size: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 1's item table (:func:`delivery.delivered_cells`) on the shared channel -> (kept (N,),
    air bytes (A,) per sender, capacity left (n_scenes,) for stage 2)."""
    scene = scene_blocks(n_a, scene_size)
    air = np.zeros(n_a)
    left = np.full(scene.max() + 1, config.channel.capacity_bytes)
    k, sender = items["k"], items["sender"]
    if not len(k):
        return np.zeros(0, dtype=bool), air, left
    tab = _cell_table(items, geo, config)
    key = tab["key"] if config.channel.multicast else np.arange(len(k))[:, None]
    kept = on_air(key, sender, tab["conf"], tab["cost"], scene[sender], left, air, config.channel.scheduler)
    return kept, air, left


def schedule_late(
    items: dict, config: Config, n_a: int, scene_size: int | None, left: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2's item table (:func:`delivery.delivered_boxes`) on the shared channel, within the
    capacity `left` per scene after stage 1 -> (kept (N,), air bytes (A,) per sender, capacity left)."""
    scene = scene_blocks(n_a, scene_size)
    air = np.zeros(n_a)
    left = left.copy()
    k, sender = items["k"], items["sender"]
    if not len(k):
        return np.zeros(0, dtype=bool), air, left
    tab = _box_table(items, config)
    key = tab["key"] if config.channel.multicast else np.arange(len(k))[:, None].astype(np.float64)
    kept = on_air(key, sender, tab["conf"], tab["cost"], scene[sender], left, air, config.channel.scheduler)
    return kept, air, left


def alongside(receivers: np.ndarray, base: dict, scene_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The frame's other requests beside each of N counterfactual receivers (agents `receivers` (N,)):
    (rows of `base`, the frame's item table before the channel's cut, and the counterfactual n each
    copy serves): for counterfactual n, the base rows of its scene that other receivers asked for."""
    b_scene = base["sender"] // scene_size
    order = np.argsort(b_scene, kind="stable")
    bounds = np.searchsorted(b_scene[order], np.arange(int(np.max(receivers, initial=0)) // scene_size + 2))
    rows, group = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    for n, i in enumerate(receivers):
        s = i // scene_size
        mine = order[bounds[s] : bounds[s + 1]]
        mine = mine[base["receiver"][mine] != i]
        rows.append(mine)
        group.append(np.full(len(mine), n, dtype=np.int64))
    return np.concatenate(rows), np.concatenate(group)


def beside(opt: dict, base: dict, receivers: np.ndarray, scene_size: int, left: np.ndarray, config: Config):
    """Counterfactual receivers' air items, each scheduled on its scene's channel with the frame's other
    requests, as the frame's exchange would schedule them with that receiver's request replaced.

    `opt`: the counterfactuals' items (``k``: which counterfactual, ``key`` (N, C) the air item as the
    exchange names it, ``sender``, ``conf``, ``cost``); `base`: the frame's item table before the cut
    (``key``, ``sender``, ``receiver``, ``conf``, ``cost``); `receivers` (R,) each counterfactual's
    agent; `left` (R,) the capacity each has -> (kept (N,), capacity left (R,)).
    The confidence scheduler with multicast keeps a prefix of the items in falling confidence (ties
    by key) within the capacity, so one ranking of the scene's items serves every counterfactual
    (:func:`_beside_ranked`); otherwise each gets a copy of the others' items (:func:`_beside_copied`,
    also the reference of the ranked form)."""
    if config.channel.scheduler == "confidence" and config.channel.multicast:
        return _beside_ranked(opt, base, receivers, scene_size, left)
    return _beside_copied(opt, base, receivers, scene_size, left, config)


def _beside_copied(opt: dict, base: dict, receivers, scene_size: int, left: np.ndarray, config: Config):
    """:func:`beside` by one scheduling pass over a copy of the others' items per counterfactual."""
    rows, group = alongside(receivers, base, scene_size)
    g = np.concatenate([opt["k"], group])
    if config.channel.multicast:
        key = np.concatenate([opt["key"], base["key"][rows]]).astype(np.float64)
        key = np.concatenate([g[:, None].astype(np.float64), key], axis=1)
    else:  # every request its own item, in the exchange's order: by receiver, then as each asked
        receiver = np.concatenate([np.asarray(receivers)[opt["k"]], base["receiver"][rows]])
        key = np.stack([g, receiver, np.concatenate([np.arange(len(opt["k"])), rows])], axis=1)
    sender = np.concatenate([opt["sender"], base["sender"][rows]])
    conf = np.concatenate([opt["conf"], base["conf"][rows]])
    cost = np.concatenate([opt["cost"], base["cost"][rows]])
    left = left.copy()
    kept = on_air(key, sender, conf, cost, g, left, np.zeros(int(sender.max(initial=0)) + 1), config.channel.scheduler)
    return kept[: len(opt["k"])], left


def _beside_ranked(opt: dict, base: dict, receivers, scene_size: int, left: np.ndarray):
    """:func:`beside` for the confidence scheduler with multicast: the scene's air items ranked once by
    falling confidence (ties by key, as :func:`delivery.most_confident` breaks them); counterfactual
    n keeps its items whose running cost, over the union of its items and the others' in rank
    order, stays within its capacity."""
    n_b = len(base["key"])
    n_u, ids = row_ids(np.concatenate([base["key"], opt["key"]]))
    conf_u = np.full(n_u, -np.inf)
    np.maximum.at(conf_u, ids, np.concatenate([base["conf"], opt["conf"]]))
    cost_u = np.zeros(n_u)
    cost_u[ids] = np.concatenate([base["cost"], opt["cost"]])
    order = np.lexsort((np.arange(n_u), -conf_u))
    rank = np.empty(n_u, dtype=np.int64)
    rank[order] = np.arange(n_u)
    cost_r = cost_u[order]  # cost by rank
    b_rank, o_rank = rank[ids[:n_b]], rank[ids[n_b:]]
    b_scene = base["sender"] // scene_size
    kept = np.zeros(len(opt["k"]), dtype=bool)
    left = left.astype(np.float64).copy()
    bounds = np.searchsorted(opt["k"], np.arange(len(receivers) + 1))  # items come counterfactual by counterfactual
    others_of: dict = {}
    for n, i in enumerate(receivers):
        if i not in others_of:
            others = _sorted_set(b_rank[(b_scene == i // scene_size) & (base["receiver"] != i)])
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


def schedule_features_alongside(
    items: dict, base: dict, geo: CommGeometry, config: Config, scene_size: int, receivers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Stage 1's item table of counterfactual receivers (agents `receivers` (N,); ``items["k"]``: which
    one), each scheduled on its scene's channel together with the frame's other requests (`base`: the
    frame's stage-1 item table before the cut; :func:`beside`), as the frame's exchange would
    with that receiver's request replaced -> (kept of `items`, capacity left (N,) for stage 2)."""
    left = np.full(len(receivers), config.channel.capacity_bytes)
    return beside(_cell_table(items, geo, config), _cell_table(base, geo, config), receivers, scene_size, left, config)


def schedule_late_alongside(
    items: dict, base: dict, config: Config, scene_size: int, receivers: np.ndarray, left: np.ndarray
) -> np.ndarray:
    """Stage 2's item table of counterfactual receivers (agents `receivers` (N,); ``items["k"]``), each
    scheduled with the frame's other late requests (`base`: the frame's stage-2 item table before the
    cut) within what its stage 1 left (`left` (N,)) -> kept of `items`."""
    return beside(_box_table(items, config), _box_table(base, config), receivers, scene_size, left, config)[0]


def marginal_air(
    rows: list, real: list, perc: FramePerception, geo: CommGeometry, config: Config, receivers: list
) -> np.ndarray:
    """(N,) the air bytes each of N options would add on the shared channel (multicast), the other
    receivers' requests as the frame had them: ``rows[n]`` = (receiver agent i, slot p, the
    option's delivery to i), `real` the frame's deliveries (R, after the channel). A cell of one
    type (or a late box) that another receiver gets from that sender anyway costs nothing more;
    without multicast every item is new (the options' deliveries as given: after the cut, see
    :func:`schedule_features_alongside`)."""
    d_l, d_b = feature_bytes(config), box_bytes(config)
    n_a = len(perc.grids)
    parts, late = [], []  # the options' items: (row, sender, t, wy, wx) and (row, sender, box)
    for n, (i, p, d) in enumerate(rows):
        j, g = geo.slots[i][p], perc.grids[i]
        t, r, c = np.nonzero(d.inter[p])
        parts.append(np.stack([np.full(len(t), n), np.full(len(t), j), t, g.iy0 + r, g.ix0 + c], axis=1))
        b = d.late[p]
        late.append(np.c_[np.full(len(b), n), np.full(len(b), j), b])
    feat = np.concatenate(parts) if parts else np.zeros((0, 5), dtype=np.int64)
    boxes = np.concatenate(late) if late else np.zeros((0, 8))
    rec = np.array([i for i, _, _ in rows], dtype=np.int64)
    if not config.channel.multicast:
        out = np.zeros(len(rows))
        np.add.at(out, feat[:, 0].astype(np.int64), d_l[feat[:, 2].astype(np.int64)])
        np.add.at(out, boxes[:, 0].astype(np.int64), d_b)
        return out
    it = delivered_cells(real, perc, geo, receivers)
    got = np.stack([it["sender"], it["t"], it["wy"], it["wx"]], axis=1)
    new_f = _unshared(got, it["receiver"], feat[:, 1:].astype(np.int64), rec[feat[:, 0].astype(np.int64)], n_a)
    bx = delivered_boxes(real, geo, receivers)
    got_b = np.c_[bx["sender"].astype(np.float64), bx["boxes"]]
    new_b = _unshared(got_b, bx["receiver"], boxes[:, 1:], rec[boxes[:, 0].astype(np.int64)], n_a)
    out = np.zeros(len(rows))
    np.add.at(out, feat[new_f, 0].astype(np.int64), d_l[feat[new_f, 2].astype(np.int64)])
    np.add.at(out, boxes[new_b, 0].astype(np.int64), d_b)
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
