"""``no_comm``: the lower bound. Asks every peer for nothing; each agent relies on
its own sensors (the "Lowerbound" rows of the paper's tables)."""

from __future__ import annotations

import numpy as np

from .protocol import RulePolicy, action, shape_of


class NoComm(RulePolicy):
    name = "no_comm"

    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        return action(np.zeros((p, t)), np.zeros((p, h, w)), obs["peer_mask"])
