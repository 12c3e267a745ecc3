"""Gate options (hydracollab_env/decision/options.py): each option is the rule it names, slot by slot."""

import numpy as np
import pytest
from conftest import SMALL
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from baselines import make_for
from hydracollab_env.decision.masks import INTERMEDIATE, LATE, adaptive_regions, where2comm_mask
from hydracollab_env.decision.options import (
    allowed_options,
    joint_action_mask,
    joint_action_space,
    joint_to_options,
    n_options,
    option_names,
    options_to_joint,
    slot_actions,
)


@pytest.fixture(scope="module")
def obs():
    env = hc.parallel_env("v2xr", **SMALL)
    o, _ = env.reset(seed=0, options={"episode": 1})
    return env, o


def test_option_sets_count_and_name_their_options():
    types = ("lidar", "radar", "lidar+radar")
    assert n_options("types", 3) == 4 and n_options("modes", 3) == 8
    assert option_names("modes", types) == [
        "lidar", "radar", "lidar+radar", "dense:lidar", "dense:radar", "dense:lidar+radar", "late", "nothing"
    ]  # fmt: skip
    with pytest.raises(ValueError, match="option set"):
        n_options("cells", 3)


@pytest.mark.parametrize("option_set", ["types", "modes"])
def test_each_option_is_the_rule_it_names(obs, option_set):
    env, o = obs
    t = env.n_types
    for a in env.agents:
        ob = o[a]
        live = ob["peer_mask"].astype(bool)
        peer_av = ob["available"].reshape(-1, t)[1:].astype(bool) & live[:, None]
        for opt in range(n_options(option_set, t)):
            req, reg = slot_actions(ob, np.full(env.n_peers, opt), option_set, 0.3)
            name = option_names(option_set, env.config.feature_types)[opt]
            if name == "nothing":
                assert not req.any() and not reg.any()
            elif name == "late":
                assert not req.any() and np.array_equal(
                    reg, np.broadcast_to(np.where(live, LATE, 0)[:, None, None], reg.shape)
                )
            elif name.startswith("dense:"):
                k = opt - t
                want = peer_av & (np.arange(t) == k)
                assert np.array_equal(req, want)
                conf = np.max(np.where(want[..., None, None], ob["peers"], 0.0), axis=-3)
                cells = where2comm_mask(conf, 0.3) & want.any(-1)[:, None, None]
                assert np.array_equal(reg, np.where(cells, INTERMEDIATE, 0)) and not (reg == LATE).any()
            else:
                want = peer_av & (np.arange(t) == opt)
                assert np.array_equal(req, want)
                assert np.array_equal(reg, adaptive_regions(ob, want, 0.3))


def test_options_mix_per_slot_and_batch_over_agents(obs):
    env, o = obs
    t, p = env.n_types, env.n_peers
    rng = np.random.default_rng(0)
    batch = {k: np.stack([o[a][k] for a in env.agents]) for k in o[env.agents[0]]}
    opts = rng.integers(0, n_options("modes", t), (len(env.agents), p))
    req, reg = slot_actions(batch, opts, "modes", 0.3)
    for i, a in enumerate(env.agents):
        for s in range(p):  # slot s alone under its option is slot s of the mixed action
            r1, g1 = slot_actions(o[a], np.full(p, opts[i, s]), "modes", 0.3)
            assert np.array_equal(req[i, s], r1[s]) and np.array_equal(reg[i, s], g1[s])
    with pytest.raises(ValueError, match="slot_actions"):
        slot_actions(o[env.agents[0]], np.full(p, 8), "modes", 0.3)


def test_the_late_option_is_late_only_and_the_dense_one_is_a_fixed_gate_on_where2comm_cells(obs):
    env, o = obs
    a = env.agents[0]
    late = make_for(env, "late_only").act({a: o[a]})[a]
    req, reg = slot_actions(o[a], np.full(env.n_peers, 2 * env.n_types), "modes", 0.3)
    assert np.array_equal(reg, late["regions"]) and not req.any()
    fixed = make_for(env, "fixed_gate", type="lidar+radar").act({a: o[a]})[a]
    req, reg = slot_actions(o[a], np.full(env.n_peers, env.n_types + 2), "modes", 0.3)
    assert np.array_equal(req.reshape(-1).astype(np.int8), fixed["request"]) and np.array_equal(reg, fixed["regions"])


def test_the_age_observation_is_the_age_of_the_message_that_arrives():
    from hydracollab_env.comm.link import frame_link
    from hydracollab_env.decision.layout import message_age

    env = hc.parallel_env("v2xr", channel={"latency_frames": 2}, **SMALL)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    core = env.unwrapped.core
    a0 = env.agents[0]
    for t in range(4):  # frame 0's message for the first two frames, then two frames old
        live = obs[a0]["peer_mask"].astype(bool)
        assert np.allclose(message_age(obs[a0]), np.where(live, min(t, 2), 0)), t
        link, _ = frame_link(core.states[0].perception, core.config, core.inflight[0], core.memory[0])
        assert core.states[0].frame.index - link.message.capture[0] == min(t, 2)
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert "age" not in hc.parallel_env("v2xr", **SMALL).reset(seed=0)[0][a0]


def effective(request: np.ndarray, regions: np.ndarray) -> bytes:
    """One slot's action as it acts: its request matters only where it has feature cells."""
    req = np.asarray(request, dtype=bool) & bool((regions == INTERMEDIATE).any())
    return req.tobytes() + np.asarray(regions, dtype=np.int8).tobytes()


def span_keys(obs: dict, subsets: set, n_types: int) -> list:
    """Per slot, the effective actions of every "span" option whose request is one of `subsets`."""
    from hydracollab_env.decision.options import span_table

    table = span_table(n_types)[0]
    opts = [o for o in range(len(table)) if tuple(table[o]) in subsets or not table[o].any()]
    keys = [set() for _ in obs["peer_mask"]]
    for o in opts:
        req, reg = slot_actions(obs, np.full(len(keys), o), "span", 0.3)
        for p in range(len(keys)):
            keys[p].add(effective(req[p], reg[p]))
    return keys


def test_the_span_set_names_and_counts_every_cell_rule_at_every_lambda():
    from hydracollab_env.decision.options import SPAN_LAMBDAS

    types = ("lidar", "radar", "lidar+radar")
    names = option_names("span", types)
    assert n_options("span", 3) == len(names) == 7 * (3 * len(SPAN_LAMBDAS) + 1) + 2
    assert len(set(names)) == len(names) and names[-2:] == ["late", "nothing"]
    assert {
        "adaptive@0.3:lidar",
        "dense@0.55:lidar+radar",
        "dense+late@0.6:lidar+radar",
        "whole:lidar&radar&lidar+radar",
    } <= set(names)


@pytest.mark.parametrize("scenario", ["v2xr", "v2x_radar", "uav", "v2xr_dense"])
def test_every_rules_per_slot_action_in_pareto_s_sweep_is_a_span_option_on_real_frames(scenario):
    """Every deployable rule point of pareto.py's (full) sweep, on a real frame (a shared channel on
    the crowded road, after two frames of load), slot by slot: its action is one of the set's."""
    import sys
    from pathlib import Path

    import baselines

    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "scripts"))
    from pareto import sweep

    over = dict(SMALL, channel={"mode": "shared", "rate_mbps": 6.0}) if scenario == "v2xr_dense" else SMALL
    env = hc.parallel_env(scenario, **over)
    ft, t = tuple(env.config.feature_types), env.n_types
    points = [
        (n, p) for n, p in sweep(ft, False, None, scenario, shared=scenario == "v2xr_dense")
        if not getattr(baselines.policy_class(n), "privileged", False) and n != "csa_gate"
    ]  # fmt: skip
    assert {"where2comm", "where2comm_late", "hydracollab_rule", "late_only"} <= {n for n, _ in points}
    policies = [(n, p, make_for(env, n, **p)) for n, p in points]
    obs, _ = env.reset(seed=0, options={"episode": 1})
    for _ in range(2):  # the stateful rules (channel_where2comm) see a load
        for _, _, pol in policies:
            pol.act(obs)
        obs, *_ = env.step(make_for(env, "where2comm").act(obs))
    acts = {(n, str(p)): pol.act(obs) for n, p, pol in policies}
    outside = make_for(env, "where2comm", threshold=0.3, smooth=False).act(obs)  # not a rule of the sweep
    missed = 0
    for a in env.agents[:4]:
        live = obs[a]["peer_mask"].astype(bool)
        rows = {(k, p): (act[a]["request"].reshape(-1, t)[p].astype(bool), act[a]["regions"][p])
                for k, act in acts.items() for p in np.nonzero(live)[0]}  # fmt: skip
        keys = span_keys(obs[a], {tuple(r) for r, _ in rows.values()}, t)
        for (k, p), (r, reg) in rows.items():
            assert effective(r, reg) in keys[p], (scenario, a, k, p)
        for p in np.nonzero(live)[0]:
            r, reg = outside[a]["request"].reshape(-1, t)[p].astype(bool), outside[a]["regions"][p]
            missed += effective(r, reg) not in span_keys(obs[a], {tuple(r)}, t)[p]
    assert missed > 0  # the check can fail: unsmoothed cells are no option


def test_types_and_modes_options_map_into_span_at_their_lambda_and_nothing_maps_out_of_it():
    from hydracollab_env.decision.options import option_map

    types = ("lidar", "radar", "lidar+radar")
    span = option_names("span", types)
    to = option_map("modes", "span", 3, 0.55)
    assert [span[k] for k in to] == [
        "adaptive@0.55:lidar", "adaptive@0.55:radar", "adaptive@0.55:lidar+radar", "dense@0.55:lidar",
        "dense@0.55:radar", "dense@0.55:lidar+radar", "late", "nothing",
    ]  # fmt: skip
    with pytest.raises(ValueError, match="lambdas"):
        option_map("types", "span", 3, 0.33)
    with pytest.raises(ValueError, match="no counterpart"):
        option_map("span", "modes", 3)


# -- the joint action (actions="joint"): one Discrete index over every slot's options ----------------------------


@settings(max_examples=200, deadline=None)
@given(n_o=st.integers(1, 9), n_p=st.integers(1, 6), draw=st.integers(0, 2**31 - 1))
def test_joint_indices_and_slot_options_are_a_bijection(n_o, n_p, draw):
    every = np.arange(n_o**n_p)
    options = joint_to_options(every, n_o, n_p)
    assert options.shape == (n_o**n_p, n_p) and options.min() >= 0 and options.max() < n_o
    assert np.array_equal(options_to_joint(options, n_o), every)  # onto and one-to-one
    assert len({tuple(o) for o in options}) == n_o**n_p
    one = np.random.default_rng(draw).integers(0, n_o, n_p)
    assert np.array_equal(joint_to_options(options_to_joint(one, n_o), n_o, n_p), one)
    if n_p > 1 and n_o > 1:  # slot 0 is the least significant digit
        assert np.array_equal(joint_to_options(1, n_o, n_p), [1] + [0] * (n_p - 1))


def test_a_joint_action_is_allowed_where_every_slot_option_is():
    allowed = np.array([[True, False, True], [False, True, True]])  # slot 0: 0 or 2; slot 1: 1 or 2
    mask = joint_action_mask(allowed)
    want = {options_to_joint(o, 3).item() for o in ([0, 1], [0, 2], [2, 1], [2, 2])}
    assert set(np.nonzero(mask)[0].tolist()) == want
    batch = joint_action_mask(np.stack([allowed, np.ones_like(allowed)]))  # leading dims kept
    assert batch.shape == (2, 9) and np.array_equal(batch[0], mask) and batch[1].all()


def test_the_joint_action_space_refuses_what_an_int64_cannot_index():
    cfg = hc.make_config("v2xr", reward={"option_set": "types"})
    assert joint_action_space(cfg).n == 4**4
    big = hc.make_config("v2xr_dense", reward={"option_set": "span"}, comm={"max_peers": 8})  # 408^8 > 2^62
    with pytest.raises(ValueError, match="do not fit an int64; use actions='options'"):
        joint_action_space(big)


@pytest.mark.parametrize("front", ["parallel", "vector"])
def test_a_joint_action_steps_exactly_as_its_slot_options(front):
    make = hc.parallel_env if front == "parallel" else (lambda s, **k: hc.vector_env(s, 2, **k))
    envs = {mode: make("v2xr", actions=mode, **SMALL) for mode in ("options", "joint")}
    for e in envs.values():
        e.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        if front == "parallel":
            opt = {a: rng.integers(0, 4, 4) for a in envs["options"].agents}
            joint = {a: options_to_joint(o, 4) for a, o in opt.items()}
        else:
            opt = rng.integers(0, 4, (2, 5, 4))
            joint = options_to_joint(opt, 4)
        a, b = envs["options"].step(opt), envs["joint"].step(joint)
        assert same(a, b)


def same(x, y) -> bool:
    """Equal step outputs (nested dicts, tuples and arrays)."""
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
    if isinstance(x, (tuple, list)):
        return len(x) == len(y) and all(same(u, v) for u, v in zip(x, y))
    return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=np.asarray(x).dtype.kind == "f")


def test_allowed_options_drop_a_dead_slots_and_a_missing_types_options_and_keep_nothing():
    # slot 0 live without radar (types lidar, radar, lidar+radar; `available` has the own row first), slot 1 dead
    available = np.array([1, 1, 1, 1, 0, 1, 1, 1, 1])
    obs = {"peers": np.zeros((2, 3, 4, 4)), "peer_mask": np.array([1, 0]), "available": available}
    allowed = allowed_options(obs, "modes")  # lidar, radar, lidar+radar x (adaptive, dense), late, nothing
    assert allowed.tolist() == [[True, False, True, True, False, True, True, True], [False] * 7 + [True]]
    assert allowed_options(obs, "types")[:, -1].all() and allowed_options(obs, "span")[:, -1].all()


@pytest.mark.parametrize("option_set", ["types", "modes", "span"])
def test_allowed_options_are_the_gates_unmasked_logits_on_real_observations(option_set):
    import torch

    from agents.csa_gate import mask_logits

    env = hc.parallel_env("v2xr", **SMALL, comm={"max_peers": 6})  # empty slots too
    obs, _ = env.reset(seed=1)
    for o in obs.values():
        p, t = 6, 3
        n_o = n_options(option_set, t)
        kept = mask_logits(torch.zeros(1, p, n_o), torch.as_tensor(o["peer_mask"][None]),
                           torch.as_tensor(o["available"][None]), t, option_set) > -1  # fmt: skip
        assert np.array_equal(allowed_options(o, option_set), kept[0].numpy())


@pytest.mark.parametrize("actions", ["options", "joint"])
def test_the_gymnasium_egos_action_masks_follow_its_observation(actions):
    import gymnasium

    env = gymnasium.make("hydracollab/V2XR-v1", actions=actions, **SMALL)
    obs, _ = env.reset(seed=0)
    mask = env.unwrapped.action_masks()
    allowed = allowed_options(obs, "types")
    want = joint_action_mask(allowed) if actions == "joint" else allowed.reshape(-1)
    assert mask.dtype == bool and np.array_equal(mask, want) and mask.any()
    pick = int(np.nonzero(mask)[0][-1]) if actions == "joint" else None
    env.step(pick if actions == "joint" else np.array([3, 3, 3, 3]))  # an allowed action steps
    assert env.unwrapped.action_masks().shape == mask.shape
    with pytest.raises(ValueError, match="only with actions"):
        gymnasium.make("hydracollab/V2XR-v1", **SMALL).unwrapped.action_masks()
