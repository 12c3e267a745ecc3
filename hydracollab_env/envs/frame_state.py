"""A frame's action-independent state (the env's public, read-only ``env.frame_state``): what scoring reads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..comm.geometry import CommGeometry
from ..sensing.perception import FramePerception
from ..world.scene import Frame


@dataclass(frozen=True)
class FrameState:
    """Everything about the current frame that no action changes (A agents, world frame).

    Shared with the replay memo: read it, never write into its arrays (the ground
    truth and ``ap_local`` are flagged read-only; ``geometry.peer_conf`` is fresh per frame).
    """

    episode: int  # episode index in the split (replay) or scene-seed offset (live)
    frame: Frame  # ground-truth boxes and agent poses
    perception: FramePerception  # own-sensor detections, confidence maps, own boxes, grids
    geometry: CommGeometry  # comm range, grid overlaps, peers' maps in each receiver's grid
    ground_truth: tuple  # A x (M_a, 5) boxes each agent is scored on (see scoring.ground_truths)
    ap_local: np.ndarray  # (A,) per-frame AP of each agent's own boxes (the reward's baseline)
    reports: np.ndarray | None = None  # (A, S, F) the agents' sensor reports (comm.sensor_info; read only)
    free_space: np.ndarray | None = None  # (A, S, H, W) their free-space maps (comm.free_space; read only)
