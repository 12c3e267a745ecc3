"""Parsing of the agents' actions: every action is checked before any state changes.

An action of agent i is a dict ``{"request": (P * T,) in {0, 1}, "regions": (P, H, W)
in {0, 1, 2}}`` (see the env's docstring), or with an env's ``actions="options"`` one option per
peer slot, (P,) in [0, O) (:mod:`options`), or with ``actions="joint"`` one index in [0, O^P);
integer or bool arrays (or nested lists), nothing else. A bad one raises :class:`ActionError`
naming the agent, the key, the expected shape or range and the space.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces


def random_actions(env, rng: np.random.Generator) -> dict:
    """A uniformly random valid action (request bits, region codes) for every live agent of `env`,
    drawn from `rng` in agent order (benchmarks and tests: the costliest case, every peer sending)."""
    out = {}
    for a in env.agents:
        sp = env.action_space(a)
        out[a] = {
            "request": rng.integers(0, 2, sp["request"].shape).astype(np.int8),
            "regions": rng.integers(0, 3, sp["regions"].shape),
        }
    return out


class ActionError(ValueError):
    """An action does not belong to the action space; the env state is unchanged."""


class ActionParser:
    """Checks the live agents' actions against their spaces and stacks them."""

    def __init__(self, n_peers: int, n_types: int, grid_shape: tuple, action_spaces: dict[str, spaces.Dict]):
        self.n_peers, self.n_types = n_peers, n_types
        self.req_shape = (n_peers * n_types,)
        self.reg_shape = (n_peers,) + tuple(grid_shape)
        self.spaces = action_spaces

    def parse(self, actions, agents: list) -> tuple[np.ndarray, np.ndarray]:
        """Actions of every live agent -> request (A, P, T) bool, regions (A, P, H, W) int8."""
        _check_agents(actions, agents)
        requests = np.empty((len(agents),) + self.req_shape, dtype=np.int8)
        regions = np.empty((len(agents),) + self.reg_shape, dtype=np.int8)
        for k, agent in enumerate(agents):
            act = actions[agent]
            space = self.spaces[agent]
            if not isinstance(act, Mapping) or set(act) != {"request", "regions"}:
                got = sorted(act) if isinstance(act, Mapping) else type(act).__name__
                raise ActionError(
                    f"action[{agent!r}]: expected a dict with keys ['regions', 'request'], got {got}; space {space}"
                )
            requests[k] = _int_array(
                f"action[{agent!r}]['request']", act["request"], self.req_shape, 1, space["request"]
            )
            regions[k] = _int_array(
                f"action[{agent!r}]['regions']", act["regions"], self.reg_shape, 2, space["regions"]
            )
        return requests.reshape(len(agents), self.n_peers, self.n_types).astype(bool), regions

    def parse_options(self, actions, agents: list, n_options: int, space) -> np.ndarray:
        """Compact actions (``actions="options"``) of every live agent, agent -> (P,) option indices in
        [0, n_options) -> (A, P) int64."""
        _check_agents(actions, agents)
        out = np.empty((len(agents), self.n_peers), dtype=np.int64)
        for k, agent in enumerate(agents):
            out[k] = _int_array(f"action[{agent!r}]", actions[agent], (self.n_peers,), n_options - 1, space)
        return out

    def parse_options_batch(self, actions, n_envs: int, agents: list, n_options: int) -> np.ndarray:
        """Batched compact actions (B, A, P) in [0, n_options) -> (B, A, P) int64; an error names the
        first bad env and agent."""
        a = _batch_array(actions, "actions", (n_envs, len(agents), self.n_peers), n_options - 1, agents)
        return a.astype(np.int64, copy=False)

    def parse_joint(self, actions, agents: list, n_joint: int, space) -> np.ndarray:
        """Joint actions (``actions="joint"``) of every live agent, agent -> one index in [0, n_joint)
        -> (A,) int64."""
        _check_agents(actions, agents)
        return np.array([_int_array(f"action[{a!r}]", actions[a], (), n_joint - 1, space) for a in agents], np.int64)

    def parse_joint_batch(self, actions, n_envs: int, agents: list, n_joint: int) -> np.ndarray:
        """Batched joint actions (B, A) in [0, n_joint) -> (B, A) int64; an error names the first bad env and agent."""
        return _batch_array(actions, "actions", (n_envs, len(agents)), n_joint - 1, agents).astype(np.int64, copy=False)

    def parse_batch(self, actions, n_envs: int, agents: list) -> tuple[np.ndarray, np.ndarray]:
        """Batched actions ``{"request": (B, A, P * T), "regions": (B, A, P, H, W)}`` -> request
        (B, A, P, T) bool, regions (B, A, P, H, W) int8; an error names the first bad env and agent."""
        if not isinstance(actions, Mapping) or set(actions) != {"request", "regions"}:
            got = sorted(actions) if isinstance(actions, Mapping) else type(actions).__name__
            raise ActionError(f"actions: expected a dict with keys ['regions', 'request'] of batched arrays, got {got}")
        lead = (n_envs, len(agents))
        out = []
        for key, shape, high in (("request", self.req_shape, 1), ("regions", self.reg_shape, 2)):
            out.append(_batch_array(actions[key], f"actions[{key!r}]", lead + shape, high, agents))
        request = out[0].reshape(lead + (self.n_peers, self.n_types)).astype(bool)
        return request, out[1].astype(np.int8, copy=False)


def action_array(value, where: str, shape: tuple) -> np.ndarray:
    """`value` as a numpy array in native byte order (the range checks read its bits); a torch tensor
    that requires grad or a ragged list is an ActionError."""
    try:
        a = np.asarray(value)
    except (ValueError, TypeError, RuntimeError) as exc:
        raise ActionError(f"{where}: not convertible to an integer array of shape {shape} ({exc})") from None
    return a if a.dtype.isnative else a.astype(a.dtype.newbyteorder("="))


def _check_agents(actions, agents: list) -> None:
    """`actions` is a dict with exactly one entry per live agent, or an ActionError."""
    if not isinstance(actions, Mapping):
        raise ActionError(f"actions: expected a dict agent -> action, got {type(actions).__name__}")
    missing = [a for a in agents if a not in actions]
    unknown = [a for a in actions if a not in agents]
    if unknown:
        raise ActionError(f"actions: unknown agent(s) {unknown}; live agents are {agents}")
    if missing:
        raise ActionError(f"actions: missing action for agent(s) {missing}; every live agent acts every step")


def _out_of_range(a: np.ndarray, high: int) -> bool:
    """Any value of the integer or bool array `a` outside [0, high]; one pass: seen as unsigned, a
    negative value is larger than any allowed one."""
    return a.dtype.kind != "b" and a.size > 0 and a.view(f"u{a.dtype.itemsize}").max() > high


def _batch_array(value, where: str, shape: tuple, high: int, agents: list) -> np.ndarray:
    """Batched `value` (envs, agents, ...) as an integer array of `shape` in [0, high], or an ActionError
    naming the first bad env and agent."""
    a = action_array(value, where, shape)
    if a.shape != shape:
        raise ActionError(f"{where}: expected shape {shape} (envs, agents, ...), got {a.shape}")
    if a.dtype.kind not in "biu":
        raise ActionError(f"{where}: expected an integer or bool array, got dtype {a.dtype}")
    if _out_of_range(a, high):
        b, k = np.argwhere((a < 0) | (a > high))[0][:2]
        bad = a[b, k]
        raise ActionError(
            f"{where} of env {b}, agent {agents[k]!r}: values must lie in [0, {high}], "
            f"got range [{bad.min()}, {bad.max()}]"
        )
    return a


def _int_array(where: str, value, shape: tuple, high: int, space) -> np.ndarray:
    """`value` as an integer array of `shape` with values in [0, high], or an ActionError naming `where`
    (the agent and key) and the `space`."""
    a = action_array(value, where, shape)
    if a.shape != shape:
        raise ActionError(f"{where}: expected shape {shape}, got {a.shape}; space {space}")
    kind = a.dtype.kind
    if kind == "f" and np.isnan(a).any():
        raise ActionError(f"{where}: contains NaN; expected integers in [0, {high}]")
    if kind not in "biu":
        raise ActionError(f"{where}: expected an integer or bool array, got dtype {a.dtype}; space {space}")
    if _out_of_range(a, high):
        raise ActionError(f"{where}: values must lie in [0, {high}], got range [{a.min()}, {a.max()}]")
    return a
