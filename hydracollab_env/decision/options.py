"""The options a gate picks per peer slot, and the request and cells each one stands for.

Two option sets (``reward.option_set``; a gate's ``GateConfig.options``):

- ``"types"``: the paper's gate (section IV-B: "the gate decides which feature types to request"):
  option t < T asks slot p for feature type t on the adaptive masks (IV-C: intermediate where
  both agents are confident, late where only the peer is; :func:`masks.adaptive_regions`);
  option T asks for nothing. T + 1 options.
- ``"modes"``: a gate that also picks the collaboration mode per peer: the T adaptive options,
  then type t on Where2comm's dense cells (intermediate features wherever the peer is confident,
  no late boxes; :func:`masks.where2comm_mask`), then late boxes only (the peer's boxes in every
  cell, no features), then nothing. 2 T + 2 options.

"Nothing" is always the last option. :func:`slot_actions` turns options into an action; the
credit's counterfactuals (``reward/credit.py``), the gate's policy (``agents/policy.py``) and the
envs' compact action (``actions="options"``: :func:`option_action_space`, one option per peer slot,
the set and lambda of ``reward.option_set`` / ``reward.option_threshold``) all call it.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..config import Config
from .layout import available_types, dims, peer_maps, peer_mask, shape_of
from .masks import INTERMEDIATE, LATE, NOTHING, adaptive_regions, where2comm_mask

OPTION_SETS = ("types", "modes")
ACTION_MODES = ("cells", "options")  # an env's action: every cell's code (the paper's), or one option per slot


def n_options(option_set: str, n_types: int) -> int:
    """How many options a slot has: T + 1 (``"types"``) or 2 T + 2 (``"modes"``)."""
    check_option_set(option_set)
    return n_types + 1 if option_set == "types" else 2 * n_types + 2


def option_names(option_set: str, feature_types: tuple) -> list:
    """Each option's name, in order (``lidar``, ``dense:lidar``, ``late``, ``nothing``)."""
    names = list(feature_types)
    if option_set == "modes":
        names += [f"dense:{t}" for t in feature_types] + ["late"]
    return names + ["nothing"]


def check_option_set(option_set: str) -> str:
    if option_set not in OPTION_SETS:
        raise ValueError(f"option set: expected one of {OPTION_SETS}, got {option_set!r}")
    return option_set


def option_map(from_set: str, to_set: str, n_types: int) -> np.ndarray:
    """(n_options(from_set),) int64: each option of `from_set` as its index in `to_set` (same name);
    an option `to_set` lacks (dense or late into ``"types"``) is a ValueError."""
    names = [f"t{k}" for k in range(n_types)]
    src, dst = option_names(from_set, names), option_names(to_set, names)
    missing = [n for n in src if n not in dst]
    if missing:
        raise ValueError(f"options {missing} of the {from_set!r} set have no counterpart in the {to_set!r} set")
    return np.array([dst.index(n) for n in src], dtype=np.int64)


def check_action_mode(actions: str) -> str:
    if actions not in ACTION_MODES:
        raise ValueError(f"actions: expected one of {ACTION_MODES}, got {actions!r}")
    return actions


def option_action_space(config: Config) -> spaces.MultiDiscrete:
    """One agent's compact action (an env's ``actions="options"``): MultiDiscrete (P,) of
    ``n_options(reward.option_set, T)`` each, the option of every peer slot (order: :func:`option_names`;
    "nothing" last). The one space not declared in ``layout.py``: the option count is this module's."""
    p, t, _, _ = dims(config)
    return spaces.MultiDiscrete(np.full(p, n_options(config.reward.option_set, t), dtype=np.int64))


def slot_actions(obs: dict, option: np.ndarray, option_set: str, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(request (..., P, T) bool, regions (..., P, H, W) int64) of one option per slot (`option`
    (..., P) int, see the module docstring) for one agent's observation or a batch (leading dims
    ``...``), the masks at lambda = `threshold`. A type the peer lacks, or an empty slot, asks for
    nothing; batched, no loop over samples."""
    p, t, h, w = shape_of(obs)
    option = np.asarray(option, dtype=np.int64)
    n_o = n_options(option_set, t)
    if option.shape[-1:] != (p,) or option.min(initial=0) < 0 or option.max(initial=0) >= n_o:
        raise ValueError(f"slot_actions: expected options (..., {p}) in [0, {n_o}), got shape {option.shape}")
    live = peer_mask(obs)
    peer_av = available_types(obs)[1] & live[..., None]
    # 0 adaptive, 1 dense, 2 late, 3 nothing
    kind = np.where(option < t, 0, np.where(option < 2 * t, 1, option - 2 * t + 2) if option_set == "modes" else 3)
    onehot = (option % t)[..., None] == np.arange(t)  # (..., P, T)
    adaptive = onehot & (kind == 0)[..., None] & peer_av
    dense = onehot & (kind == 1)[..., None] & peer_av
    regions = np.zeros(option.shape + (h, w), dtype=np.int64)
    if adaptive.any():
        regions = adaptive_regions(obs, adaptive, threshold)  # NOTHING where a slot asks nothing adaptive
    if dense.any():
        conf = np.max(np.where(dense[..., None, None], peer_maps(obs), 0.0), axis=-3)  # (..., P, H, W)
        dense_cells = where2comm_mask(conf, threshold) & dense.any(axis=-1)[..., None, None]
        regions = np.where(dense_cells, INTERMEDIATE, regions)
    late = (kind == 2) & live
    regions = np.where(late[..., None, None], LATE, regions)
    regions = np.where((kind == 3)[..., None, None], NOTHING, regions)
    return adaptive | dense, regions.astype(np.int64)
