"""Scenarios as registered objects: a :class:`Scenario` names a world (its config, its Gymnasium id,
its default gate), and the registry finds one by name.

A scenario is found by its registered name (the built-in presets, :func:`register`'s), by an
installed entry point of the group ``hydracollab.scenarios``
(``[project.entry-points."hydracollab.scenarios"]``, registered under the entry point's name), or
as ``"module:Class"`` itself (imported from the current folder or the path, registered under that
string); a :class:`Scenario` object or subclass handed to an entry point is registered under its
``name``. ``Config.scenario`` is the registry name, so a worker process that imports the same
module (or has the plug-in installed) finds the same scenario again.
"""

from __future__ import annotations

import copy
import hashlib
import json
import warnings

from ..config import Config, ConfigError, apply_overrides
from ..plugins import closest, code_fingerprint, installed, is_entry_point, load

PLUGIN_GROUP = "hydracollab.scenarios"  # entry-point group of installed scenario plug-ins


class Scenario:
    """A named world. Override :meth:`config` (the scenario's settings; every field stays overridable),
    or name a registered ``base`` scenario and the nested ``overrides`` laid over its config (a
    variant, e.g. ``Scenario("v2xr_dense", base="v2xr", overrides={"agents": {"n_cav": 16}})``).

    ``gym_name``: its Gymnasium ids are ``hydracollab/<gym_name>-v1`` and ``-v2`` (default: the
    registry name; none for a ``module:Class`` name, whose colon Gymnasium reads as a module).
    ``default_gate``: the learned gate a ``csa_gate`` policy loads by default (a file or a shipped
    name; default: ``checkpoints/<name>/gamma_1.pt`` when shipped)."""

    name: str = ""
    base: str | None = None
    overrides: dict | None = None
    gym_name: str | None = None
    default_gate: str | None = None

    def __init__(
        self,
        name: str | None = None,
        base: str | None = None,
        overrides: dict | None = None,
        gym_name: str | None = None,
        default_gate: str | None = None,
    ):
        for key, value in (
            ("name", name),
            ("base", base),
            ("overrides", overrides),
            ("gym_name", gym_name),
            ("default_gate", default_gate),
        ):
            if value is not None:
                setattr(self, key, value)

    def config(self) -> Config:
        """The scenario's settings (``Config.scenario`` is set to the registry name by ``make_config``)."""
        if self.base is None:
            raise NotImplementedError(f"scenario {self.name!r}: define config() or name a base scenario")
        cfg = copy.deepcopy(get(self.base).config())  # the base may hand out one object: never written into
        apply_overrides(cfg, copy.deepcopy(self.overrides or {}), "")
        return cfg

    @property
    def road(self) -> str:
        """The road its scene runs on (``scene.road``)."""
        return self.config().scene.road

    def fingerprint(self) -> str:
        """sha256[:16] of the scenario's code (its classes' sources up to :class:`Scenario`, its base's
        fingerprint) and its settings: it changes when either does."""
        parts = [code_fingerprint(self, Scenario), get(self.base).fingerprint() if self.base is not None else ""]
        parts.append(json.dumps(self.config().to_dict(), sort_keys=True))
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


_SCENARIOS: dict[str, Scenario] = {}
_PLUGINS: dict[str, str] = {}  # installed entry points not loaded yet: name -> "module:Attr"
_LISTENERS: list = []  # called with (name, scenario) on every registration (the Gymnasium ids)
_PLUGINS_LISTED = False


def _as_scenario(obj, what: str) -> Scenario:
    if isinstance(obj, type) and issubclass(obj, Scenario):
        obj = obj()
    if not isinstance(obj, Scenario):
        raise ConfigError(f"{what}: expected a hydracollab Scenario (or subclass), got {type(obj).__name__}")
    return obj


def register(scenario: Scenario | type, name: str | None = None) -> Scenario:
    """Make `scenario` (an object or a subclass) available by `name` (default: its ``name``): the
    registered object, with ``name`` set. The same scenario registered again is a no-op; another
    under a taken name is a :class:`ConfigError`."""
    obj = _as_scenario(scenario, f"register {name or getattr(scenario, 'name', '')!r}")
    name = obj.name if name is None else name
    if not isinstance(name, str) or not name:
        raise ConfigError(f"register {obj!r}: a scenario needs a non-empty name (its `name` or register(s, name))")
    known = _SCENARIOS.get(name)
    if known is not None:
        if known is obj or (type(known) is type(obj) and _settings(known) == _settings(obj)):
            return known
        raise ConfigError(f"scenario {name!r} is registered twice ({known!r} and {obj!r})")
    if obj.name != name:
        obj = copy.copy(obj)
        obj.name = name
    _SCENARIOS[name] = obj
    for listener in _LISTENERS:
        listener(name, obj)
    return obj


def _settings(obj: Scenario) -> dict:
    return {k: v for k, v in vars(obj).items() if k != "name"}


def on_register(listener) -> None:
    """Call ``listener(name, scenario)`` for every scenario registered from now on."""
    _LISTENERS.append(listener)


def _list_plugins() -> None:
    global _PLUGINS_LISTED
    if _PLUGINS_LISTED:
        return
    _PLUGINS_LISTED = True
    for name, value in installed(PLUGIN_GROUP):
        if name in _SCENARIOS or name in _PLUGINS:
            warnings.warn(f"scenario plug-in {name!r} ({value}) skipped: the name is taken", stacklevel=2)
        else:
            _PLUGINS[name] = value


def available() -> list[str]:
    """Every registered scenario name, installed plug-ins included (nothing is imported)."""
    _list_plugins()
    return sorted(set(_SCENARIOS) | set(_PLUGINS))


def registered() -> dict[str, Scenario]:
    """The scenarios registered so far, name -> object, in registration order (plug-ins once loaded)."""
    return dict(_SCENARIOS)


def plugin_names() -> list[str]:
    """The installed scenario plug-ins' names (nothing is imported)."""
    _list_plugins()
    return sorted(_PLUGINS)


def get(scenario) -> Scenario:
    """The registered scenario of `scenario`: a name, an installed plug-in's name, ``"module:Class"``,
    or a :class:`Scenario` object or subclass (registered under its name). Anything else is a
    :class:`ConfigError` naming the closest registered names."""
    if not isinstance(scenario, str):
        return register(_as_scenario(scenario, "config scenario"))
    if scenario in _SCENARIOS:
        return _SCENARIOS[scenario]
    _list_plugins()
    # an installed plug-in (one that cannot load leaves the registry), or "module:Class" itself
    entry = _PLUGINS.pop(scenario, None) or (scenario if is_entry_point(scenario) else None)
    if entry is not None:
        what = f"scenario {scenario!r}"
        return register(_as_scenario(load(entry, what, ConfigError), what), scenario)
    raise ConfigError(
        f"config scenario: unknown scenario {scenario!r}, expected one of {tuple(available())} or 'module:Class' "
        f"of your own{closest(scenario, available())}"
    )


def is_registered(name) -> bool:
    """Whether `name` is a scenario the registry holds (or an installed plug-in's name)."""
    _list_plugins()
    return isinstance(name, str) and (name in _SCENARIOS or name in _PLUGINS)
