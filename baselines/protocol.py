"""The one interface every policy implements, learned or not, and its action helpers.

A policy sees observations only (the env's observation dicts, see
``hydracollab_env.env``); a privileged policy says so in its name and docs.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from hydracollab_env.masks import INTERMEDIATE, LATE, NOTHING  # noqa: F401  (re-exported region codes)


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observations: dict[str, dict]) -> dict[str, dict]: ...


def shape_of(obs: dict) -> tuple[int, int, int, int]:
    """(P, T, H, W) of one agent's observation."""
    return obs["peers"].shape


def action(request: np.ndarray, regions: np.ndarray, peer_mask: np.ndarray) -> dict:
    """An env action from request (..., P, T) and regions (..., P, H, W); dead peer slots are cleared.
    Leading dims (none for one agent) carry over: request (..., P * T), regions (..., P, H, W)."""
    live = np.asarray(peer_mask, dtype=bool)
    req = np.asarray(request, dtype=np.int8) * live[..., None]
    reg = np.asarray(regions, dtype=np.int64) * live[..., None, None]
    return {"request": req.reshape(*req.shape[:-2], -1), "regions": reg}


def available_types(obs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(own (T,), peers (P, T)) bool: which feature types each agent carries."""
    p, t = shape_of(obs)[:2]
    av = np.asarray(obs["available"], dtype=bool).reshape(p + 1, t)
    return av[0], av[1:]


def requested_confidence(obs: dict, request: np.ndarray) -> np.ndarray:
    """(P, H, W): per peer, the max of its confidence maps over the requested types (0 where none)."""
    return np.max(np.where(request[:, :, None, None], obs["peers"], 0.0), axis=1)


def whole_grid(obs: dict, peers: np.ndarray, code: int = INTERMEDIATE) -> np.ndarray:
    """Regions (P, H, W): `code` in every cell for the peer slots where `peers` (P,) is True."""
    p, _, h, w = shape_of(obs)
    return np.broadcast_to(np.where(peers, code, 0)[:, None, None], (p, h, w)).astype(np.int64)


def one_type_request(obs: dict, type_index: np.ndarray) -> np.ndarray:
    """(P, T) request of one type per peer slot (index -1 = none); types a peer lacks are dropped."""
    p, t = shape_of(obs)[:2]
    req = np.zeros((p, t), dtype=bool)
    idx = np.asarray(type_index)
    ok = idx >= 0
    req[np.nonzero(ok)[0], idx[ok]] = True
    return req & available_types(obs)[1]


LAMBDAS_QUICK = (0.1, 0.3, 0.5, 0.7)
LAMBDAS_FULL = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


def threshold_points(quick: bool) -> list:
    """The lambda sweep of a threshold policy."""
    return [{"threshold": v} for v in (LAMBDAS_QUICK if quick else LAMBDAS_FULL)]


class RulePolicy:
    """Base of the rule policies: the same per-agent rule applied to every agent."""

    name = "rule"

    def __init__(self, feature_types: tuple | None = None, seed: int | None = None):
        """Parameterless rules take the common keywords and ignore them."""

    @classmethod
    def pareto_points(cls, feature_types: tuple, quick: bool, scenario: str = "v2xr") -> list:
        """Parameter sets `scripts/pareto.py` evaluates (one point for a fixed policy)."""
        return [{}]

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict[str, dict]) -> dict[str, dict]:
        return {agent: self.act_one(obs) for agent, obs in observations.items()}

    def act_one(self, obs: dict) -> dict:  # pragma: no cover - overridden
        raise NotImplementedError
