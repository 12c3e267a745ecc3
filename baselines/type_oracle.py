"""``type_oracle``: PRIVILEGED. The ceiling of any sensor gate on the adaptive masks.

Per receiver and frame it picks, for each live peer, one feature type or nothing,
maximising the receiver's counterfactual frame objective

    AP@``iou`` of its fused boxes in its region of interest - ``gamma`` * bytes / ``reward.byte_scale``

(on the distance-matched preset, ``uav``, the mean AP at 0.5 / 1 / 2 / 4 m instead)
(``gamma`` defaults to the env's ``reward.gamma``). With ``ap_value="dataset"`` (default: the env's
``reward.ap_value``) the AP term is the frame's value to the dataset AP at ``iou`` instead
(``reward/dataset_value.py``, against the train split's reference pool): what the tables score.
Each candidate request is run through the env's own two-stage exchange and scoring with the adaptive masks
(``hydracollab_env.decision.masks.adaptive_regions`` at lambda = ``threshold``, the cells of
the rule and the learned gate), reading the env's current frame and ground truth;
the other receivers request nothing in the counterfactual, so the peers' late boxes
are their own detections. With link effects on (pose error, latency, loss) the candidates go
through the frame's own link (``comm.link.frame_link``), as the env's exchange does.

Search: every uniform choice (each type from every peer that has it; nothing), then
one greedy pass over the peer slots in order, each slot taking its best option given
the others; the best candidate seen wins, ties to the cheaper. So it is at least as
good, per receiver and frame, as every fixed gate on the adaptive masks; it is not
the joint optimum over all (T + 1)^P combinations.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from baselines.protocol import action, available_types, peer_mask
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.link import frame_link
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.decision.masks import adaptive_regions
from hydracollab_env.decision.options import option_map
from hydracollab_env.envs.dataset_pool import dataset_table
from hydracollab_env.reward.credit import value
from hydracollab_env.reward.dataset_value import frame_values
from hydracollab_env.reward.metrics import DISTANCE_THRESHOLDS, frame_ap
from hydracollab_env.reward.scoring import in_roi


class TypeOracle:
    """Needs the env (``make_for(env, "type_oracle")``); reads its current frame."""

    name = "type_oracle"
    privileged = True

    def __init__(
        self,
        env=None,
        threshold: float = 0.3,
        iou: float = 0.7,
        gamma: float | None = None,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
        ap_value: str | None = None,
    ):
        if env is None:
            raise ValueError("type_oracle: needs env= (it scores requests on the ground truth; it is privileged)")
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        self.threshold, self.iou = float(threshold), float(iou)
        self.gamma = self.env.config.reward.gamma if gamma is None else float(gamma)
        if self.gamma < 0:
            raise ValueError(f"type_oracle gamma: must be >= 0, got {gamma}")
        self.ap_value = self.env.config.reward.ap_value if ap_value is None else ap_value
        if self.ap_value not in ("frame", "dataset"):
            raise ValueError(f"type_oracle ap_value: expected 'frame' or 'dataset', got {ap_value!r}")
        self.table = None
        if self.ap_value == "dataset":  # the reference pool at the oracle's own threshold (the uav: the mAP's)
            cfg = self.env.config
            self.table = dataset_table(dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, iou=self.iou)))
        self._link: tuple = (None, None)  # (frame key, its link): one link a frame, read by every candidate

    def frame_link(self):
        """The env's link of its current frame (None with every link effect off), computed once a frame."""
        env, state = self.env, self.env.frame_state
        key = (int(state.frame.episode_seed), int(state.frame.index))
        if self._link[0] != key:
            core = env.core
            self._link = (key, frame_link(state.perception, env.config, core.inflight[0], core.memory[0])[0])
        return self._link[1]

    def reset(self, seed: int | None = None) -> None:
        pass

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{"gamma": g} for g in ((1.0,) if quick else (0.25, 1.0, 4.0))]

    def objective(self, agent: int, obs: dict, request: np.ndarray) -> tuple[float, float]:
        """(objective, bytes) of receiver `agent` asking `request` (P, T) bool with the adaptive masks."""
        env, state = self.env, self.env.frame_state
        regions = adaptive_regions(obs, request, self.threshold)
        cfg = env.config
        rnd = make_round(state.perception, state.geometry, cfg, receivers=[agent], link=self.frame_link())
        x = exchange(rnd, request[None], regions[None])
        boxes = in_roi(x.fused[agent], state.perception, agent)
        thresholds = self.iou if cfg.metric == "iou" else DISTANCE_THRESHOLDS  # the headline: mAP on uav
        if self.table is not None:
            ap = float(frame_values([boxes], [state.ground_truth[agent]], self.table)[0])
        else:
            ap = frame_ap(boxes, state.ground_truth[agent], thresholds, cfg.metric)
        d = x.deliveries[0]
        return value(ap, d.bytes, self.gamma, cfg.reward.byte_scale), d.bytes

    def choose(self, agent: int, obs: dict) -> np.ndarray:
        """The request (P, T) bool the search above picks for receiver `agent`."""
        _, peer_av = available_types(obs)
        peer_av = peer_av & peer_mask(obs)[:, None]
        p, t = peer_av.shape
        best_req = np.zeros((p, t), dtype=bool)
        best, best_bytes = self.objective(agent, obs, best_req)

        def consider(req: np.ndarray) -> None:
            nonlocal best_req, best, best_bytes
            value, n_bytes = self.objective(agent, obs, req)
            if value > best or (value == best and n_bytes < best_bytes):
                best_req, best, best_bytes = req, value, n_bytes

        for k in range(t):  # uniform: type k from every live peer that has it
            uniform = np.zeros((p, t), dtype=bool)
            uniform[:, k] = peer_av[:, k]
            if uniform.any():
                consider(uniform)
        for slot in np.nonzero(peer_av.any(axis=1))[0]:  # greedy pass over the slots
            start = best_req
            for k in [None] + list(np.nonzero(peer_av[slot])[0]):
                req = start.copy()
                req[slot] = False
                if k is not None:
                    req[slot, k] = True
                if not np.array_equal(req, start):
                    consider(req)
        return best_req

    def action_for(self, obs: dict, request: np.ndarray) -> dict:
        """The env action of `request` (P, T) bool with the adaptive masks."""
        return action(request, adaptive_regions(obs, request, self.threshold), peer_mask(obs))

    def act_options(self, observations: dict[str, dict], option_set: str = "types") -> dict:
        """agent -> (P,) int64: the search's choice per peer slot (at most one type each) as an option of
        `option_set` (an env's ``actions="options"``); a slot that asks nothing gets "nothing"."""
        out = {}
        for i, agent in enumerate(self.env.possible_agents):
            if agent in observations:
                req = self.choose(i, observations[agent])  # (P, T) bool
                types = np.where(req.any(axis=1), req.argmax(axis=1), req.shape[1])  # T: nothing
                out[agent] = option_map("types", option_set, req.shape[1], self.threshold)[types]
        return out

    def act(self, observations: dict[str, dict]) -> dict[str, dict]:
        out = {}
        for i, agent in enumerate(self.env.possible_agents):
            if agent in observations:
                out[agent] = self.action_for(observations[agent], self.choose(i, observations[agent]))
        return out
