"""Rule policies behind the one Policy protocol, and the registry every policy joins.

``make(name, **params)`` builds a registered policy; ``available()`` lists them.
The registry names each policy by an entry point ``"module:Class"`` and imports the
module when the policy is first asked for (the gymnasium / highway-env style), so
this package never imports ``agents``: the learned gate is one entry like any other.
``register(name, "module:Class")`` adds a policy of your own; every script also takes
``module:Class`` itself as a policy name (the module imported from the current folder or
the path), and an installed package that declares an entry point in the group
``hydracollab.policies`` (``[project.entry-points."hydracollab.policies"]``) is found
without a ``register`` call. An unknown or mistyped name is an :class:`UnknownPolicyError`
naming the closest registered names.
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np

from baselines.protocol import Policy
from hydracollab_env import plugins
from hydracollab_env.decision.layout import dims, sensor_info_shape

PLUGIN_GROUP = "hydracollab.policies"  # entry-point group of installed policy plug-ins


class UnknownPolicyError(KeyError, ValueError):
    """A policy name that is neither registered, installed as a plug-in, nor an importable
    ``module:Class``; its message names the closest registered names."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


ENTRY_POINTS: dict[str, str] = {
    "channel_where2comm": "baselines.channel_where2comm:ChannelWhere2comm",
    "csa_gate": "agents.policy:CSAGatePolicy",
    "fixed_gate": "baselines.fixed_gate:FixedGate",
    "hydracollab_rule": "baselines.hydracollab_rule:HydraCollabRule",
    "joint_oracle": "baselines.joint_oracle:JointOracle",
    "late_only": "baselines.late_only:LateOnly",
    "no_comm": "baselines.no_comm:NoComm",
    "oracle": "baselines.oracle:Oracle",
    "random_gate": "baselines.random_gate:RandomGate",
    "type_oracle": "baselines.type_oracle:TypeOracle",
    "upper_bound": "baselines.upper_bound:UpperBound",
    "when2com": "baselines.when2com:When2com",
    "where2comm": "baselines.where2comm:Where2comm",
    "where2comm_late": "baselines.where2comm_late:Where2commLate",
    "who2com": "baselines.who2com:Who2com",
}
_LOADED: dict[str, type] = {}


def register(name: str, entry_point: str | type) -> None:
    """Make a policy available as ``make(name, ...)``: ``entry_point`` is ``"module:Class"``
    (imported on first use) or the class itself. Registering a taken name is an error."""
    if isinstance(entry_point, str) and entry_point.count(":") != 1:
        raise ValueError(f"register {name!r}: entry point {entry_point!r} is not 'module:Class'")
    if name in ENTRY_POINTS or name in _LOADED:
        if ENTRY_POINTS.get(name) == entry_point or _LOADED.get(name) is entry_point:
            return
        raise ValueError(f"policy {name!r} is registered twice")
    if isinstance(entry_point, str):
        ENTRY_POINTS[name] = entry_point
    else:
        entry_point.name = name
        _LOADED[name] = entry_point


_PLUGINS_LOADED = False


def load_plugins() -> None:
    """Register every installed entry point of :data:`PLUGIN_GROUP` once (nothing is imported yet);
    a plug-in whose name is taken by another policy is skipped with a warning."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for name, value in plugins.installed(PLUGIN_GROUP):
        try:
            register(name, value)
        except ValueError as exc:
            warnings.warn(f"policy plug-in {name!r} ({value}) skipped: {exc}", stacklevel=2)


def available() -> list[str]:
    """Every registered policy name, installed plug-ins included (nothing is imported)."""
    load_plugins()
    return sorted(set(ENTRY_POINTS) | set(_LOADED))


def _load(name: str, entry: str) -> type:
    """The policy class of entry point ``"module:Class"`` (or ``"module:Class.attr"``, as entry points allow),
    checked to be a policy (a class with ``reset`` and ``act``); any failure, an import that raises
    included, is an :class:`UnknownPolicyError` naming `name`."""
    obj = plugins.load(entry, f"policy {name!r}", UnknownPolicyError)
    attrs = entry.partition(":")[2]
    if not isinstance(obj, type):
        raise UnknownPolicyError(f"policy {name!r}: {attrs!r} is not a class")
    if not (callable(getattr(obj, "reset", None)) and callable(getattr(obj, "act", None))):
        raise UnknownPolicyError(
            f"policy {name!r}: {attrs!r} is not a policy (it needs reset(seed) and act(observations))"
        )
    return obj


def resolve(name: str) -> str:
    """The registry name of `name`: a registered name or plug-in as it is, or a ``"module:Class"``
    (imported now, from the current folder or the path) registered under itself. Anything else is
    an :class:`UnknownPolicyError` naming the closest registered names."""
    if name in available():
        return name
    if plugins.is_entry_point(name):
        cls = _load(name, name)  # nothing is registered unless it loads
        register(name, name)
        _LOADED[name] = cls
        if "name" not in vars(cls):
            cls.name = name
        return name
    raise UnknownPolicyError(
        f"unknown policy {name!r}{plugins.closest(name, available())} Registered: {available()}; "
        "or give 'module:Class' of your own"
    )


def policy_class(name: str) -> type:
    """The class of policy `name` (see :func:`resolve`); an unknown name is an :class:`UnknownPolicyError`."""
    name = resolve(name)
    if name in _LOADED:
        return _LOADED[name]
    try:
        cls = _load(name, ENTRY_POINTS[name])
    except UnknownPolicyError:
        ENTRY_POINTS.pop(name, None)  # a plug-in that cannot load leaves the registry
        raise
    if "name" not in vars(cls):
        cls.name = name
    _LOADED[name] = cls
    return cls


def make(name: str, **params) -> Policy:
    """A registered policy; unknown names or parameters are errors naming them."""
    cls = policy_class(name)
    try:
        policy = cls(**params)
    except TypeError as exc:
        raise TypeError(f"policy {name!r}: bad parameters {sorted(params)} ({exc})") from exc
    policy.reset(params.get("seed"))
    return policy


def env_spec(config) -> dict:
    """The shapes a learned policy's weights must fit in an env of `config`: its types, peer slots, grid,
    preset top-k, and the sensor-report features a peer the observation gives (0 without
    ``comm.sensor_info``)."""
    p, t, h, w = dims(config)
    spec = {"n_types": t, "n_peers": p, "height": h, "width": w, "top_k": config.gate_top_k}
    spec["sensor_info"] = int(np.prod(sensor_info_shape(config)[1:])) if config.comm.sensor_info else 0
    return spec


def make_for(env, name: str, **params) -> Policy:
    """`make` with what the env tells: its feature types, its scenario and its shapes (for a
    policy that takes ``scenario`` / ``env_spec``, e.g. the learned gate: its default checkpoint
    and the checks that a checkpoint fits), and the env itself for a privileged policy (one
    whose class sets ``privileged = True``). Each is passed only where the class takes it (a
    parameter of that name, or ``**kwargs``)."""
    return _make_with(env.unwrapped.config, name, env.unwrapped, params)


def check_params(config, name: str, params: dict) -> None:
    """Build policy `name` with `params` as :func:`make_for` would in an env of `config`, so that a bad
    parameter (an unknown key, a value out of range, a checkpoint that does not fit) fails before any
    work: a TypeError, ValueError or CheckpointError naming it. A privileged policy, which needs the
    env itself, gets its parameters bound to its signature only."""
    cls = policy_class(name)
    if getattr(cls, "privileged", False):
        try:
            inspect.signature(cls).bind_partial(**params)
        except TypeError as exc:
            raise TypeError(f"policy {name!r}: bad parameters {sorted(params)} ({exc})") from None
        return
    _make_with(config, name, None, dict(params))


def _make_with(config, name: str, env, params: dict) -> Policy:
    cls = policy_class(name)
    accepts = inspect.signature(cls).parameters
    any_key = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepts.values())

    def offer(key: str, value) -> None:
        if key in accepts or any_key:
            params.setdefault(key, value)

    offer("feature_types", tuple(config.feature_types))
    if "scenario" in accepts:
        params.setdefault("scenario", config.scenario)
    if "env_spec" in accepts:  # the shapes a learned policy's weights must fit
        params.setdefault("env_spec", env_spec(config))
    if "config" in accepts:  # the env's published settings (channel rate, byte widths): no ground truth
        params.setdefault("config", config)
    if getattr(cls, "privileged", False):
        params.setdefault("env", env)
    return make(name, **params)


def parse_params(items: list) -> dict:
    """``["threshold=0.3", "type=lidar", "smooth=false"]`` -> typed dict (int, float, bool, str)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--param {item!r}: expected key=value")
        k, v = item.split("=", 1)
        low = v.lower()
        if low in ("true", "false"):
            out[k] = low == "true"
        else:
            try:
                out[k] = int(v)
            except ValueError:
                try:
                    out[k] = float(v)
                except ValueError:
                    out[k] = v
    return out


__all__ = [
    "ENTRY_POINTS",
    "PLUGIN_GROUP",
    "Policy",
    "UnknownPolicyError",
    "available",
    "check_params",
    "env_spec",
    "load_plugins",
    "make",
    "make_for",
    "parse_params",
    "policy_class",
    "register",
    "resolve",
]
