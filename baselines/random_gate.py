"""``random_gate``: a uniformly random available feature type per peer and frame
(seeded), cells by Where2comm's rule on that type: the ablation's "random gate"
row, between the best and the worst fixed gate."""

from __future__ import annotations

import numpy as np

from hydracollab_env.config import V2X_TYPES

from .fixed_gate import gated_regions
from .protocol import RulePolicy, action, available_types, one_type_request


class RandomGate(RulePolicy):
    name = "random_gate"

    def __init__(self, threshold: float = 0.3, feature_types: tuple = V2X_TYPES, seed: int | None = None):
        self.threshold = float(threshold)

    def act_one(self, obs: dict) -> dict:
        _, peer_av = available_types(obs)
        u = self.rng.random(peer_av.shape)
        choice = np.where(peer_av.any(axis=1), np.argmax(np.where(peer_av, u, -1.0), axis=1), -1)
        req = one_type_request(obs, choice)
        return action(req, gated_regions(obs, req, self.threshold), obs["peer_mask"])
