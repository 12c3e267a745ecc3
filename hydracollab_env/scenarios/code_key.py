"""The key of a user's code in a config: what the scene bank and the stored perception add to their
keys, so that editing a user's scenario or road rebuilds what it shapes and never serves stale frames."""

from __future__ import annotations

import hashlib

from ..config import Config
from .presets import PRESETS
from .registry import get, is_registered
from .roads import BUILT_IN_ROADS, road_of


def user_code_key(config: Config) -> str:
    """sha256[:16] of the fingerprints of `config`'s scenario and road where they are a user's
    (``Scenario.fingerprint``, ``Road.fingerprint``); '' when both are built in (their code is
    the package's, keyed by its own modules), so the presets' caches keep their names."""
    parts = []
    if config.scenario not in PRESETS and is_registered(config.scenario):
        parts.append("scenario " + get(config.scenario).fingerprint())
    if config.scene.road not in BUILT_IN_ROADS:
        parts.append("road " + road_of(config.scene.road).fingerprint())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16] if parts else ""


def with_user_code(key: str, config: Config) -> str:
    """`key` as it is for built-in code, else sha256[:16] of `key` and :func:`user_code_key`."""
    user = user_code_key(config)
    return key if not user else hashlib.sha256(f"{key} {user}".encode()).hexdigest()[:16]
