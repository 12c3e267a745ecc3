"""``no_comm``: the lower bound. Asks every peer for nothing; each agent relies on
its own sensors (the "Lowerbound" rows of the paper's tables)."""

from __future__ import annotations

import numpy as np

from . import register
from .protocol import RulePolicy, action, shape_of


@register("no_comm")
class NoComm(RulePolicy):
    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        return action(np.zeros((p, t)), np.zeros((p, h, w)), obs["peer_mask"])
