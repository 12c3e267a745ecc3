"""``joint_oracle``: PRIVILEGED. A ceiling for a shared channel: every receiver's choice made together.

``type_oracle`` scores each receiver as if no other receiver asked anything, so it never sees the
channel's contention (docs/crowded.md). This oracle chooses, per frame, which rule each receiver
follows, for all receivers of the scene at once, maximising the scene's objective

    sum over receivers of  value_i - ``gamma`` * bytes_i / ``reward.byte_scale``

(``value_i``: the receiver's frame AP at ``iou``, or with ``ap_value="dataset"`` its value to the
dataset AP, ``reward/dataset_value.py``), each scene action run through the env's own two-stage
exchange on the frame's channel (multicast counted once, the scheduler's cut) and link, reading
the frame's ground truth.

Search (documented, not the joint optimum):

1. every candidate rule's joint action (:data:`CANDIDATES`: the deployable rules of pareto's
   sweep on a crowded channel, each at its sweep's points) is scored; the best one starts;
2. one pass of coordinate ascent over the receivers in order: each receiver in turn tries the
   candidates next to its own in the candidate list (``reach`` either side: the neighbouring
   lambda of the same rule), the others as chosen so far; a move is kept when the scene's
   objective rises.

Each step keeps the objective or raises it, so per frame it is at least every candidate rule,
and so per episode at least the best of them in the same objective. Its choice per receiver
is a candidate index (its ``choice`` attribute, set each frame), so the choice can be replayed on another noise draw of
the same frames (``scripts/joint_ceiling.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

import baselines
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.link import frame_link
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.envs.dataset_pool import dataset_table
from hydracollab_env.reward.credit import value
from hydracollab_env.reward.dataset_value import frame_values
from hydracollab_env.reward.metrics import DISTANCE_THRESHOLDS, frame_ap_batch
from hydracollab_env.reward.scoring import in_rois

#: (policy, params) of the candidate rules, in sweep order (a rule's lambda neighbours adjacent)
CANDIDATES: tuple = (
    ("no_comm", {}),
    ("late_only", {}),
    *(("where2comm", {"threshold": v}) for v in (0.1, 0.3, 0.5, 0.7)),
    *(("where2comm_late", {"threshold": v}) for v in (0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8)),
    ("fixed_gate", {"type": "lidar+radar", "cells": "adaptive"}),
    ("upper_bound", {}),
)


def candidate_label(k: int, candidates: tuple = CANDIDATES) -> str:
    name, params = candidates[k]
    return name + "".join(f" {key}={params[key]}" for key in sorted(params))


class JointOracle:
    """Needs the env (``make_for(env, "joint_oracle")``); reads its current frame."""

    name = "joint_oracle"
    privileged = True

    def __init__(
        self,
        env=None,
        iou: float = 0.7,
        gamma: float = 0.0,
        reach: int = 1,
        candidates: tuple = CANDIDATES,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
        ap_value: str | None = None,
    ):
        if env is None:
            raise ValueError("joint_oracle: needs env= (it scores scene actions on the ground truth; it is privileged)")
        if gamma < 0 or reach < 0:
            raise ValueError(f"joint_oracle: expected gamma >= 0 and reach >= 0, got {gamma}, {reach}")
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.iou, self.gamma, self.reach = float(iou), float(gamma), int(reach)
        self.ap_value = self.env.config.reward.ap_value if ap_value is None else ap_value
        if self.ap_value not in ("frame", "dataset"):
            raise ValueError(f"joint_oracle ap_value: expected 'frame' or 'dataset', got {ap_value!r}")
        cfg = self.env.config
        self.table = None
        if self.ap_value == "dataset":
            self.table = dataset_table(dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, iou=self.iou)))
        self.candidates = tuple(candidates)
        types = tuple(cfg.feature_types)
        self.rules = [baselines.make_for(self.env, n, feature_types=types, **p) for n, p in self.candidates]
        self.choice: np.ndarray | None = None  # (A,) candidate index of each receiver, this frame
        self._link: tuple = (None, None)  # (frame key, its link): one link a frame, read by every candidate

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return []  # a study of its own (scripts/joint_ceiling.py): ~40 exchanges a frame

    def reset(self, seed: int | None = None) -> None:
        for rule in self.rules:
            rule.reset(seed)
        self.choice = None

    def scene_actions(self, observations: dict) -> tuple[np.ndarray, np.ndarray]:
        """(request (C, A, P, T) bool, regions (C, A, P, H, W) int8) of every candidate for every agent."""
        env = self.env
        p, t = env.n_peers, env.n_types
        req, reg = [], []
        for rule in self.rules:
            acts = rule.act(observations)
            req.append(np.stack([np.asarray(acts[a]["request"]).reshape(p, t) for a in env.possible_agents]))
            reg.append(np.stack([np.asarray(acts[a]["regions"]) for a in env.possible_agents]))
        return np.stack(req).astype(bool), np.stack(reg).astype(np.int8)

    def objective(self, request: np.ndarray, regions: np.ndarray) -> float:
        """The scene's objective (see the module docstring) of request (A, P, T), regions (A, P, H, W)."""
        env, state, cfg = self.env, self.env.frame_state, self.env.config
        key = (int(state.frame.episode_seed), int(state.frame.index))
        if self._link[0] != key:
            self._link = (key, frame_link(state.perception, cfg, env.core.inflight[0], env.core.memory[0])[0])
        rnd = make_round(state.perception, state.geometry, cfg, link=self._link[1])
        x = exchange(rnd, request, regions.astype(np.int64))
        boxes = in_rois(list(x.fused), state.perception)
        gts = list(state.ground_truth)
        if self.table is not None:
            aps = frame_values(boxes, gts, self.table)
        else:
            thresholds = self.iou if cfg.metric == "iou" else DISTANCE_THRESHOLDS
            aps = frame_ap_batch(boxes, gts, thresholds, cfg.metric)
        n_bytes = np.array([d.bytes for d in x.deliveries], dtype=np.float64)
        return float(np.sum(value(aps, n_bytes, self.gamma, cfg.reward.byte_scale)))

    def choose(self, observations: dict) -> np.ndarray:
        """(A,) the candidate index each receiver follows this frame (the search above)."""
        req, reg = self.scene_actions(observations)
        scores = [self.objective(req[c], reg[c]) for c in range(len(self.rules))]
        start = int(np.argmax(scores))  # ties: the first (cheaper rules come first)
        choice = np.full(len(self.env.possible_agents), start)
        best = scores[start]
        cur_req, cur_reg = req[start].copy(), reg[start].copy()
        for i in range(len(choice)):
            for c in range(max(0, start - self.reach), min(len(self.rules), start + self.reach + 1)):
                if c == choice[i] or (np.array_equal(req[c, i], cur_req[i]) and np.array_equal(reg[c, i], cur_reg[i])):
                    continue
                try_req, try_reg = cur_req.copy(), cur_reg.copy()
                try_req[i], try_reg[i] = req[c, i], reg[c, i]
                score = self.objective(try_req, try_reg)
                if score > best:
                    best, choice[i], cur_req, cur_reg = score, c, try_req, try_reg
        self.best = best
        return choice

    def act(self, observations: dict[str, dict]) -> dict[str, dict]:
        self.choice = self.choose(observations)
        return self.actions_of(observations, self.choice)

    def actions_of(self, observations: dict, choice: np.ndarray) -> dict[str, dict]:
        """The env actions of receiver i following candidate ``choice[i]`` on these observations."""
        out = {}
        per_rule = {int(c): self.rules[int(c)].act(observations) for c in np.unique(choice)}
        for i, agent in enumerate(self.env.possible_agents):
            if agent in observations:
                out[agent] = per_rule[int(choice[i])][agent]
        return out
