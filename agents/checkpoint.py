"""Gate checkpoints: plain tensors and JSON metadata, loaded with ``weights_only=True``.

A checkpoint file holds ``{"format", "version", "gate_config" (JSON), "meta" (JSON),
"state_dict" (name -> tensor)}``; nothing in it can execute code on load. A
sidecar ``<name>.json`` repeats the metadata for people (command, seed, numbers).

Shipped gates are package data: ``agents/checkpoints/<preset>/<name>.pt``, named by
their path inside the ``agents`` package (``checkpoints/v2xr/gamma_1.pt``) and found
with ``importlib.resources``, so they load the same from a source tree or a plain
``pip install .``. ``checkpoints/<preset>/gamma_1.pt`` is each preset's default gate.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zipfile
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from agents.csa_gate import CSAGate, GateConfig
from hydracollab_env import scenarios
from hydracollab_env.atomic import atomic_write, atomic_write_text
from hydracollab_env.decision.options import OPTION_SETS

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

FORMAT = "hydracollab-csa-gate"
VERSION = 3  # 3: options ("types" | "modes") and link inputs in the gate config (2: the paper's gate, loads as is)
READABLE = (2, 3)  # versions that load (1: average-pooled; those gates must be retrained)
SHIPPED = "checkpoints"  # folder of the shipped gates inside the agents package
DEFAULT_GATE = "gamma_1.pt"  # each preset's default shipped gate


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, of another format or made for other spaces."""


def is_lambda(value) -> bool:
    """`value` a real number (not a bool) in [0, 1]: a mask threshold lambda (NaN and inf are not)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 <= value <= 1.0


def weights_digest(state: dict) -> str:
    """SHA-256 of a state dict's names, dtypes, shapes and bytes, in name order (dense tensors)."""
    h = hashlib.sha256()
    for k in sorted(state):
        v = state[k].detach().cpu().contiguous()
        h.update(f"{k}|{v.dtype}|{tuple(v.shape)}|".encode())
        h.update(v.numpy().tobytes())
    return h.hexdigest()


def save(path: str | Path, model: CSAGate, meta: dict, extra: dict | None = None) -> None:
    """Atomic write of the model (and optional extra tensors, e.g. optimiser state for --resume); the
    blob and the sidecar carry the weights' :func:`weights_digest`, checked on load."""
    path = Path(path)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    digest = weights_digest(state)
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "gate_config": json.dumps(model.cfg.to_dict(), sort_keys=True),
        "meta": json.dumps(meta, sort_keys=True),
        "state_dict": state,
        "weights_sha256": digest,
    }
    if extra:
        blob.update(extra)
    with atomic_write(path) as tmp:
        torch.save(blob, tmp)
    side = json.dumps({"gate_config": model.cfg.to_dict(), **meta, "weights_sha256": digest}, indent=1, sort_keys=True)
    atomic_write_text(path.with_suffix(".json"), side)


def sidecar(checkpoint: str | Path) -> dict | None:
    """The sidecar ``<name>.json`` of a checkpoint file (next to the file a link points to) or of a
    shipped gate, or None where there is none (or it is not a JSON object). A file never takes a
    shipped gate's sidecar: ``./checkpoints/v2xr/gamma_1.pt`` is the user's own."""
    path = Path(checkpoint)
    try:
        if path.is_file():
            ref = path.resolve().with_suffix(".json")
            if not ref.is_file():
                return None
        else:
            ref = resolve(path.with_suffix(".json"))
        data = json.loads(ref.read_text())
    except (CheckpointError, OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def is_digest(value) -> bool:
    """A sha256 hex digest (64 lowercase hex characters)."""
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def shipped_gates(scenario: str) -> list[str]:
    """Names of the gates shipped for `scenario`, sorted: ``checkpoints/<scenario>/<name>.pt``."""
    folder = resources.files(__package__).joinpath(SHIPPED, scenario)
    if not folder.is_dir():
        return []
    return sorted(f"{SHIPPED}/{scenario}/{f.name}" for f in folder.iterdir() if f.name.endswith(".pt"))


def default_gate(scenario: str) -> str:
    """`scenario`'s default gate: its own ``default_gate`` (a registered scenario's, a file or a shipped
    name), else its shipped ``checkpoints/<scenario>/gamma_1.pt``; a CheckpointError naming what is shipped."""
    own = scenarios.get(scenario).default_gate if scenarios.is_registered(scenario) else None
    if own is not None:
        return str(own)
    name = f"{SHIPPED}/{scenario}/{DEFAULT_GATE}"
    if name not in shipped_gates(scenario):
        raise CheckpointError(f"no default gate {name} shipped for scenario {scenario!r}: {shipped_gates(scenario)}")
    return name


def resolve(checkpoint: str | Path) -> Path | Traversable:
    """The file of `checkpoint`: a path as given when it is a file, else the shipped gate of that
    name (``checkpoints/<preset>/<name>.pt``); a CheckpointError when it is neither."""
    path = Path(checkpoint)
    if path.is_file():
        return path
    if not path.is_absolute() and path.parts and path.parts[0] == SHIPPED:
        ref = resources.files(__package__).joinpath(*path.parts)
        if ref.is_file():
            return ref
    raise CheckpointError(f"checkpoint {path}: no such file (nor a shipped gate, e.g. {SHIPPED}/v2xr/{DEFAULT_GATE})")


def load_blob(checkpoint: str | Path) -> dict:
    """The checked contents of a checkpoint file or shipped gate (see :func:`resolve`)."""
    path, ref = Path(checkpoint), resolve(checkpoint)
    try:
        with resources.as_file(ref) as file:
            blob = torch.load(file, map_location="cpu", weights_only=True)
    except (
        RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, pickle.UnpicklingError, IndexError, KeyError,
        TypeError, AttributeError,
    ) as exc:  # a file that is no checkpoint (e.g. text) fails inside the unpickler with any of these  # fmt: skip
        raise CheckpointError(f"checkpoint {path}: truncated or unreadable ({exc.__class__.__name__}: {exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a {FORMAT} file")
    if blob.get("version") not in READABLE:
        raise CheckpointError(
            f"checkpoint {path}: format version {blob.get('version')}, expected one of {READABLE}"
            + (" (a version-1 gate average-pools its decision network: retrain it)" if blob.get("version") == 1 else "")
        )
    return blob


#: the largest gate a checkpoint may describe (checked before anything is built from its JSON)
SIZE_BOUNDS = {"n_types": 16, "n_peers": 32, "height": 1024, "width": 1024, "channels": 256, "heads": 64, "hidden": 256}


def gate_config(blob: dict, path) -> GateConfig:
    """The checkpoint's gate config, checked: JSON, known keys, integer sizes within
    :data:`SIZE_BOUNDS`, and GateConfig's own rules; else a CheckpointError naming the field."""
    try:
        raw = json.loads(blob["gate_config"])
    except (KeyError, TypeError, json.JSONDecodeError, RecursionError) as exc:
        raise CheckpointError(f"checkpoint {path}: gate_config is missing or not JSON ({exc})") from None
    fields = set(GateConfig.__dataclass_fields__)
    if not isinstance(raw, dict) or set(raw) - fields:
        unknown = sorted(set(raw) - fields) if isinstance(raw, dict) else raw
        raise CheckpointError(f"checkpoint {path}: gate_config has unknown keys {unknown}; expected {sorted(fields)}")
    for k, v in raw.items():
        if k == "options" and v in OPTION_SETS or k == "link" and isinstance(v, bool):
            continue
        if k == "sensor_info" and isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= SIZE_BOUNDS.get(k, 64):
            continue
        if k in ("options", "link"):
            raise CheckpointError(f"checkpoint {path}: gate_config {k} = {v!r}, expected one of {OPTION_SETS} / a bool")
        if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= SIZE_BOUNDS.get(k, 64):
            raise CheckpointError(
                f"checkpoint {path}: gate_config {k} = {v!r}, expected an int in 1..{SIZE_BOUNDS.get(k, 64)}"
            )
    try:
        return GateConfig(**raw).validate()
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path}: {exc}") from None


def load(path: str | Path, expect: dict | None = None) -> tuple[CSAGate, dict]:
    """(model in eval mode, metadata). `expect` (e.g. {"n_types": 3, "n_peers": 4, ...})
    must match the checkpoint's gate config, else a CheckpointError names the field. The
    config is checked before the model is built, and the weights (shapes, finite values)
    before they are loaded."""
    blob = load_blob(path)
    cfg = gate_config(blob, path)
    for k, v in (expect or {}).items():
        if getattr(cfg, k) != v:
            raise CheckpointError(f"checkpoint {path}: made for {k} = {getattr(cfg, k)}, this env has {v}")
    try:
        meta = json.loads(blob["meta"])
    except (KeyError, TypeError, json.JSONDecodeError, RecursionError) as exc:
        raise CheckpointError(f"checkpoint {path}: meta is missing or not JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"checkpoint {path}: meta is {type(meta).__name__}, expected a JSON object")
    threshold = meta.get("threshold", 0.3)
    if not is_lambda(threshold):
        raise CheckpointError(
            f"checkpoint {path}: meta threshold = {threshold!r}, expected the masks' lambda in [0, 1]"
        )
    model = CSAGate(cfg)
    state = blob.get("state_dict")
    want = model.state_dict()
    if not isinstance(state, dict) or set(state) != set(want):
        raise CheckpointError(f"checkpoint {path}: weights do not fit the gate (their names differ)")
    for k, v in state.items():
        if not isinstance(v, torch.Tensor) or v.shape != want[k].shape:
            raise CheckpointError(
                f"checkpoint {path}: weight {k} has shape {getattr(v, 'shape', None)}, expected {tuple(want[k].shape)}"
            )
        if v.layout != torch.strided or v.dtype != want[k].dtype:
            raise CheckpointError(
                f"checkpoint {path}: weight {k} is a {v.layout} {v.dtype} tensor, expected a dense {want[k].dtype} one"
            )
        if not torch.isfinite(v).all():
            raise CheckpointError(f"checkpoint {path}: weight {k} holds NaN or inf")
    digest = weights_digest(state)
    side = sidecar(path)
    recorded = [("the file", blob["weights_sha256"])] if "weights_sha256" in blob else []
    if blob.get("version", 0) >= 3 and not recorded:  # version 3 always records it: a deleted hash is an alteration
        raise CheckpointError(f"checkpoint {path}: no weights_sha256 in a version-{blob['version']} file (altered)")
    if side is not None and "weights_sha256" in side:
        recorded.append(("its sidecar", side["weights_sha256"]))
    for where, stored in recorded:
        if not is_digest(stored):
            raise CheckpointError(
                f"checkpoint {path}: the content hash in {where} is {str(stored)[:20]!r}, not a sha256"
            )
        if stored != digest:
            raise CheckpointError(
                f"checkpoint {path}: weights differ from the content hash in {where} (corrupted or altered: "
                f"sha256 {digest[:12]}..., recorded {str(stored)[:12]}...)"
            )
    model.load_state_dict(state)
    model.eval()
    return model, meta
