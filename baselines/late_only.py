"""``late_only``: classic late collaboration. Every peer sends its own detections
(boxes) in every cell, no features."""

from __future__ import annotations

import numpy as np

from baselines.protocol import LATE, RulePolicy, action, peer_mask, shape_of


class LateOnly(RulePolicy):
    name = "late_only"
    batched = True

    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        lead = np.shape(peer_mask(obs))[:-1]
        return action(np.zeros(lead + (p, t)), np.full(lead + (p, h, w), LATE), peer_mask(obs))
