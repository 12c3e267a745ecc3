"""Any malformed action, on every front end, is an ActionError that names what is wrong (the agent, and
the env index for a batch) and changes no state: the next good step equals an untouched env's (hardening
IV's must-hold). The front ends and their good steps are :mod:`test_handout`'s."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_handout import FACTORIES, Front, parallel_action, reference

import hydracollab_env as hc

FRONTS: dict = {}
KINDS = ("too_big", "negative", "float", "nan", "shape", "missing", "text")


def front(name: str) -> Front:
    if name not in FRONTS:
        FRONTS[name] = Front(name)
    return FRONTS[name]


def corrupt(good: np.ndarray, kind: str, high: int, rng: np.random.Generator):
    """`good` (an integer array) made malformed in one way; NaN and text where the dtype cannot hold them."""
    bad = np.array(good, copy=True)
    idx = tuple(int(rng.integers(n)) for n in bad.shape)
    if kind == "too_big":
        bad[idx] = high + 1 + int(rng.integers(3))
    elif kind == "negative":
        bad[idx] = -1 - int(rng.integers(3))
    elif kind == "float":
        bad = bad.astype(np.float64) + 0.5
    elif kind == "nan":
        bad = bad.astype(np.float64)
        bad[idx] = np.nan
    elif kind == "shape":
        bad = np.concatenate([bad.reshape(-1), bad.reshape(-1)[:1]])
    elif kind == "text":
        return "not an action"
    return bad


def bad_step(f: Front, kind: str, rng: np.random.Generator) -> None:
    """Step front end `f` with a malformed action; ``f.named``: what its error must name (set first)."""
    kind_of = f.name.split(":")[0]
    env = f.env
    f.named = "action"
    if kind_of in ("parallel", "aec"):
        pz = env.unwrapped
        good = parallel_action(pz)
        agent = env.agent_selection if kind_of == "aec" else pz.agents[int(rng.integers(len(pz.agents)))]
        high = {"options": pz.core.n_options, "joint": pz.core.n_joint}.get(pz.actions, 3) - 1
        if pz.actions in ("options", "joint") or pz.flat:
            act = corrupt(good[agent], kind, high, rng)
        else:
            key = "regions" if rng.random() < 0.5 else "request"
            act = dict(good[agent])
            act[key] = corrupt(act[key], kind, 1 if key == "request" else 2, rng)
            if kind == "missing":
                act.pop(key)
        f.named = agent
        if kind_of == "aec":
            env.step(None if kind == "missing" else act)  # None: a live agent's missing action
        elif kind == "missing":
            env.step({a: v for a, v in good.items() if a != agent})
        else:
            env.step({**good, agent: act})
        return
    if kind_of == "vector":
        b, a, p = env.num_envs, env.n_agents, env.n_peers
        if env.actions in ("options", "joint"):
            shape, high = ((b, a, p), env.n_options - 1) if env.actions == "options" else ((b, a), env.n_joint - 1)
            act = corrupt(np.zeros(shape, dtype=np.int64), kind, high, rng)
            env.step(act if kind != "missing" else {})
        else:
            shape = (b, a, p, *env.grid_shape)
            act = {"request": np.ones((b, a, p * env.n_types), np.int8), "regions": np.ones(shape, np.int8)}
            act["regions"] = corrupt(act["regions"], kind, 2, rng)
            if kind == "missing":
                act.pop("regions")
            env.step(act)
        return
    if kind_of == "torchrl":
        td = f.td.clone()
        spec = env.full_action_spec[("agents", "action")]
        zero = spec.zero()
        if env.core.actions in ("options", "joint"):
            high = env.core.n_options - 1 if env.core.actions == "options" else env.core.n_joint - 1
            bad = corrupt(zero.numpy(), kind, high, rng)
            if isinstance(bad, str) or kind in ("missing", "shape"):  # a TensorDict holds no other shape
                bad = zero.float().requires_grad_(True)  # what a tensor action can be wrong as
            td[("agents", "action")] = torch.as_tensor(bad)
        else:
            reg = corrupt(zero["regions"].numpy(), kind, 2, rng)
            if isinstance(reg, str) or kind in ("missing", "shape"):
                reg = zero["regions"].float().requires_grad_(True)
            zero["regions"] = torch.as_tensor(reg)
            td[("agents", "action")] = zero
        env.step(td)
        return
    # gymnasium single and make_vec
    u = env.unwrapped
    space = u.single_action_space if hasattr(u, "single_action_space") else u.action_space
    good = np.zeros(((u.num_envs,) if hasattr(u, "num_envs") else ()) + space.shape, dtype=np.int64)
    high = int(space.n if hasattr(space, "n") else np.max(space.nvec)) - 1
    bad = corrupt(good, kind, high, rng)
    env.step(bad if kind != "missing" else {"request": good})


@pytest.mark.claims
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FACTORIES))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.sampled_from((0, 1)), kind=st.sampled_from(KINDS), draw=st.integers(0, 2**31 - 1))
def test_any_malformed_action_is_an_action_error_naming_it_and_the_next_step_is_untouched(name, seed, kind, draw):
    f = front(name)
    want = reference(f, seed)
    f.start(seed)
    with pytest.raises(hc.ActionError) as exc:
        bad_step(f, kind, np.random.default_rng(draw))
    assert f.named in str(exc.value), (name, kind, str(exc.value))
    got = f.advance()
    assert all(np.array_equal(g, w, equal_nan=True) for g, w in zip(got, want)), (name, kind)


@pytest.mark.parametrize("name", sorted(FACTORIES))
@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_of_malformed_action_is_refused_on_every_front_end(name, kind):
    """The fast tier's share: one draw of each kind on each front end."""
    f = front(name)
    want = reference(f, 0)
    f.start(0)
    with pytest.raises(hc.ActionError) as exc:
        bad_step(f, kind, np.random.default_rng(7))
    assert f.named in str(exc.value), (name, kind, str(exc.value))
    got = f.advance()
    assert all(np.array_equal(g, w, equal_nan=True) for g, w in zip(got, want)), (name, kind)
