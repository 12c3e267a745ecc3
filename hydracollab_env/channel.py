"""The shared radio channel (``channel.mode = "shared"``): what goes on the air, and what fits.

Each stage of the exchange first computes what every receiver asked for (its own budget
applied, :mod:`comm`); then, per scene, the senders' transmissions are counted on one medium:

- with ``multicast`` a sender transmits each (world cell, feature type) once per frame, and each
  of its late boxes once, however many receivers asked; without it, once per receiver;
- if the frame's air bytes exceed ``channel.capacity_bytes`` the scheduler keeps items
  (``confidence``: most confident first across all senders; ``fair``: an equal share per sender,
  what a sender leaves unused going to the others, most confident first within each share),
  and every receiver gets only the kept items it asked for.

Stage 1 (features, :func:`share_features`) is on the air before stage 2 (late boxes,
:func:`share_late`), which gets what stage 1 left. Grids are cells of one world lattice (a
grid's cell (r, c) is world cell (iy0 + r, ix0 + c)), so a cell asked for by two receivers is
one item. Sender confidence is the sender's own map at that cell; a box's is its score.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .comm import BYTES_PER_FLOAT, CommGeometry, feature_bytes, most_confident
from .config import Config
from .perception import FramePerception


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


def on_air(
    key: np.ndarray,
    sender: np.ndarray,
    conf: np.ndarray,
    cost: np.ndarray,
    scene: np.ndarray,
    left: np.ndarray,
    air: np.ndarray,
    scheduler: str,
) -> np.ndarray:
    """Requested items (K rows: `key` rows naming the air item, equal rows one transmission; its
    sender, confidence and bytes) scheduled per scene within `left` (n_scenes,) bytes -> kept (K,).
    Updates `left` (what stays free) and `air` (A,) (bytes each sender put on the air) in place."""
    uniq, item = np.unique(key, axis=0, return_inverse=True)
    item = item.ravel()
    n_u = len(uniq)
    u_sender = np.zeros(n_u, dtype=np.int64)
    u_sender[item] = sender
    u_conf = np.full(n_u, -np.inf)
    np.maximum.at(u_conf, item, conf)
    u_cost = np.zeros(n_u)
    u_cost[item] = cost
    kept_u = np.zeros(n_u, dtype=bool)
    for s in range(len(left)):
        mine = np.nonzero(scene[u_sender] == s)[0]
        kept_u[mine] = schedule(u_conf[mine], u_cost[mine], u_sender[mine], max(left[s], 0.0), scheduler)
        left[s] -= float(u_cost[mine][kept_u[mine]].sum())
    np.add.at(air, u_sender[kept_u], u_cost[kept_u])
    return kept_u[item]


def share_features(
    deliveries: list, perc: FramePerception, geo: CommGeometry, config: Config, receivers: list, scene_size: int | None
) -> tuple[list, np.ndarray, np.ndarray]:
    """Stage 1 on the shared channel -> (deliveries cut to what was kept, air bytes (A,) per sender,
    capacity left (n_scenes,) for stage 2)."""
    n_a = len(perc.grids)
    scene = scene_blocks(n_a, scene_size)
    cap = config.channel.capacity_bytes
    d_l = feature_bytes(config)
    parts = []  # per receiver position k: (p, t, r, c) of its delivered cells
    for k, d in enumerate(deliveries):
        if d.sensors.any():
            parts.append((k, *np.nonzero(d.inter)))
    air = np.zeros(n_a)
    left = np.full(scene.max() + 1, cap)
    if not parts:
        return list(deliveries), air, left
    k = np.concatenate([np.full(len(p[1]), p[0]) for p in parts])
    p, t, r, c = (np.concatenate([x[m] for x in parts]) for m in range(1, 5))
    rec = np.array(receivers)[k]
    sender = np.array([geo.slots[i][q] for i, q in zip(rec, p)], dtype=np.int64)
    iy0 = np.array([g.iy0 for g in perc.grids])[rec]
    ix0 = np.array([g.ix0 for g in perc.grids])[rec]
    conf = geo.peer_conf[rec, p, t, r, c].astype(np.float64)
    key = np.stack([sender, t, iy0 + r, ix0 + c], axis=1) if config.channel.multicast else np.arange(len(k))[:, None]
    kept = on_air(key, sender, conf, d_l[t], scene, left, air, config.channel.scheduler)
    out = list(deliveries)
    if kept.all():
        return out, air, left
    member = deliveries[0].member
    for kk in np.unique(k[~kept]):
        d = deliveries[kk]
        mask = np.zeros_like(d.inter)
        sel = (k == kk) & kept
        mask[p[sel], t[sel], r[sel], c[sel]] = True
        per_type = mask.sum(axis=(2, 3))  # (P, T)
        peer = (per_type * d_l).sum(axis=1)
        sensors = ((per_type > 0)[:, None, :] & member[None]).any(axis=-1)
        out[kk] = dataclasses.replace(
            d, trimmed=mask, bytes_inter=float(peer.sum()), peer_bytes_inter=peer, sensors=sensors
        )
    return out, air, left


def share_late(
    deliveries: list, geo: CommGeometry, config: Config, receivers: list, left: np.ndarray, scene_size: int | None
) -> tuple[list, np.ndarray, np.ndarray]:
    """Stage 2 on the shared channel, within the capacity `left` per scene after stage 1 ->
    (deliveries cut to the kept late boxes, air bytes (A,) per sender, capacity left (n_scenes,))."""
    n_a = len(geo.slots)
    scene = scene_blocks(n_a, scene_size)
    d_b = float(config.comm.box_dim * BYTES_PER_FLOAT)
    rows = [(k, q, b) for k, d in enumerate(deliveries) for q, boxes in enumerate(d.late) for b in range(len(boxes))]
    air = np.zeros(n_a)
    left = left.copy()
    if not rows:
        return list(deliveries), air, left
    k, q, b = (np.array(x, dtype=np.int64) for x in zip(*rows))
    sender = np.array([geo.slots[receivers[kk]][qq] for kk, qq in zip(k, q)], dtype=np.int64)
    boxes = np.stack([deliveries[kk].late[qq][bb] for kk, qq, bb in rows])
    if config.channel.multicast:  # one sender's box is the same row of its output O_j for every receiver
        key = np.concatenate([sender[:, None].astype(np.float64), boxes], axis=1)
    else:
        key = np.arange(len(rows))[:, None].astype(np.float64)
    kept = on_air(key, sender, boxes[:, 5], np.full(len(rows), d_b), scene, left, air, config.channel.scheduler)
    out = list(deliveries)
    for kk in np.unique(k[~kept]):
        d = deliveries[kk]
        late = [d.late[qq][kept[(k == kk) & (q == qq)]] for qq in range(len(d.late))]
        out[kk] = dataclasses.replace(
            d,
            late=late,
            bytes_late=float(sum(len(x) for x in late) * d_b),
            peer_bytes_late=np.array([len(x) * d_b for x in late], dtype=np.float64),
        )
    return out, air, left
