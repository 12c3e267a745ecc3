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

- ``"span"``: every per-slot action of every rule in ``scripts/pareto.py``'s sweep (crowded roads II:
  a learner can at least reproduce any rule). An option is a request (any non-empty subset of the
  types; the types a peer lacks are dropped) and a cell rule: the adaptive masks, Where2comm's dense
  cells, Where2comm's dense cells with the peer's late boxes in every other cell (``where2comm_late``),
  each at every lambda of :data:`SPAN_LAMBDAS`, or the whole grid as features (who2com, when2com,
  upper_bound); then late boxes only, then nothing: (2^T - 1) (3 L + 1) + 2 options. Each option
  carries its own lambda (``reward.option_threshold`` is not read). Its size makes it a set to act
  and search in; its option credit costs one counterfactual row per option.

"Nothing" is always the last option. :func:`slot_actions` turns options into an action; the
credit's counterfactuals (``reward/credit.py``), the gate's policy (``agents/policy.py``) and the
envs' compact action (``actions="options"``: :func:`option_action_space`, one option per peer slot,
the set and lambda of ``reward.option_set`` / ``reward.option_threshold``; ``actions="joint"``:
:func:`joint_action_space`, one Discrete index over all slots' options) all call it.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..config import Config
from .layout import available_types, dims, peer_maps, peer_mask, shape_of
from .masks import INTERMEDIATE, LATE, NOTHING, adaptive_regions, where2comm_mask

OPTION_SETS = ("types", "modes", "span")
#: the lambdas of the "span" set: every lambda a rule of pareto's sweep uses (their grids, 0.05 .. 0.8, and
#: channel_where2comm's 0.05 steps up from them)
SPAN_LAMBDAS = tuple(round(0.05 * k, 2) for k in range(1, 20))
SPAN_KINDS = ("adaptive", "dense", "dense+late", "whole", "late", "nothing")
ACTION_MODES = ("cells", "options", "joint")  # an env's action: every cell's code (the paper's), one option
#: per slot, or one index over every slot's options together (``joint``: a Discrete for value-based methods)
MAX_JOINT = 2**62  # the most joint actions an int64 Discrete holds (O^P must stay below it)


def n_options(option_set: str, n_types: int) -> int:
    """How many options a slot has: T + 1 (``"types"``), 2 T + 2 (``"modes"``), (2^T - 1)(3 L + 1) + 2 (``"span"``)."""
    check_option_set(option_set)
    if option_set == "span":
        return len(span_table(n_types)[0])
    return n_types + 1 if option_set == "types" else 2 * n_types + 2


def option_names(option_set: str, feature_types: tuple) -> list:
    """Each option's name, in order (``lidar``, ``dense:lidar``, ``late``, ``nothing``; ``span``:
    ``adaptive@0.3:lidar``, ``dense+late@0.55:lidar+radar``, ``whole:lidar&radar``, ``late``, ``nothing``)."""
    if option_set == "span":
        subsets, kinds, lams = span_table(len(feature_types))
        out = []
        for sub, k, lam in zip(subsets, kinds, lams):
            types = "&".join(t for t, on in zip(feature_types, sub) if on)
            kind = SPAN_KINDS[k]
            out.append(
                kind if kind in ("late", "nothing") else f"{kind}{'' if kind == 'whole' else f'@{lam:g}'}:{types}"
            )
        return out
    names = list(feature_types)
    if option_set == "modes":
        names += [f"dense:{t}" for t in feature_types] + ["late"]
    return names + ["nothing"]


_SPAN: dict = {}


def span_table(n_types: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The "span" set's options: (subset (O, T) bool, kind (O,) int index of :data:`SPAN_KINDS`,
    lambda (O,) float, nan where none), subsets in bitmask order (type t is bit t), each with the
    cell rules in :data:`SPAN_KINDS` order, every lambda of :data:`SPAN_LAMBDAS`; then late, nothing."""
    if n_types not in _SPAN:
        subsets, kinds, lams = [], [], []
        cells = [(k, lam) for k in range(3) for lam in SPAN_LAMBDAS] + [(3, np.nan)]
        for mask in range(1, 2**n_types):
            sub = [(mask >> t) & 1 == 1 for t in range(n_types)]
            for k, lam in cells:
                subsets.append(sub), kinds.append(k), lams.append(lam)
        for k in (4, 5):
            subsets.append([False] * n_types), kinds.append(k), lams.append(np.nan)
        _SPAN[n_types] = (np.array(subsets, dtype=bool), np.array(kinds, dtype=np.int64), np.array(lams))
    return _SPAN[n_types]


def option_needs(option_set: str, n_types: int) -> tuple[np.ndarray, np.ndarray]:
    """(needs (O, T) bool: the types an option asks for, all of which the peer must carry for it to be
    allowed; live (O,) bool: the option needs a live slot, every option but "nothing"). A gate masks an
    option out where its slot is dead or lacks one of its types (``agents/csa_gate.mask_logits``)."""
    t = n_types
    if check_option_set(option_set) == "span":
        subsets = span_table(t)[0]
        live = np.ones(len(subsets), dtype=bool)
        live[-1] = False
        return subsets.copy(), live
    eye = np.eye(t, dtype=bool)
    blocks = [eye] if option_set == "types" else [eye, eye, np.zeros((1, t), dtype=bool)]
    needs = np.concatenate(blocks + [np.zeros((1, t), dtype=bool)])
    live = np.ones(len(needs), dtype=bool)
    live[-1] = False
    return needs, live


def check_option_set(option_set: str) -> str:
    if option_set not in OPTION_SETS:
        raise ValueError(f"option set: expected one of {OPTION_SETS}, got {option_set!r}")
    return option_set


def option_map(from_set: str, to_set: str, n_types: int, threshold: float = 0.3) -> np.ndarray:
    """(n_options(from_set),) int64: each option of `from_set` as its index in `to_set` (same name; into
    ``"span"``, a ``"types"`` / ``"modes"`` option at lambda = `threshold` is the span option of that one
    type on the adaptive masks / dense cells at that lambda); an option `to_set` lacks (dense or late into
    ``"types"``, anything out of ``"span"``) is a ValueError."""
    names = [f"t{k}" for k in range(n_types)]
    src, dst = option_names(from_set, names), option_names(to_set, names)
    if to_set == "span" and from_set != "span":
        if round(float(threshold), 2) not in SPAN_LAMBDAS:
            raise ValueError(f"option_map into 'span': lambda {threshold} is not one of its lambdas {SPAN_LAMBDAS}")
        lam = f"{round(float(threshold), 2):g}"
        src = [n if n in ("late", "nothing") else n.replace("dense:", f"dense@{lam}:") if n.startswith("dense:")
               else f"adaptive@{lam}:{n}" for n in src]  # fmt: skip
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


def joint_action_space(config: Config) -> spaces.Discrete:
    """One agent's joint action (an env's ``actions="joint"``): Discrete(O^P), the index of every slot's
    option together, slot p's option its p-th digit in base O (:func:`joint_to_options`)."""
    p, t, _, _ = dims(config)
    n_o = n_options(config.reward.option_set, t)
    if n_o**p >= MAX_JOINT:
        raise ValueError(f"actions='joint': {n_o}^{p} joint actions do not fit an int64; use actions='options'")
    return spaces.Discrete(n_o**p)


def joint_to_options(joint, n_options: int, n_slots: int) -> np.ndarray:
    """Joint indices (...) -> options (..., P) int64: slot p's option is digit p of the index in base
    `n_options` (slot 0 the least significant); the inverse of :func:`options_to_joint`."""
    radix = n_options ** np.arange(n_slots, dtype=np.int64)
    return (np.asarray(joint, dtype=np.int64)[..., None] // radix) % n_options


def options_to_joint(option, n_options: int) -> np.ndarray:
    """Options (..., P) in [0, n_options) -> their joint indices (...) int64 (:func:`joint_to_options`)."""
    option = np.asarray(option, dtype=np.int64)
    return (option * n_options ** np.arange(option.shape[-1], dtype=np.int64)).sum(axis=-1)


def allowed_options(obs: dict, option_set: str) -> np.ndarray:
    """(..., P, O) bool: which options each slot of one agent's observation (or a batch) allows: an
    option is out where its slot is dead or lacks one of its types (:func:`option_needs`; the numpy twin
    of the gate's ``agents/csa_gate.mask_logits``). "Nothing" is always allowed."""
    p, t = shape_of(obs)[:2]
    needs, needs_live = option_needs(option_set, t)
    live = peer_mask(obs)[..., None]  # (..., P, 1)
    peer_av = available_types(obs)[1][..., None, :]  # (..., P, 1, T)
    lacking = (needs & ~peer_av).any(axis=-1)  # (..., P, O)
    return ~lacking & (live | ~needs_live)


def joint_action_mask(allowed: np.ndarray) -> np.ndarray:
    """Which joint actions are allowed: (..., P, O) bool per slot's option -> (..., O^P) bool, joint j
    allowed where every slot's digit of j is (e.g. the options a peer's types permit; sb3-contrib's
    ``MaskablePPO`` takes it as ``action_masks()``)."""
    allowed = np.asarray(allowed, dtype=bool)
    n_p, n_o = allowed.shape[-2:]
    digits = joint_to_options(np.arange(n_o**n_p), n_o, n_p)  # (O^P, P)
    return allowed[..., np.arange(n_p), digits].all(axis=-1)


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
    if option_set == "span":
        return span_actions(obs, option, live, peer_av)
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


def span_actions(obs: dict, option: np.ndarray, live: np.ndarray, peer_av: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`slot_actions` of the ``"span"`` set: one pass per (cell rule, lambda) the options use."""
    h, w = shape_of(obs)[2:]
    subsets, kinds, lams = span_table(peer_av.shape[-1])
    req = subsets[option] & peer_av  # (..., P, T)
    kind, lam = kinds[option], lams[option]
    regions = np.zeros(option.shape + (h, w), dtype=np.int64)
    for k in (0, 1, 2):
        for v in np.unique(lam[kind == k]):
            sel = (kind == k) & (lam == v)  # (..., P)
            want = req & sel[..., None]
            if k == 0:
                cells = adaptive_regions(obs, want, float(v))
            else:
                conf = np.max(np.where(want[..., None, None], peer_maps(obs), 0.0), axis=-3)
                dense = where2comm_mask(conf, float(v)) & want.any(axis=-1)[..., None, None]
                cells = np.where(dense, INTERMEDIATE, LATE if k == 2 else NOTHING)
            regions = np.where(sel[..., None, None], cells, regions)
    regions = np.where(((kind == 3) & live)[..., None, None], INTERMEDIATE, regions)
    regions = np.where(((kind == 4) & live)[..., None, None], LATE, regions)
    regions = np.where((~live | (kind == 5))[..., None, None], NOTHING, regions)
    return req & (kind <= 3)[..., None], regions.astype(np.int64)
