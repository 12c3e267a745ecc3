"""``random_gate``: a uniformly random available feature type per peer and frame
(seeded), cells by Where2comm's rule on that type (``cells="where2comm"``, default)
or by the adaptive masks (``cells="adaptive"``, beside the learned gate): the
ablation's "random gate" row, between the best and the worst fixed gate."""

from __future__ import annotations

import numpy as np

from baselines.fixed_gate import check_cells, gate_regions
from baselines.protocol import RulePolicy, action, available_types, one_type_request, peer_mask
from hydracollab_env.config import V2X_TYPES


class RandomGate(RulePolicy):
    name = "random_gate"

    def __init__(
        self,
        threshold: float = 0.3,
        cells: str = "where2comm",
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        self.threshold, self.cells = float(threshold), check_cells("random_gate", cells)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{}, {"cells": "adaptive"}]

    def act_one(self, obs: dict) -> dict:
        _, peer_av = available_types(obs)
        u = self.rng.random(peer_av.shape)
        choice = np.where(peer_av.any(axis=1), np.argmax(np.where(peer_av, u, -1.0), axis=1), -1)
        req = one_type_request(obs, choice)
        return action(req, gate_regions(obs, req, self.threshold, self.cells), peer_mask(obs))
