"""``upper_bound``: every feature type of every peer in range, in every cell, as
intermediate features (the "Upperbound" rows: early/intermediate collaboration
without any bandwidth limit)."""

from __future__ import annotations

import numpy as np

from baselines.protocol import INTERMEDIATE, RulePolicy, action, available_types, peer_mask, shape_of


class UpperBound(RulePolicy):
    name = "upper_bound"
    batched = True

    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        lead = np.shape(peer_mask(obs))[:-1]
        return action(available_types(obs)[1], np.full(lead + (p, h, w), INTERMEDIATE), peer_mask(obs))
