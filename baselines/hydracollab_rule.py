"""``hydracollab_rule``: HydraCollab's adaptive collaboration without learning
(section IV of the paper), with a transparent sensor gate in place of the CSA gate.

Per peer j, with lambda = ``threshold``:

- gate: among j's available types, the ``top_k`` (default 1; :func:`preset_params`
  gives the preset's ``gate_top_k``, 4 for the drones) whose confident cells
  (c^l_j >= lambda) where the ego is not confident carry the highest mean
  confidence (crisp, well-localised evidence the ego lacks); ties go to the type
  listed first;
- masks (``hydracollab_env.decision.masks.adaptive_masks``): intermediate where both are
  confident, ``1(c_i >= lambda) * 1(c^l_j >= lambda)``; late (j's boxes) where only j
  is; nothing elsewhere; Gaussian-smoothed boundaries that never drop a marked cell
  (``masks.smooth_regions``). c_i is the ego's own
  confidence of the same type, or its best own map where it lacks that type.

The ablation of the paper's Table V switches each half off: ``gate=False`` asks
for Where2comm's types (the fused one) instead, ``adaptive=False`` takes
Where2comm's cells (peer confident, smoothed) as intermediate features instead.
"""

from __future__ import annotations

import numpy as np

from baselines.fixed_gate import gated_regions
from baselines.protocol import RulePolicy, action, available_types, own_maps, peer_maps, peer_mask, threshold_points
from baselines.where2comm import fused_types
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.decision.masks import adaptive_regions
from hydracollab_env.scenarios import make_config


def crisp_gate(
    peer_conf: np.ndarray, ego_conf: np.ndarray, available: np.ndarray, threshold: float, top_k: int = 1
) -> np.ndarray:
    """(..., P, T) bool request: per peer its `top_k` best available types by the crisp score.
    peer_conf (..., P, T, H, W), ego_conf (..., H, W), available (..., P, T)."""
    useful = (peer_conf >= threshold) & (ego_conf < threshold)[..., None, None, :, :]
    n = useful.sum(axis=(-2, -1))
    mean = np.where(n > 0, np.where(useful, peer_conf, 0.0).sum(axis=(-2, -1)) / np.maximum(n, 1), 0.0)
    score = np.where(available, mean, -1.0)
    best = np.argsort(-score, axis=-1, kind="stable")[..., :top_k]  # stable: ties to the type listed first
    req = np.zeros(available.shape, dtype=bool)
    np.put_along_axis(req, best, True, axis=-1)
    return req & available


def preset_params(scenario: str) -> dict:
    """The rule's parameters that a preset fixes: its gate top-k where above 1."""
    k = make_config(scenario).gate_top_k
    return {"top_k": k} if k > 1 else {}


class HydraCollabRule(RulePolicy):
    name = "hydracollab_rule"
    batched = True

    def __init__(
        self,
        threshold: float = 0.3,
        smooth: bool = True,
        top_k: int = 1,
        gate: bool = True,
        adaptive: bool = True,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        if not 1 <= int(top_k) <= len(feature_types):
            raise ValueError(
                f"hydracollab_rule top_k: expected 1..{len(feature_types)} (the feature types), got {top_k}"
            )
        self.threshold, self.smooth, self.top_k = float(threshold), bool(smooth), int(top_k)
        self.gate, self.adaptive = bool(gate), bool(adaptive)
        self.feature_types = tuple(feature_types)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{**p, **preset_params(scenario)} for p in threshold_points(quick)]

    def act_one(self, obs: dict) -> dict:
        _, peer_av = available_types(obs)
        live_av = peer_av & peer_mask(obs)[..., None]
        if self.gate:
            req = crisp_gate(peer_maps(obs), own_maps(obs).max(axis=-3), live_av, self.threshold, self.top_k)
        else:
            req = fused_types(self.feature_types, live_av)
        regions = (
            adaptive_regions(obs, req, self.threshold, self.smooth)
            if self.adaptive
            else gated_regions(obs, req, self.threshold)
        )
        return action(req, regions, peer_mask(obs))
