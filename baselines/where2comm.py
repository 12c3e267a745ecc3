"""``where2comm``: Where2comm's spatial-confidence selection (Hu et al., NeurIPS 2022).

Each peer sends, as intermediate features, the cells where its (Gaussian-smoothed,
k = 5, sigma = 1) spatial confidence is at least ``threshold`` (lambda). Where2comm
has one feature per agent, so the peer's sensors go uniformly: its fused type (the
available type built from the most sensors; every available type where no type
fuses them, e.g. one camera per type). With ``request=True`` a cell is also asked
for only where the ego's own confidence is low (Where2comm's request map 1 - c_i).
With ``late=True`` every other cell of a live slot asks for the peer's late boxes
(:mod:`baselines.where2comm_late`).
"""

from __future__ import annotations

import numpy as np

from baselines.protocol import (
    INTERMEDIATE,
    LATE,
    NOTHING,
    RulePolicy,
    action,
    available_types,
    own_maps,
    peer_mask,
    requested_confidence,
    threshold_points,
)
from hydracollab_env.config import V2X_TYPES
from hydracollab_env.decision.masks import where2comm_mask


def fused_types(feature_types: tuple, available: np.ndarray) -> np.ndarray:
    """(..., P, T) bool: per peer, its fused type, or all its types when none fuses the others."""
    parts = np.array([len(t.split("+")) for t in feature_types])
    av = np.asarray(available, dtype=bool)
    best = np.max(np.where(av, parts, 0), axis=-1, keepdims=True)  # (..., P, 1); 0 for a peer without types
    return np.where(best > 1, av & (parts == best), av)


class Where2comm(RulePolicy):
    name = "where2comm"
    batched = True

    def __init__(
        self,
        threshold: float = 0.3,
        smooth: bool = True,
        request: bool = False,
        late: bool = False,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"{self.name} threshold: expected [0, 1], got {threshold}")
        self.threshold, self.smooth, self.request = float(threshold), bool(smooth), bool(request)
        self.late = bool(late)
        self.feature_types = tuple(feature_types)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return threshold_points(quick)

    def act_one(self, obs: dict) -> dict:
        own_av, peer_av = available_types(obs)
        req = fused_types(self.feature_types, peer_av)  # (P, T)
        peer_conf = requested_confidence(obs, req)  # (P, H, W)
        ego = own_maps(obs).max(axis=-3)[..., None, :, :] if self.request else None
        mask = where2comm_mask(peer_conf, self.threshold, self.smooth, ego)
        return action(req, np.where(mask, INTERMEDIATE, LATE if self.late else NOTHING), peer_mask(obs))
