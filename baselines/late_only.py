"""``late_only``: classic late collaboration. Every peer sends its own detections
(boxes) in every cell, no features."""

from __future__ import annotations

import numpy as np

from . import register
from .protocol import LATE, RulePolicy, action, shape_of


@register("late_only")
class LateOnly(RulePolicy):
    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        return action(np.zeros((p, t)), np.full((p, h, w), LATE), obs["peer_mask"])
