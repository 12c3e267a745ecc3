"""One replay env per (scenario, overrides) in a process, built on first use: every job of a study
script that runs on the same settings shares it (a Ray worker keeps its own)."""

from __future__ import annotations

import json

from ..envs.pettingzoo_env import HydraCollabEnv

_ENVS: dict = {}  # (scenario, overrides as sorted JSON) -> its env


def cached_env(scenario: str, overrides: dict) -> HydraCollabEnv:
    """The env ``parallel_env(scenario, **overrides)`` of this process, built once."""
    key = (scenario, json.dumps(overrides, sort_keys=True))
    if key not in _ENVS:
        _ENVS[key] = HydraCollabEnv(scenario, **overrides)
    return _ENVS[key]
