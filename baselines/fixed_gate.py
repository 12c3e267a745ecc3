"""``fixed_gate``: a fixed sensor gate (the paper's gate-type ablation, Table V).

One given feature type (``type="lidar"``, ``"radar"``, ``"lidar+radar"``, ...) is
requested from every peer that has it. The cells: ``cells="where2comm"`` (default)
by Where2comm's rule on that type's confidence map (smoothed, ``threshold`` lambda),
as intermediate features; ``cells="adaptive"`` by HydraCollab's adaptive masks
(``masks.adaptive_regions``, the cells of the rule and the learned gate), so that a
gate comparison holds the cells equal."""

from __future__ import annotations

import numpy as np

from baselines.protocol import INTERMEDIATE, RulePolicy, action, one_type_request, peer_mask, requested_confidence
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.decision.masks import adaptive_regions, where2comm_mask

CELLS = ("where2comm", "adaptive")


def gated_regions(obs: dict, req: np.ndarray, threshold: float) -> np.ndarray:
    """Where2comm cells (..., P, H, W) on each peer's requested type(s)."""
    return np.where(where2comm_mask(requested_confidence(obs, req), threshold), INTERMEDIATE, 0)


def gate_regions(obs: dict, req: np.ndarray, threshold: float, cells: str) -> np.ndarray:
    """The cells (..., P, H, W) of a gate's request: Where2comm's rule or the adaptive masks."""
    return gated_regions(obs, req, threshold) if cells == "where2comm" else adaptive_regions(obs, req, threshold)


def check_cells(policy: str, cells: str) -> str:
    if cells not in CELLS:
        raise ValueError(f"{policy} cells: expected one of {CELLS}, got {cells!r}")
    return cells


class FixedGate(RulePolicy):
    name = "fixed_gate"
    batched = True

    def __init__(
        self,
        type: str = "lidar",  # noqa: A002
        threshold: float = 0.3,
        cells: str = "where2comm",
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        if type not in feature_types:
            raise ValueError(f"fixed_gate type: {type!r} is not one of {tuple(feature_types)}")
        self.type, self.threshold, self.cells = type, float(threshold), check_cells("fixed_gate", cells)
        self.type_index = tuple(feature_types).index(type)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        """Each type on Where2comm's cells, then on the adaptive masks (beside the learned gate)."""
        return [{"type": t} for t in feature_types] + [{"type": t, "cells": "adaptive"} for t in feature_types]

    def act_one(self, obs: dict) -> dict:
        req = one_type_request(obs, np.full(np.shape(peer_mask(obs)), self.type_index))
        return action(req, gate_regions(obs, req, self.threshold, self.cells), peer_mask(obs))
