"""How a results row names its point (policy label, parameter key, a shipped gate's short name), where
its pooled frames are kept, and its bootstrap samples read back from them."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

from ..bootstrap import EpisodeFrames, PairedBootstrap, fmt_interval

LABELS = {"no_comm": "Lowerbound (no_comm)", "upper_bound": "Upperbound (upper_bound)"}


def gate_label(param: str, untyped: str = "random") -> str:
    """A fixed or random gate's row label: ``cells=adaptive,type=lidar`` -> ``lidar (adaptive masks)``,
    ``type=radar`` -> ``radar``, ``cells=adaptive`` -> ``random (adaptive masks)``, ``-`` -> ``random``."""
    prm = dict(p.split("=", 1) for p in param.split(",") if "=" in p)
    label = prm.get("type", untyped)
    return f"{label} (adaptive masks)".strip() if prm.get("cells") == "adaptive" else label


def param_key(params: dict) -> str:
    """A point's parameters as one key, sorted by name: ``{"type": "lidar", "cells": "adaptive"}`` ->
    ``cells=adaptive,type=lidar``; ``-`` for none."""
    return ",".join(f"{k}={params[k]}" for k in sorted(params)) or "-"


def short(param: str) -> str:
    """A shipped gate (``checkpoint=checkpoints/<preset>/<name>.pt``) shows as its name; a user's gate file
    (``--gates``) as its path, so two gates of one name in two folders stay apart."""
    return ",".join(
        "checkpoint=" + Path(p[len("checkpoint=") :]).stem if p.startswith("checkpoint=checkpoints/") else p
        for p in param.split(",")
    )


INTERVAL_NOTE = (
    "95 % paired bootstrap intervals over the test episodes ({n} resamples of the episodes, within each "
    "weather where every weather has >= 2; the same draws for every method; the dataset-level AP "
    "recomputed from the pooled frames of each draw)"
)


def named_frames_path(out: Path, *names: str) -> Path:
    """Where the pooled frames of a run named by its labels are kept (``names`` joined by ``__``; a
    space, ``/``, ``>`` or ``=`` in a label does not reach the file name)."""
    safe = ("__".join(names)).replace(" ", "_").replace("/", "_").replace(">", "").replace("=", "_")
    return out / "frames" / f"{safe}.npz"


def frames_path(out: Path, policy: str, param: str) -> Path:
    """Where a point's pooled frames (its bootstrap input) are kept."""
    digest = hashlib.sha1(param.encode()).hexdigest()[:16]
    return out / "frames" / f"{policy}__{digest}.npz"


class RowSamples:
    """``samples(row)``: a results row's bootstrap samples (:class:`PairedBootstrap`) from its frames
    file (``path_of(row)``), or None where the row has none (rows of a run before the frames were kept)."""

    def __init__(self, path_of: Callable, boot: PairedBootstrap):
        self.path_of, self.boot, self._cache = path_of, boot, {}

    def __call__(self, row: dict) -> dict | None:
        path = self.path_of(row)
        if path not in self._cache:
            try:
                self._cache[path] = self.boot.samples(EpisodeFrames.load(path)) if path.exists() else None
            except ValueError as exc:  # a file there that is no frames of this script's
                raise SystemExit(f"{exc}; remove it and its row of results.csv to evaluate that point again") from None
        return self._cache[path]

    def ci(self, row: dict, name: str) -> str:
        got = self(row)
        return "-" if got is None else fmt_interval(*self.boot.interval(got[name]))
