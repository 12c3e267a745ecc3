"""Plug-ins named by entry point: one way to import a user's object for every registry.

A plug-in is named ``"module:Attr"`` (or ``"module:Attr.attr"``, as entry points allow): the
module is imported from the current folder too (a user's module beside them, as ``python -m``
would find it), then the attributes are walked. Installed packages declare theirs in an
entry-point group (``[project.entry-points."hydracollab.policies"]``,
``"hydracollab.scenarios"``), listed by :func:`installed` without importing them. The policy
registry (``baselines``) and the scenario registry (:mod:`hydracollab_env.scenarios`) both
load through :func:`load`.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import inspect
import os
import sys
from importlib import metadata


def is_entry_point(name) -> bool:
    """Whether `name` has the form ``"module:Attr"`` (one colon, both sides non-empty)."""
    return isinstance(name, str) and name.count(":") == 1 and all(name.split(":"))


def import_module(module: str):
    """Import `module`, from the current folder too."""
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    return importlib.import_module(module)


def load(entry: str, what: str, error: type[Exception]):
    """The object entry point ``"module:Attr[.attr...]"`` names; any failure, an import that raises
    included, is `error` whose message opens with `what` (e.g. ``"policy 'mine'"``)."""
    module, _, attrs = entry.partition(":")
    try:
        obj = import_module(module)
    except Exception as exc:  # a user's module may raise anything on import
        raise error(f"{what}: cannot import module {module!r} ({type(exc).__name__}: {exc})") from None
    for part in attrs.split("."):
        if not hasattr(obj, part):
            raise error(f"{what}: {getattr(obj, '__name__', module)!r} has no {part!r}")
        obj = getattr(obj, part)
    return obj


def code_fingerprint(obj, base: type) -> str:
    """sha256[:16] of the source of `obj`'s classes up to `base` (a class defined in a REPL or a
    string, whose source cannot be read, stands by its qualified name): it moves when that code does."""
    parts = []
    for cls in type(obj).__mro__:
        if cls in (base, object):
            continue
        try:
            parts.append(inspect.getsource(cls))
        except (OSError, TypeError):
            parts.append(f"{cls.__module__}.{cls.__qualname__}")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def installed(group: str) -> list[tuple[str, str]]:
    """(name, ``"module:Attr"``) of every installed entry point of `group`, in metadata order (nothing imported)."""
    return [(ep.name, ep.value) for ep in metadata.entry_points(group=group)]


def closest(name, names) -> str:
    """``"; did you mean 'a' or 'b'?"`` naming the registered names closest to `name` ('' when none is close)."""
    close = difflib.get_close_matches(str(name), list(names), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
