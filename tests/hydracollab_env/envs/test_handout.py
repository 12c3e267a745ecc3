"""No write into anything an env returns changes a later step (hardening IV, 1).

Every front end hands out copies (:meth:`core.VectorEnv.handout`): an observation, an info, a global
state or a TensorDict the user scales, zeroes or fills with NaN in place leaves the next step (its
rewards, infos and observations) equal to the step of an env that was never touched. The config makes
the aliasing visible wherever it could act: the options action builds its cells from the observation
and the shared channel's cut reads the peer maps.
"""

import gymnasium
import numpy as np
import pytest
import torch
from conftest import SMALL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env.decision import layout
from hydracollab_env.decision.masks import INTERMEDIATE

CFG = {**SMALL, "episode": {"max_cycles": 3}, "channel": {"mode": "shared", "rate_mbps": 3.0}}
OPS = ("zero", "nan", "negate", "plus_one", "double")
SEEDS = (0, 1)


def apply(op: str, x):
    """Write `op` into array or tensor `x` in place (NaN only where the dtype holds one)."""
    if isinstance(x, torch.Tensor):
        if x.dtype == torch.bool:
            x.fill_(op != "zero")
        elif op == "nan" and x.is_floating_point():
            x.fill_(float("nan"))
        elif op in ("zero", "nan"):
            x.zero_()
        else:
            x.copy_({"negate": -x, "plus_one": x + 1, "double": 2 * x}[op].to(x.dtype))
        return
    if x.dtype == bool:
        x[...] = op != "zero"
    elif op == "nan" and np.issubdtype(x.dtype, np.floating):
        x[...] = np.nan
    elif op in ("zero", "nan"):
        x[...] = 0
    else:
        x[...] = {"negate": -x, "plus_one": x + 1, "double": 2 * x}[op]


def leaves(x) -> list:
    """Every array and tensor inside nested dicts, lists, tuples and TensorDicts, in a fixed order."""
    if isinstance(x, (np.ndarray, torch.Tensor)):
        return [x] if x.ndim else []
    if hasattr(x, "keys") and hasattr(x, "items"):
        if hasattr(x, "batch_size"):  # a TensorDict
            return [x.get(k) for k in sorted(x.keys(True, True), key=str)]
        return [y for k in sorted(x, key=str) for y in leaves(x[k])]
    if isinstance(x, (list, tuple)):
        return [y for v in x for y in leaves(v)]
    return []


def as_numpy(x) -> list:
    """The comparable content of a step's outputs (scalars included)."""
    if isinstance(x, torch.Tensor):
        return [x.detach().numpy().copy()]
    if isinstance(x, np.ndarray):
        return [x.copy()]
    if isinstance(x, (bool, int, float, np.number, np.bool_)):
        return [np.asarray(x)]
    if hasattr(x, "keys") and hasattr(x, "items"):
        if hasattr(x, "batch_size"):
            return [x.get(k).numpy().copy() for k in sorted(x.keys(True, True), key=str)]
        return [y for k in sorted(x, key=str) for y in as_numpy(x[k])]
    if isinstance(x, (list, tuple)):
        return [y for v in x for y in as_numpy(v)]
    return []


class Front:
    """One front end: ``start(seed)`` resets it and returns everything it handed out (writable),
    ``advance()`` steps it with a fixed action and returns the step's outputs."""

    def __init__(self, name: str):
        self.name = name
        self.env = FACTORIES[name]()
        self.ref: dict = {}

    def start(self, seed: int) -> list:
        return START[self.name.split(":")[0]](self, seed)

    def advance(self) -> list:
        return as_numpy(ADVANCE[self.name.split(":")[0]](self))


def cells_action(p: int, t: int, h: int, w: int) -> dict:
    return {"request": np.ones(p * t, dtype=np.int8), "regions": np.full((p, h, w), INTERMEDIATE, dtype=np.int8)}


def parallel_action(env) -> dict:
    if env.actions == "options":
        return {a: np.zeros(env.n_peers, dtype=np.int64) for a in env.agents}
    if env.actions == "joint":
        return {a: np.int64(0) for a in env.agents}
    one = cells_action(env.n_peers, env.n_types, *env.grid_shape)
    if env.flat:
        return {a: layout.flatten_action(one) for a in env.agents}
    return {a: one for a in env.agents}


def start_parallel(f: Front, seed: int) -> list:
    obs, infos = f.env.reset(seed=seed)
    return [obs, infos, f.env.state()]


def advance_parallel(f: Front):
    return f.env.step(parallel_action(f.env))


def start_aec(f: Front, seed: int) -> list:
    f.env.reset(seed=seed)
    return [f.env.observe(a) for a in f.env.agents] + [f.env.state()]


def advance_aec(f: Front):
    env = f.env
    act = parallel_action(env.unwrapped)
    for _ in range(len(env.agents)):
        env.step(act[env.agent_selection])
    return [dict(env.rewards), [env.observe(a) for a in env.agents], dict(env.infos)]


def start_vector(f: Front, seed: int) -> list:
    return list(f.env.reset(seed=seed))


def advance_vector(f: Front):
    env = f.env
    b, a, p = env.num_envs, env.n_agents, env.n_peers
    if env.actions == "options":
        return env.step(np.zeros((b, a, p), dtype=np.int64))
    if env.actions == "joint":
        return env.step(np.zeros((b, a), dtype=np.int64))
    one = cells_action(p, env.n_types, *env.grid_shape)
    return env.step({k: np.broadcast_to(v, (b, a) + v.shape).copy() for k, v in one.items()})


def start_torchrl(f: Front, seed: int) -> list:
    f.env.set_seed(seed)
    f.td = f.env.reset()
    return [f.td]


def advance_torchrl(f: Front):
    td = f.td.clone()
    act = f.env.full_action_spec[("agents", "action")].zero()
    if f.env.core.actions == "cells":  # every slot asked for every type's features everywhere
        act["request"].fill_(1)
        act["regions"].fill_(INTERMEDIATE)
    td[("agents", "action")] = act
    return f.env.step(td).get("next")


def start_gym(f: Front, seed: int) -> list:
    return list(f.env.reset(seed=seed))


def advance_gym(f: Front):
    env = f.env.unwrapped
    space = env.single_action_space if hasattr(env, "single_action_space") else env.action_space
    if env.scenes.options:
        act = np.zeros(space.shape, dtype=space.dtype)
    else:
        core = env.core
        act = layout.flatten_action(cells_action(core.n_peers, core.n_types, *core.grid_shape))
    if hasattr(env, "num_envs"):
        act = np.stack([act] * env.num_envs)
    return f.env.step(act)


START = {
    "parallel": start_parallel, "aec": start_aec, "vector": start_vector,
    "torchrl": start_torchrl, "gym": start_gym, "gym_vec": start_gym,
}  # fmt: skip
ADVANCE = {
    "parallel": advance_parallel, "aec": advance_aec, "vector": advance_vector,
    "torchrl": advance_torchrl, "gym": advance_gym, "gym_vec": advance_gym,
}  # fmt: skip
FACTORIES = {
    "parallel:cells": lambda: hc.parallel_env("v2xr", **CFG),
    "parallel:options": lambda: hc.parallel_env("v2xr", actions="options", **CFG),
    "parallel:flat": lambda: hc.parallel_env("v2xr", flat=True, **CFG),
    "aec:options": lambda: hc.env("v2xr", actions="options", **CFG),
    "parallel:joint": lambda: hc.parallel_env("v2xr", actions="joint", **CFG),
    "aec:joint": lambda: hc.env("v2xr", actions="joint", **CFG),
    "vector:joint": lambda: hc.vector_env("v2xr", num_envs=2, actions="joint", **CFG),
    "torchrl:joint": lambda: hc.torchrl_env("v2xr", num_envs=2, actions="joint", **CFG),
    "gym:joint": lambda: gymnasium.make("hydracollab/V2XR-v1", actions="joint", **CFG),
    "vector:cells": lambda: hc.vector_env("v2xr", num_envs=2, **CFG),
    "vector:options": lambda: hc.vector_env("v2xr", num_envs=2, actions="options", **CFG),
    "torchrl:cells": lambda: hc.torchrl_env("v2xr", num_envs=2, **CFG),
    "torchrl:options": lambda: hc.torchrl_env("v2xr", num_envs=2, actions="options", **CFG),
    "gym:options": lambda: gymnasium.make("hydracollab/V2XR-v1", actions="options", **CFG),
    "gym:flat": lambda: gymnasium.make("hydracollab/V2XR-v1", flat=True, **CFG),
    "gym_vec:options": lambda: gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=2, actions="options", **CFG),
}
FRONTS: dict = {}


def front(name: str) -> Front:
    """One env per front end for the whole module (reset with a seed puts it where that seed starts)."""
    if name not in FRONTS:
        FRONTS[name] = Front(name)
    return FRONTS[name]


def reference(f: Front, seed: int) -> list:
    """The untouched step from `seed` (computed once per front end and seed)."""
    if seed not in f.ref:
        f.start(seed)
        f.ref[seed] = f.advance()
    return f.ref[seed]


def check_untouched(f: Front, seed: int, op: str, chosen) -> None:
    want = reference(f, seed)
    handed = leaves(f.start(seed))
    assert handed, f.name
    for i, x in enumerate(handed):
        if chosen is None or chosen[i % len(chosen)]:
            apply(op, x)
    got = f.advance()
    assert len(got) == len(want), f.name
    for k, (g, w) in enumerate(zip(got, want)):
        assert np.array_equal(g, w, equal_nan=True), (f.name, op, k)


@pytest.mark.parametrize("name", sorted(FACTORIES))
@pytest.mark.parametrize("op", OPS)
def test_writing_into_everything_an_env_returned_leaves_its_next_step_unchanged(name, op):
    check_untouched(front(name), 0, op, None)


def test_the_check_sees_a_step_that_reads_its_handout():
    """The negative control: an env that keeps the array it handed out and acts on it fails the check."""
    f = front("vector:options")
    want = reference(f, 0)
    f.start(0)
    f.env.obs["peers"][...] = 0  # what a write into an aliased handout would do
    f.env.obs["peer_mask"][...] = 0
    got = f.advance()
    assert not all(np.array_equal(g, w, equal_nan=True) for g, w in zip(got, want))


@pytest.mark.claims
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FACTORIES))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.sampled_from(SEEDS),
    op=st.sampled_from(OPS),
    chosen=st.lists(st.booleans(), min_size=1, max_size=12),
)
def test_no_write_into_a_handout_changes_the_next_step_hypothesis(name, seed, op, chosen):
    check_untouched(front(name), seed, op, chosen)
