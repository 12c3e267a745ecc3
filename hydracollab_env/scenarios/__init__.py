"""Layer 1, scenarios: registered scenarios (the presets are some; users add theirs by name, object or
entry point) and a scenario's validated config (:func:`make_config`).

    from hydracollab_env.scenarios import Scenario, register
    register(Scenario("my_dense", base="v2xr", overrides={"scene": {"vehicles_count": 40}}))
    env = hydracollab_env.parallel_env("my_dense")
"""

from __future__ import annotations

from . import presets
from .make import checked_config, make_config
from .presets import PAPER_PRESETS, PRESETS
from .registry import (
    PLUGIN_GROUP,
    Scenario,
    available,
    get,
    is_registered,
    on_register,
    plugin_names,
    register,
    registered,
)

__all__ = [
    "PAPER_PRESETS",
    "PLUGIN_GROUP",
    "PRESETS",
    "Scenario",
    "available",
    "checked_config",
    "get",
    "is_registered",
    "make_config",
    "on_register",
    "plugin_names",
    "presets",
    "register",
    "registered",
]
