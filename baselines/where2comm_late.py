"""``where2comm_late``: Where2comm's cells at a higher lambda, late boxes everywhere else.

A rule for a crowded shared channel. Each live peer sends its fused type's features in the cells
where its smoothed confidence is at least ``threshold`` (lambda', :mod:`baselines.where2comm`) and its
boxes (the paper's late stage, IV-C) in every other cell. The features go on the air first and the
late stage gets what they leave (``comm/channel.py``); a late box costs ``D_b * 4`` = 32 bytes
against ``D_l * 4`` = 256 a feature cell, so raising lambda' frees the channel for the boxes. Its
sweep is over lambda' from Where2comm's default 0.3 up, finer where a saturated channel's best
points lie (0.5 - 0.6 at 3 - 12 Mbps on ``v2xr_dense``).
"""

from __future__ import annotations

from baselines.where2comm import Where2comm
from hydracollab_env.config import V2X_TYPES

LAMBDAS_LATE_QUICK = (0.3, 0.5, 0.55, 0.6, 0.7)  # 0.55: the best point at 6 Mbps on v2xr_dense
LAMBDAS_LATE_FULL = (0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8)


class Where2commLate(Where2comm):
    name = "where2comm_late"

    def __init__(
        self,
        threshold: float = 0.5,
        smooth: bool = True,
        request: bool = False,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        super().__init__(threshold, smooth, request, late=True, feature_types=feature_types)

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return [{"threshold": v} for v in (LAMBDAS_LATE_QUICK if quick else LAMBDAS_LATE_FULL)]
