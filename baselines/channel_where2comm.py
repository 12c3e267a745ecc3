"""``channel_where2comm``: Where2comm that backs off when the shared channel is full.

A channel-aware rule (``channel.mode = "shared"``). Each receiver asks for Where2comm's cells
(:mod:`baselines.where2comm`: the peer's fused type where its smoothed confidence is at least
lambda), with lambda raised from ``threshold`` in steps of 0.05 until its requests fit a byte
target: the bytes one cell of each type costs (``D_l · 4``) times the cells above lambda.
The target follows the channel by additive increase, multiplicative decrease (AIMD: Chiu and
Jain, *Computer Networks and ISDN Systems* 17(1), 1989; TCP's congestion control): it starts
at the whole capacity (``capacity_bytes``); a previous-frame load (the ``channel``
observation) at ``full`` or more, i.e. the scheduler had to cut, multiplies it by
``decrease``; any other frame adds ``increase`` times the receiver's equal share
(``capacity_bytes / A``), up to the capacity.
It reads only the observation and the channel's published rate. On independent links (no
``channel`` observation) it is plain Where2comm at ``threshold``.
"""

from __future__ import annotations

import numpy as np

from baselines.protocol import (
    INTERMEDIATE,
    RulePolicy,
    action,
    available_types,
    channel_load,
    peer_maps,
    peer_mask,
    threshold_points,
)
from baselines.where2comm import fused_types
from hydracollab_env.comm.geometry import feature_bytes
from hydracollab_env.config import V2X_TYPES, Config
from hydracollab_env.decision.masks import gaussian_smooth

LAMBDA_STEP = 0.05


class ChannelWhere2comm(RulePolicy):
    name = "channel_where2comm"
    batched = True
    shared_channel_only = True  # scripts/pareto.py sweeps it on a shared channel only (else it is where2comm)

    def __init__(
        self,
        threshold: float = 0.3,
        config: Config | None = None,
        decrease: float = 0.5,
        increase: float = 0.1,
        full: float = 0.99,
        feature_types: tuple = V2X_TYPES,
        seed: int | None = None,
    ):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"channel_where2comm threshold: expected [0, 1], got {threshold}")
        if not (0.0 < decrease < 1.0 and increase > 0.0 and 0.0 < full <= 1.0):
            raise ValueError(
                f"channel_where2comm: expected 0 < decrease < 1, increase > 0, 0 < full <= 1, got "
                f"{decrease}, {increase}, {full}"
            )
        self.threshold, self.decrease, self.increase, self.full = float(threshold), decrease, increase, full
        self.feature_types = tuple(feature_types)
        self.config = config  # None: independent links only (a shared channel's rate is in the config)
        if config is not None:
            self.cell_bytes = feature_bytes(config)  # (T,)
            self.capacity = float(config.channel.capacity_bytes)
            self.share = self.capacity / len(config.agents.names)
        self.lambdas = np.append(np.arange(self.threshold, 1.0, LAMBDA_STEP), np.inf)  # inf: nothing
        self.target: np.ndarray | None = None

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        return threshold_points(quick)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.target = None  # (...) bytes per receiver, set on the first frame

    def act(self, observations: dict[str, dict]) -> dict[str, dict]:
        agents = list(observations)
        batch = {k: np.stack([observations[a][k] for a in agents]) for k in observations[agents[0]]}
        out = self.act_one(batch)
        return {a: {k: v[n] for k, v in out.items()} for n, a in enumerate(agents)}

    def act_one(self, obs: dict) -> dict:
        """Observations with leading dims (..., the same every frame until ``reset``) -> actions."""
        _, peer_av = available_types(obs)
        req = fused_types(self.feature_types, peer_av)  # (..., P, T)
        conf = gaussian_smooth(np.max(np.where(req[..., None, None], peer_maps(obs), 0.0), axis=-3))  # (..., P, H, W)
        if "channel" not in obs:
            return action(req, np.where(conf >= self.threshold, INTERMEDIATE, 0), peer_mask(obs))
        if self.config is None:
            raise ValueError("channel_where2comm on a shared channel: needs the env's config (make_for(env, ...))")
        load = channel_load(obs)
        if self.target is None or self.target.shape != load.shape:
            self.target = np.full(load.shape, self.capacity)
        else:
            self.target = np.where(
                load >= self.full,
                self.target * self.decrease,
                np.minimum(self.capacity, self.target + self.increase * self.share),
            )
        per_cell = (req * self.cell_bytes).sum(axis=-1)  # (..., P) bytes of one cell of each peer's request
        lam = np.full(load.shape, self.lambdas[-1])
        for v in self.lambdas[::-1]:  # the smallest lambda whose requests fit
            fits = ((conf >= v).sum(axis=(-2, -1)) * per_cell).sum(axis=-1) <= self.target
            lam = np.where(fits, v, lam)
        return action(req, np.where(conf >= lam[..., None, None, None], INTERMEDIATE, 0), peer_mask(obs))
