"""``fixed_gate``: a fixed sensor gate (the paper's gate-type ablation, Table V).

One given feature type (``type="lidar"``, ``"radar"``, ``"lidar+radar"``, ...) is
requested from every peer that has it; the cells are chosen by Where2comm's rule
on that type's confidence map (smoothed, ``threshold`` lambda), as intermediate
features."""

from __future__ import annotations

import numpy as np

from hydracollab_env.config import V2X_TYPES
from hydracollab_env.masks import where2comm_mask

from .protocol import INTERMEDIATE, RulePolicy, action, one_type_request, requested_confidence


def gated_regions(obs: dict, req: np.ndarray, threshold: float) -> np.ndarray:
    """Where2comm cells (P, H, W) on each peer's requested type(s)."""
    return np.where(where2comm_mask(requested_confidence(obs, req), threshold), INTERMEDIATE, 0)


class FixedGate(RulePolicy):
    name = "fixed_gate"
    batched = True

    def __init__(
        self, type: str = "lidar", threshold: float = 0.3, feature_types: tuple = V2X_TYPES, seed: int | None = None
    ):  # noqa: A002
        if type not in feature_types:
            raise ValueError(f"fixed_gate type: {type!r} is not one of {tuple(feature_types)}")
        self.type, self.threshold = type, float(threshold)
        self.type_index = tuple(feature_types).index(type)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{"type": t} for t in feature_types]

    def act_one(self, obs: dict) -> dict:
        req = one_type_request(obs, np.full(np.shape(obs["peer_mask"]), self.type_index))
        return action(req, gated_regions(obs, req, self.threshold), obs["peer_mask"])
