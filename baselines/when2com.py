"""``when2com``: When2com (Liu et al., CVPR 2020) as a rule: communicate only when
the ego's own view is insufficient, and then with a group chosen by attention.

Scores: the ego's self-score is its own confident evidence ``sum c_i``; a peer's
score is the evidence it adds where the ego is unsure, ``sum c_j (1 - c_i)``.
Attention = softmax of the scores (temperature = their mean). The ego
communicates only if some peer's attention exceeds its own, and then with every
peer whose attention is at least ``1 / (P + 1)`` (the uniform share), each sending
its fused type in every cell of its grid."""

from __future__ import annotations

import numpy as np

from baselines.protocol import (
    RulePolicy,
    action,
    available_types,
    own_maps,
    peer_mask,
    requested_confidence,
    shape_of,
    whole_grid,
)
from baselines.where2comm import fused_types
from hydracollab_env.config import V2X_TYPES


def attention(obs: dict, req: np.ndarray) -> np.ndarray:
    """(P + 1,) attention over [ego, peers]; dead peers get 0."""
    ego = own_maps(obs).max(axis=0)
    peer = requested_confidence(obs, req)
    s = np.concatenate([[ego.sum()], (peer * (1.0 - ego)[None]).sum(axis=(1, 2))])
    live = np.concatenate([[True], peer_mask(obs)])
    tau = max(float(s[live].mean()), 1e-6)
    z = np.where(live, np.exp((s - s[live].max()) / tau), 0.0)
    return z / z.sum()


class When2com(RulePolicy):
    name = "when2com"

    def __init__(self, feature_types: tuple = V2X_TYPES, seed: int | None = None):
        self.feature_types = tuple(feature_types)

    def act_one(self, obs: dict) -> dict:
        p = shape_of(obs)[0]
        req = fused_types(self.feature_types, available_types(obs)[1])
        att = attention(obs, req)
        group = (att[1:] >= 1.0 / (p + 1)) if att[1:].max() > att[0] else np.zeros(p, dtype=bool)
        return action(req & group[:, None], whole_grid(obs, group), peer_mask(obs))
