"""Rule policies behind the one Policy protocol, and the registry every policy joins.

``make(name, **params)`` builds a registered policy; ``available()`` lists them.
Every module of this package registers its policy on import; learned policies
(``agents``) register themselves the same way.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable

from .protocol import Policy

_REGISTRY: dict[str, Callable[..., Policy]] = {}
_NOT_POLICIES = {"protocol"}


def register(name: str) -> Callable:
    """Class decorator: make the policy available as ``make(name, ...)``."""

    def deco(cls):
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"policy {name!r} is registered twice")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def _load_all() -> None:
    for mod in pkgutil.iter_modules(__path__):
        if mod.name not in _NOT_POLICIES:
            importlib.import_module(f"{__name__}.{mod.name}")
    try:  # the learned gate, when it is installed
        importlib.import_module("agents.policy")
    except ModuleNotFoundError as exc:
        if exc.name not in ("agents", "agents.policy"):
            raise


def available() -> list[str]:
    _load_all()
    return sorted(_REGISTRY)


def make(name: str, **params) -> Policy:
    """A registered policy; unknown names or parameters are errors naming them."""
    cls = policy_class(name)
    try:
        policy = cls(**params)
    except TypeError as exc:
        raise TypeError(f"policy {name!r}: bad parameters {sorted(params)} ({exc})") from exc
    policy.reset(params.get("seed"))
    return policy


def policy_class(name: str) -> type:
    """The class registered under `name`; an unknown name is an error listing the known ones."""
    _load_all()
    if name not in _REGISTRY:
        raise KeyError(f"unknown policy {name!r}; available: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def make_for(env, name: str, **params) -> Policy:
    """`make` with what the env tells: its feature types, and the env itself for a
    privileged policy (one whose class sets ``privileged = True``)."""
    cls = policy_class(name)
    params.setdefault("feature_types", tuple(env.unwrapped.config.feature_types))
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


__all__ = ["Policy", "available", "make", "make_for", "parse_params", "policy_class", "register"]
