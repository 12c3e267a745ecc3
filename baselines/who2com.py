"""``who2com``: Who2com's handshake (Liu et al., ICRA 2020) as a rule.

Who2com learns a three-stage handshake: the ego broadcasts a compact query of what
it needs, each peer answers with a key, the ego picks the one peer with the best
matching score and receives its full feature map. Rule version: the query is the
ego's uncertainty map ``1 - c_i`` (best own type), a peer's key its fused-type
confidence map; the matching score is their cosine similarity over the grid. The
best-matching live peer sends its fused type in every cell of its grid."""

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


def matching_scores(obs: dict, req: np.ndarray) -> np.ndarray:
    """(P,) cosine similarity of the ego's need (1 - c_i) with each peer's requested-type confidence."""
    need = (1.0 - own_maps(obs).max(axis=0)).ravel()
    key = requested_confidence(obs, req).reshape(len(req), -1)
    denom = np.linalg.norm(key, axis=1) * np.linalg.norm(need) + 1e-9
    return np.where(peer_mask(obs), key @ need / denom, -np.inf)


class Who2com(RulePolicy):
    name = "who2com"

    def __init__(self, feature_types: tuple = V2X_TYPES, seed: int | None = None):
        self.feature_types = tuple(feature_types)

    def act_one(self, obs: dict) -> dict:
        p = shape_of(obs)[0]
        req = fused_types(self.feature_types, available_types(obs)[1])
        scores = matching_scores(obs, req)
        chosen = np.zeros(p, dtype=bool)
        if np.isfinite(scores).any():
            chosen[int(np.argmax(scores))] = True
        return action(req & chosen[:, None], whole_grid(obs, chosen), peer_mask(obs))
