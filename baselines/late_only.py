"""``late_only``: classic late collaboration. Every peer sends its own detections
(boxes) in every cell, no features."""

from __future__ import annotations

import numpy as np

from .protocol import LATE, RulePolicy, action, shape_of


class LateOnly(RulePolicy):
    name = "late_only"

    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        return action(np.zeros((p, t)), np.full((p, h, w), LATE), obs["peer_mask"])
