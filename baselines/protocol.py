"""The one interface every policy implements, learned or not, and its action helpers.

A policy sees observations only (the env's observation dicts, see
``hydracollab_env.envs.pettingzoo_env``); a privileged policy says so in its name and docs and sets
``privileged = True`` (it then gets ``env=`` and is drawn apart, off the deployable front).
docs/policies.md ("Your own policy") documents the protocol in full: ``reset``, ``act``, the
optional batched ``act_batch`` and ``pareto_points``, the observation keys and the action
layout.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from hydracollab_env.decision.layout import (  # noqa: F401  (re-exported: what policies read)
    available_types,
    budget,
    channel_load,
    own_maps,
    peer_maps,
    peer_mask,
    shape_of,
)
from hydracollab_env.decision.masks import INTERMEDIATE, LATE, NOTHING  # noqa: F401  (re-exported region codes)


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, observations: dict[str, dict]) -> dict[str, dict]: ...


def action(request: np.ndarray, regions: np.ndarray, live_slots: np.ndarray) -> dict:
    """An env action from request (..., P, T) and regions (..., P, H, W); dead peer slots are cleared.
    Leading dims (none for one agent) carry over: request (..., P * T), regions (..., P, H, W)."""
    live = np.asarray(live_slots, dtype=bool)
    req = np.asarray(request, dtype=np.int8) * live[..., None]
    reg = np.asarray(regions, dtype=np.int64) * live[..., None, None]
    return {"request": req.reshape(*req.shape[:-2], -1), "regions": reg}


def requested_confidence(obs: dict, request: np.ndarray) -> np.ndarray:
    """(..., P, H, W): per peer, the max of its confidence maps over the requested types (0 where none)."""
    return np.max(np.where(request[..., None, None], peer_maps(obs), 0.0), axis=-3)


def whole_grid(obs: dict, peers: np.ndarray, code: int = INTERMEDIATE) -> np.ndarray:
    """Regions (..., P, H, W): `code` in every cell for the peer slots where `peers` (..., P) is True."""
    h, w = shape_of(obs)[2:]
    cells = np.where(peers, code, 0)[..., None, None]
    return np.broadcast_to(cells, cells.shape[:-2] + (h, w)).astype(np.int64)


def one_type_request(obs: dict, type_index: np.ndarray) -> np.ndarray:
    """(..., P, T) request of one type per peer slot (index -1 = none); types a peer lacks are dropped."""
    t = shape_of(obs)[1]
    idx = np.asarray(type_index)[..., None]
    return (idx == np.arange(t)) & available_types(obs)[1]


LAMBDAS_QUICK = (0.1, 0.3, 0.5, 0.7)
LAMBDAS_FULL = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)


def threshold_points(quick: bool) -> list:
    """The lambda sweep of a threshold policy."""
    return [{"threshold": v} for v in (LAMBDAS_QUICK if quick else LAMBDAS_FULL)]


class RulePolicy:
    """Base of the rule policies: the same per-agent rule applied to every agent.

    ``act`` is the one-agent dict API. A rule whose ``act_one`` is written over leading
    dims sets ``batched = True``: ``act_batch`` then runs it once on a whole batch of
    observations (e.g. a vector env's (B, A, ...) arrays); other rules (random draws
    in agent order, per-agent scores) loop over the batch there.
    """

    name = "rule"
    batched = False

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

    def act_batch(self, obs: dict) -> dict:
        """Actions {"request": (..., P * T), "regions": (..., P, H, W)} of a batch of observations
        (arrays with leading dims ``...``, as ``vector_env`` gives them)."""
        if self.batched:
            return self.act_one(obs)
        lead = np.shape(peer_maps(obs))[:-4]
        acts = [self.act_one({k: v[i] for k, v in obs.items()}) for i in np.ndindex(*lead)]
        return {k: np.stack([a[k] for a in acts]).reshape(*lead, *acts[0][k].shape) for k in ("request", "regions")}

    def act_one(self, obs: dict) -> dict:  # pragma: no cover - overridden
        raise NotImplementedError
