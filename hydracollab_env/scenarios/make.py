"""A scenario's validated config: :func:`make_config` lays the world version's and the caller's
overrides over the scenario's settings; :func:`checked_config` checks a config handed to an env."""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

from ..config import WORLD_VERSIONS, Config, ConfigError, apply_overrides, as_overrides, is_int, override_keys
from .registry import Scenario, get, is_registered
from .roads import road_of


def make_config(scenario: str | Scenario | type = "v2xr", /, **overrides: Any) -> Config:
    """A validated scenario (a registered name, ``"module:Class"``, or a :class:`Scenario`) with nested
    per-section overrides; ``version=N`` lays the world version's overrides (``config.WORLD_VERSIONS``)
    over the scenario first (default 1: 0.2.0's world)."""
    if "scenario" in overrides:
        raise ConfigError(
            f"config scenario: the preset is the first argument ({scenario!r}); it is not an override "
            f"(got scenario={overrides['scenario']!r}: call make_config({overrides['scenario']!r}, ...))"
        )
    found = get(scenario)
    cfg = found.config()
    if not isinstance(cfg, Config):
        raise ConfigError(f"scenario {found.name!r}: config() returned {type(cfg).__name__}, expected a Config")
    cfg = copy.deepcopy(cfg)  # a scenario may hand out one Config object each time: it is never written into
    cfg.scenario = found.name
    version = overrides.get("version", 1)  # an unknown one is refused by the overrides or validate() below
    apply_overrides(cfg, WORLD_VERSIONS.get(version, {}) if is_int(version) else {}, "")
    apply_overrides(cfg, overrides, "")
    try:
        return validated(cfg)
    except ConfigError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError, IndexError, RecursionError) as exc:
        # a value of the right kind but the wrong shape inside (a list too short, a dict of numbers)
        raise ConfigError(
            f"config: the overrides {sorted(override_keys(overrides))} do not fit the config "
            f"({type(exc).__name__}: {exc})"
        ) from None


def validated(config: Config) -> Config:
    """`config` after ``config.validate()`` and its road's checks (``scene.road`` names a road, and
    :meth:`roads.Road.check`)."""
    config.validate()
    road_of(config.scene.road).check(config)
    return config


def checked_config(config) -> Config:
    """A config handed to a constructor (``HydraCollabEnv(config=c)``, e.g. a ``dataclasses.replace`` of a
    preset's) checked as overrides are: every value against its key's type in its scenario's (a string,
    None or a list for a number, a bool for a number, are refused naming the key), then
    ``validate()`` -> the config rebuilt through :func:`make_config` (numpy scalars become the Python
    numbers they hold), equal to `config`; a :class:`ConfigError` otherwise."""
    if not isinstance(config, Config):
        raise ConfigError(f"config: expected a hydracollab Config (make_config(...)), got {type(config).__name__}")
    if not is_registered(config.scenario):  # no scenario to check its types against
        return validated(config)
    fields = {f.name: as_overrides(getattr(config, f.name)) for f in dataclasses.fields(config)}
    fields.pop("scenario")
    return make_config(config.scenario, **fields)
