"""``no_comm``: the lower bound. Asks every peer for nothing; each agent relies on
its own sensors (the "Lowerbound" rows of the paper's tables)."""

from __future__ import annotations

import numpy as np

from baselines.protocol import RulePolicy, action, peer_mask, shape_of


class NoComm(RulePolicy):
    name = "no_comm"
    batched = True

    def act_one(self, obs: dict) -> dict:
        p, t, h, w = shape_of(obs)
        lead = np.shape(peer_mask(obs))[:-1]
        return action(np.zeros(lead + (p, t)), np.zeros(lead + (p, h, w)), peer_mask(obs))
