"""``hydracollab_rule``: HydraCollab's adaptive collaboration without learning
(section IV of the paper), with a transparent sensor gate in place of the CSA gate.

Per peer j, with lambda = ``threshold``:

- gate: among j's available types, the one whose confident cells (c^l_j >= lambda)
  where the ego is not confident carry the highest mean confidence (crisp,
  well-localised evidence the ego lacks); ties go to the type listed first;
- masks (``hydracollab_env.masks.adaptive_masks``): intermediate where both are
  confident, ``1(c_i >= lambda) * 1(c^l_j >= lambda)``; late (j's boxes) where only j
  is; nothing elsewhere; Gaussian-smoothed boundaries. c_i is the ego's own
  confidence of the same type, or its best own map where it lacks that type.
"""

from __future__ import annotations

import numpy as np

from hydracollab_env.masks import adaptive_regions

from . import register
from .protocol import RulePolicy, action, available_types, one_type_request, threshold_points
from .where2comm import V2X_TYPES


def crisp_gate(peer_conf: np.ndarray, ego_conf: np.ndarray, available: np.ndarray, threshold: float) -> np.ndarray:
    """Type index per peer (-1: none). peer_conf (P, T, H, W), ego_conf (H, W), available (P, T)."""
    useful = (peer_conf >= threshold) & (ego_conf < threshold)[None, None]
    n = useful.sum(axis=(2, 3))
    mean = np.where(n > 0, np.where(useful, peer_conf, 0.0).sum(axis=(2, 3)) / np.maximum(n, 1), 0.0)
    score = np.where(available, mean, -1.0)
    return np.where(available.any(axis=1), np.argmax(score, axis=1), -1)


@register("hydracollab_rule")
class HydraCollabRule(RulePolicy):
    def __init__(self, threshold: float = 0.3, smooth: bool = True, feature_types: tuple = V2X_TYPES, seed: int | None = None):
        self.threshold, self.smooth = float(threshold), bool(smooth)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return threshold_points(quick)

    def act_one(self, obs: dict) -> dict:
        _, peer_av = available_types(obs)
        choice = crisp_gate(obs["peers"], obs["own"].max(axis=0), peer_av & obs["peer_mask"].astype(bool)[:, None], self.threshold)
        req = one_type_request(obs, choice)
        return action(req, adaptive_regions(obs, req, self.threshold, self.smooth), obs["peer_mask"])
