"""The shared radio channel (``channel.mode = "shared"``): what goes on the air, and what fits.

Each stage of the exchange first computes what every receiver asked for (its own budget
applied, :mod:`delivery`); then, per scene, the senders' transmissions are counted on one medium:

- with ``multicast`` a sender transmits each (world cell, feature type) once per frame, and each
  of its late boxes once, however many receivers asked; without it, once per receiver;
- if the frame's air bytes exceed ``channel.capacity_bytes`` the scheduler keeps items
  (``confidence``: most confident first across all senders; ``fair``: an equal share per sender,
  what a sender leaves unused going to the others, most confident first within each share),
  and every receiver gets only the kept items it asked for.

Stage 1 (features) is on the air before stage 2 (late boxes), which gets what stage 1 left
(:func:`on_channel`, once per stage). Grids are cells of one world lattice (a
grid's cell (r, c) is world cell (iy0 + r, ix0 + c)), so a cell asked for by two receivers is
one item. Sender confidence is the sender's own map at that cell; a box's is its score.
A counterfactual row's cut beside the frame's other requests is :mod:`channel_beside`'s.
"""

from __future__ import annotations

import numpy as np

from ..config import Config
from .delivery import ItemTable, most_confident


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


DENSE_SPAN, DENSE_FLOOR = 16, 1 << 20  # row_ids numbers keys without a sort below 16 x rows + 1 M possible keys


def row_ids(key: np.ndarray) -> tuple[int, np.ndarray]:
    """(number of distinct rows, each row's id (K,)) of `key` (K, C), ids in the rows' lexicographic
    order, as ``np.unique(key, axis=0, return_inverse=True)`` gives them: each column is ranked on
    its own (integers: offset from their least) and the ranks flattened into one int64 key (a 1-d
    sort instead of a row sort; no sort at all when the keys span at most :data:`DENSE_SPAN` per row:
    a marker per possible key, numbered by a running sum, as the crowded channel's cells are)."""
    key = np.asarray(key)
    if np.issubdtype(key.dtype, np.integer) and len(key):
        lo = key.min(axis=0)
        span = key.max(axis=0) - lo + 1
        size = np.prod(span.astype(np.float64))
        if size < 2.0**62:
            flat = np.ravel_multi_index(tuple((key - lo).T), tuple(int(x) for x in span))
            if size <= DENSE_SPAN * len(key) + DENSE_FLOOR:  # < 2**31: the running sum in int32 (half the memory)
                mark = np.zeros(int(size), dtype=bool)
                mark[flat] = True
                rank = np.cumsum(mark, dtype=np.int32)
                return int(rank[-1]), rank[flat].astype(np.int64) - 1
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


def on_channel(
    items: ItemTable, config: Config, n_a: int, scene_size: int | None, left: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One stage's item table (:func:`delivery.delivered_cells` or ``delivered_boxes``) on the shared
    channel, within the capacity `left` per scene (None: the whole capacity, stage 1; stage 2 gets
    what stage 1 left) -> (kept (N,), air bytes (A,) per sender, capacity left (n_scenes,))."""
    scene = scene_blocks(n_a, scene_size)
    air = np.zeros(n_a)
    left = np.full(scene.max() + 1, config.channel.capacity_bytes) if left is None else left.copy()
    if not len(items):
        return np.zeros(0, dtype=bool), air, left
    key = items.key if config.channel.multicast else np.arange(len(items))[:, None]
    kept = on_air(key, items.sender, items.conf, items.cost, scene[items.sender], left, air, config.channel.scheduler)
    return kept, air, left
