"""Scoring of one frame: what each agent is scored on, its per-frame AP, its reward terms and info.

Agent i is scored on the ground-truth boxes centred in its grid (every vehicle but its
own), against its fused detections centred there. Reward of agent i (named terms, all
in ``info``): ``reward_ap = ap`` (per-frame AP at ``reward.iou``, or with ``config.metric
== "distance"`` the per-frame mean AP at 0.5 / 1 / 2 / 4 m centre distance; see
:mod:`metrics` for the no-ground-truth rule), ``reward_baseline = -ap_local`` when
``reward.baseline == "local"`` else 0, ``reward_bytes = -gamma * bytes / byte_scale``;
reward = their sum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .comm import Delivery
from .config import Config
from .metrics import DISTANCE_THRESHOLDS, comm_log2, frame_ap_batch
from .perception import FramePerception
from .scene import Frame
from .state import FrameState

INFO_KEYS = (
    "ap",
    "ap_local",
    "bytes",
    "bytes_inter",
    "bytes_late",
    "bytes_requested",
    "bytes_premap",
    "comm_log2",
    "n_gt",
    "n_det",
    "reward_ap",
    "reward_baseline",
    "reward_bytes",
    "frame",
)


def reward_thresholds(config: Config) -> float | tuple:
    """Threshold(s) of the reward's per-frame AP: one IoU, or the four distances."""
    return config.reward.iou if config.metric == "iou" else DISTANCE_THRESHOLDS


def ground_truths(frame: Frame, perc: FramePerception) -> list:
    """Per agent, the GT boxes (M_a, 5) it is scored on: every other vehicle centred in its grid."""
    e = perc.extents
    x, y = frame.boxes[None, :, 0], frame.boxes[None, :, 1]
    scored = (x >= e[:, 0:1]) & (x < e[:, 1:2]) & (y >= e[:, 2:3]) & (y < e[:, 3:4])  # (A, N)
    own = frame.agent_vehicle
    scored[np.nonzero(own >= 0)[0], own[own >= 0]] = False
    return [frame.boxes[m] for m in scored]


def in_rois(boxes: list, perc: FramePerception, agents: list | None = None) -> list:
    """The boxes of each list entry (K_k, >=2) centred in the grid of agents[k] (default: agent k)."""
    agents = list(range(len(boxes))) if agents is None else agents
    n = [len(b) for b in boxes]
    if sum(n) == 0:
        return list(boxes)
    every = np.concatenate(boxes)
    e = perc.extents[np.repeat(agents, n)]
    keep = (every[:, 0] >= e[:, 0]) & (every[:, 0] < e[:, 1]) & (every[:, 1] >= e[:, 2]) & (every[:, 1] < e[:, 3])
    cuts = np.cumsum([0] + n)
    return [b[keep[cuts[k] : cuts[k + 1]]] for k, b in enumerate(boxes)]


def ground_truth(frame: Frame, perc: FramePerception, agent: int) -> np.ndarray:
    """GT boxes (M, 5) agent `agent` is scored on (see :func:`ground_truths`)."""
    return ground_truths(frame, perc)[agent]


def in_roi(boxes: np.ndarray, perc: FramePerception, agent: int) -> np.ndarray:
    """The boxes (K, >=2) centred in `agent`'s grid."""
    return in_rois([boxes], perc, [agent])[0]


def frame_aps(boxes: list, gts: list, config: Config) -> np.ndarray:
    """(A,) per-frame AP of the reward (see :func:`reward_thresholds`) of each agent's boxes."""
    return frame_ap_batch(boxes, gts, reward_thresholds(config), config.metric)


@dataclass(frozen=True)
class FrameScores:
    """The outcome of one step for the live agents, by name."""

    rewards: dict  # agent -> reward (float)
    infos: dict  # agent -> {INFO_KEYS: float}
    detections: dict  # agent -> (K, 6) fused boxes centred in its grid, world frame


def score(state: FrameState, fused: list, deliveries: list, agents: list, config: Config) -> FrameScores:
    """Rewards, infos and scored detections of `agents` (name k = agent index k) from their
    fused boxes (A x (K, 6), world frame) and deliveries (A x Delivery) in `state`'s frame."""
    gts, ap_local = state.ground_truth, state.ap_local
    boxes = in_rois(fused, state.perception)
    aps = frame_aps(boxes, gts, config)
    rewards, infos, detections = {}, {}, {}
    for i, agent in enumerate(agents):
        d: Delivery = deliveries[i]
        ap = float(aps[i])
        terms = {
            "reward_ap": ap,
            "reward_baseline": -float(ap_local[i]) if config.reward.baseline == "local" else 0.0,
            "reward_bytes": -config.reward.gamma * d.bytes / config.reward.byte_scale,
        }
        rewards[agent] = float(sum(terms.values()))
        infos[agent] = {
            "ap": ap,
            "ap_local": float(ap_local[i]),
            "bytes": d.bytes,
            "bytes_inter": d.bytes_inter,
            "bytes_late": d.bytes_late,
            "bytes_requested": d.bytes_requested,
            "bytes_premap": float(d.bytes_premap),
            "comm_log2": comm_log2(d.bytes),
            "n_gt": float(len(gts[i])),
            "n_det": float(len(boxes[i])),
            **{k: float(v) for k, v in terms.items()},
            "frame": float(state.frame.index),
        }
        detections[agent] = boxes[i]
    return FrameScores(rewards, infos, detections)
