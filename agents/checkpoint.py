"""Gate checkpoints: plain tensors and JSON metadata, loaded with ``weights_only=True``.

A checkpoint file holds ``{"format", "version", "gate_config" (JSON), "meta" (JSON),
"state_dict" (name -> tensor)}``; nothing in it can execute code on load. A
sidecar ``<name>.json`` repeats the metadata for people (command, seed, numbers).
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import torch

from hydracollab_env.atomic import atomic_write, atomic_write_text

from .csa_gate import CSAGate, GateConfig

FORMAT = "hydracollab-csa-gate"
VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, of another format or made for other spaces."""


def save(path: str | Path, model: CSAGate, meta: dict, extra: dict | None = None) -> None:
    """Atomic write of the model (and optional extra tensors, e.g. optimiser state for --resume)."""
    path = Path(path)
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "gate_config": json.dumps(model.cfg.to_dict(), sort_keys=True),
        "meta": json.dumps(meta, sort_keys=True),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    if extra:
        blob.update(extra)
    with atomic_write(path) as tmp:
        torch.save(blob, tmp)
    side = json.dumps({"gate_config": model.cfg.to_dict(), **meta}, indent=1, sort_keys=True)
    atomic_write_text(path.with_suffix(".json"), side)


def load_blob(path: str | Path) -> dict:
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {path}: no such file")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"checkpoint {path}: truncated or unreadable ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a {FORMAT} file")
    if blob.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: format version {blob.get('version')}, expected {VERSION}")
    return blob


def load(path: str | Path, expect: dict | None = None) -> tuple[CSAGate, dict]:
    """(model in eval mode, metadata). `expect` (e.g. {"n_types": 3, "n_peers": 4, ...})
    must match the checkpoint's gate config, else a CheckpointError names the field."""
    blob = load_blob(path)
    cfg = GateConfig(**json.loads(blob["gate_config"]))
    for k, v in (expect or {}).items():
        if getattr(cfg, k) != v:
            raise CheckpointError(f"checkpoint {path}: made for {k} = {getattr(cfg, k)}, this env has {v}")
    model = CSAGate(cfg)
    try:
        model.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path}: weights do not fit the gate ({exc})") from exc
    model.eval()
    return model, json.loads(blob["meta"])
