"""Reward terms of a user's: ``reward.terms = {"name": "module:function"}`` adds ``reward_<name>`` to
every agent's reward (after the built-in terms, in the order given) and to its info.

A term is a function of the documented per-agent quantities it names as parameters
(:data:`QUANTITIES`, each a (B, A) float64 array over scenes and agents, before ``reward.team``
averages the terms of a scene), returning an array that broadcasts to (B, A)::

    def late_penalty(bytes_late, n_det):           # in mymod.py
        return -0.01 * (bytes_late > 0) * (n_det == 0)

    env = hc.parallel_env("v2xr", reward={"terms": {"late": "mymod:late_penalty"}})

The option and peer credit score each counterfactual row by the reward's AP term and by every
user term that reads only ``reward_ap`` (the rows know their AP and nothing else an agent's frame
has: a term reading other quantities is refused with the credit, naming it).
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass

import numpy as np

from ..config import Config, ConfigError
from ..plugins import is_entry_point, load

#: quantity -> what it holds, per agent of a frame: what a user's term may read by name
QUANTITIES = {
    "reward_ap": "the reward's AP term (per-frame AP, or the frame's dataset value with reward.ap_value = 'dataset')",
    "ap": "per-frame AP at reward.iou (the info's ap)",
    "ap_local": "the same AP of the agent's own sensors alone",
    "bytes": "bytes delivered to the agent this frame, both stages",
    "bytes_inter": "delivered intermediate-feature bytes",
    "bytes_late": "delivered late-box bytes",
    "bytes_requested": "bytes the action asked for, before the budget and the channel's cut",
    "n_gt": "ground-truth boxes the agent is scored on",
    "n_det": "the agent's fused detections centred in its grid",
    "frame": "the index of the frame acted on",
    "air_bytes": "what the agent put on the air as a sender (channel.mode = 'shared' only)",
    "channel_load": "the frame's air bytes / the channel's capacity (channel.mode = 'shared' only)",
}
COUNTERFACTUAL = ("reward_ap",)  # what the credit's rows know of a frame


@dataclass(frozen=True)
class Term:
    """One user term: its info key ``reward_<name>``, its function and the quantities it reads."""

    key: str
    function: object
    reads: tuple

    def __call__(self, quantities: dict, shape: tuple) -> np.ndarray:
        out = np.asarray(self.function(**{q: quantities[q] for q in self.reads}), dtype=np.float64)
        try:
            return np.broadcast_to(out, shape).copy()
        except ValueError:
            raise ValueError(
                f"reward term {self.key}: returned shape {out.shape}, expected one that broadcasts to {shape}"
            ) from None


def user_terms(config: Config) -> tuple:
    """The :class:`Term` of every ``reward.terms`` entry, loaded once; a :class:`ConfigError` naming
    ``reward.terms.<name>`` for an entry that is no function of :data:`QUANTITIES`, one that reads a
    channel quantity without a shared channel, or one the credit cannot count (see the module)."""
    terms = _load(tuple(config.reward.terms.items()))
    shared = config.channel.mode == "shared"
    credit = config.reward.option_credit or config.reward.peer_credit
    for (name, _), term in zip(config.reward.terms.items(), terms):
        if not shared and {"air_bytes", "channel_load"} & set(term.reads):
            raise ConfigError(
                f"config reward.terms.{name}: reads air_bytes / channel_load: needs channel.mode = 'shared'"
            )
        if credit and not set(term.reads) <= set(COUNTERFACTUAL):
            raise ConfigError(
                f"config reward.terms.{name}: reads {list(term.reads)}; the option and peer credit's counterfactual "
                f"rows know only {list(COUNTERFACTUAL)} (drop reward.option_credit / reward.peer_credit or the term)"
            )
    return terms


@functools.cache
def _load(items: tuple) -> tuple:
    out = []
    for name, entry in items:
        where = f"config reward.terms.{name}"
        if not is_entry_point(entry):
            raise ConfigError(f"{where}: expected 'module:function', got {entry!r}")
        fn = load(entry, where, ConfigError)
        if not callable(fn):
            raise ConfigError(f"{where}: {entry!r} is not a function")
        try:
            params = inspect.signature(fn).parameters
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: cannot read the parameters of {entry!r}") from None
        unknown = [p for p in params if p not in QUANTITIES]
        if unknown or not params:
            raise ConfigError(
                f"{where}: {entry!r} must take some of the per-agent quantities {list(QUANTITIES)} by name; "
                f"it takes {list(params)}"
            )
        out.append(Term(f"reward_{name}", fn, tuple(params)))
    return tuple(out)


def term_keys(config: Config) -> tuple:
    """The info keys the user terms add: ``reward_<name>`` each, in order."""
    return tuple(f"reward_{name}" for name in config.reward.terms)


def counterfactual_values(terms: tuple, reward_ap: np.ndarray) -> np.ndarray:
    """`reward_ap` (any shape) plus every term at it: a counterfactual row's score."""
    out = reward_ap
    for term in terms:
        out = out + term({"reward_ap": reward_ap}, np.shape(reward_ap))
    return out
