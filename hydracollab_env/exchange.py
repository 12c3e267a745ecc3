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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .comm import CommGeometry, deliver_inter, deliver_late
from .config import Config
from .fusion import fuse_intermediate, fuse_receivers, merge_late, merge_receivers, on_own_vehicle
from .perception import FramePerception


@dataclass(frozen=True)
class Exchange:
    """The outcome of one frame's exchange for the receivers listed (R of the A agents)."""

    deliveries: list  # R x Delivery: both stages, bytes by the paper's formulas
    outputs: list  # A x (K, 6) O_j after stage 1 (world frame, falling score)
    fused: list  # A x (K, 6) final detections (O_i merged with its late boxes)
    without: LeaveOneOut | None = None  # the peer-credit counterfactuals (``peer_credit=True``)


@dataclass(frozen=True)
class LeaveOneOut:
    """N counterfactuals: receiver ``receiver[n]``'s final detections without slot ``slot[n]``'s messages."""

    receiver: np.ndarray  # (N,) int agent index
    slot: np.ndarray  # (N,) int peer slot left out
    fused: list  # N x (K, 6) final detections, world frame


def exchange(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    config: Config,
    receivers: list | None = None,
    peer_credit: bool = False,
) -> Exchange:
    """The frame's exchange. request (R, P, T) bool and regions (R, P, H, W) in {0, 1, 2} for the
    receivers listed (default: every agent, in order); agents not listed request nothing."""
    receivers = list(range(len(perc.grids))) if receivers is None else list(receivers)
    stage1 = deliver_inter(perc, geo, request, regions, config, receivers)
    outputs = fuse_intermediate(perc, geo, stage1, config, receivers)
    deliveries = deliver_late(stage1, outputs, perc, geo, regions, config, receivers)
    fused = merge_late(outputs, deliveries, perc.frame, config, receivers)
    without = None
    if peer_credit:
        without = leave_one_out(perc, geo, request, regions, outputs, deliveries, config, receivers)
    return Exchange(deliveries, outputs, fused, without)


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
    stage1 = deliver_inter(perc, geo, req, reg, config, rec)
    own = fuse_receivers(perc, geo, stage1, config, rec)
    stage2 = deliver_late(stage1, outputs, perc, geo, reg, config, rec)
    fused = merge_receivers(own, stage2, config)
    frame = perc.frame
    fused = [b[~on_own_vehicle(b, frame, a)] if frame.agent_vehicle[a] >= 0 else b for a, b in zip(rec, fused)]
    return LeaveOneOut(np.array(rec, dtype=np.int64), slot.astype(np.int64), fused)
