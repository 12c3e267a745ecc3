"""The two-stage exchange of one frame (paper IV-C), in the one order every env uses.

1. stage 1: every receiver's requested features arrive (:func:`comm.deliver_inter`,
   budget-trimmed);
2. every agent fuses its own and received features: O_j (:func:`fusion.fuse_intermediate`);
3. stage 2: each receiver gets the boxes of its peers' O_j in its late cells, within
   what stage 1 left of its budget (:func:`comm.deliver_late`);
4. each receiver merges them into its O_i and drops boxes of its own vehicle
   (:func:`fusion.merge_late`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .comm import CommGeometry, deliver_inter, deliver_late
from .config import Config
from .fusion import fuse_intermediate, merge_late
from .perception import FramePerception


@dataclass(frozen=True)
class Exchange:
    """The outcome of one frame's exchange for the receivers listed (R of the A agents)."""

    deliveries: list  # R x Delivery: both stages, bytes by the paper's formulas
    outputs: list  # A x (K, 6) O_j after stage 1 (world frame, falling score)
    fused: list  # A x (K, 6) final detections (O_i merged with its late boxes)


def exchange(
    perc: FramePerception,
    geo: CommGeometry,
    request: np.ndarray,
    regions: np.ndarray,
    config: Config,
    receivers: list | None = None,
) -> Exchange:
    """The frame's exchange. request (R, P, T) bool and regions (R, P, H, W) in {0, 1, 2} for the
    receivers listed (default: every agent, in order); agents not listed request nothing."""
    receivers = list(range(len(perc.grids))) if receivers is None else list(receivers)
    stage1 = deliver_inter(perc, geo, request, regions, config, receivers)
    outputs = fuse_intermediate(perc, geo, stage1, config, receivers)
    deliveries = deliver_late(stage1, outputs, perc, geo, regions, config, receivers)
    return Exchange(deliveries, outputs, merge_late(outputs, deliveries, perc.frame, config, receivers))
