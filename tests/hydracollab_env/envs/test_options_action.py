"""The compact action (``actions="options"``) on every env, and the PettingZoo env's flat spaces: each is
the default env stepped with the same choice through ``decision.options.slot_actions`` / the flat layout."""

import gymnasium
import numpy as np
import pytest
import torch
from conftest import SMALL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import hydracollab_env as hc
from hydracollab_env.decision import layout
from hydracollab_env.decision.actions import ActionError, random_actions
from hydracollab_env.decision.options import n_options, option_action_space, slot_actions

TINY = {**SMALL, "episode": {"max_cycles": 3}}


def overrides(option_set: str = "types") -> dict:
    return {**TINY, "reward": {"option_set": option_set}}


def cells_of(obs: dict, option: np.ndarray, cfg) -> dict:
    """The cells action of one agent's options, as the env should make it."""
    req, reg = slot_actions(obs, option, cfg.reward.option_set, cfg.reward.option_threshold)
    return {"request": req.reshape(-1).astype(np.int8), "regions": reg}


def test_the_options_space_is_one_option_per_peer_slot():
    for option_set in ("types", "modes", "span"):
        cfg = hc.make_config("v2xr", reward={"option_set": option_set})
        space = option_action_space(cfg)
        p, t, _, _ = layout.dims(cfg)
        assert space.nvec.tolist() == [n_options(option_set, t)] * p
    env = hc.parallel_env("v2xr", actions="options", **TINY)
    assert env.action_space("cav_0") == option_action_space(env.config)
    with pytest.raises(ValueError, match="actions"):
        hc.parallel_env("v2xr", actions="types", **TINY)
    with pytest.raises(ValueError, match="flat"):
        hc.parallel_env("v2xr", flat="obs", **TINY)


@pytest.mark.parametrize("option_set", ["types", "modes", "span"])
def test_the_options_env_is_the_cells_env_stepped_with_slot_actions(option_set):
    env = hc.parallel_env("v2xr", actions="options", **overrides(option_set))
    ref = hc.parallel_env("v2xr", **overrides(option_set))
    obs, _ = env.reset(seed=5)
    ref_obs, _ = ref.reset(seed=5)
    rng = np.random.default_rng(5)
    n_o = n_options(option_set, env.n_types)
    while env.agents:
        choice = {a: rng.integers(0, n_o, env.n_peers) for a in env.agents}
        got = env.step(choice)
        want = ref.step({a: cells_of(ref_obs[a], choice[a], ref.config) for a in ref.agents})
        obs, ref_obs = got[0], want[0]
        for a in env.possible_agents:
            assert got[1][a] == want[1][a]
            assert all(np.array_equal(got[4][a][k], want[4][a][k]) for k in want[4][a])
            assert all(np.array_equal(obs[a][k], ref_obs[a][k]) for k in ref_obs[a])


def test_a_span_option_is_the_rule_it_names_in_the_env():
    """``dense+late@0.55:lidar+radar`` in every slot steps as where2comm_late at lambda' 0.55 does."""
    from baselines import make_for
    from hydracollab_env.decision.options import option_names

    env = hc.parallel_env("v2xr", actions="options", **overrides("span"))
    ref = hc.parallel_env("v2xr", **overrides("span"))
    o = option_names("span", env.config.feature_types).index("dense+late@0.55:lidar+radar")
    _, ref_obs = env.reset(seed=1), ref.reset(seed=1)[0]
    rule = make_for(ref, "where2comm_late", threshold=0.55)
    got = env.step({a: np.full(env.n_peers, o) for a in env.agents})
    want = ref.step(rule.act(ref_obs))
    for a in env.possible_agents:
        assert got[1][a] == want[1][a] and got[4][a]["bytes_late"] == want[4][a]["bytes_late"] > 0


def test_the_vector_env_takes_options_as_one_batched_array():
    b = 2
    venv = hc.vector_env("v2xr", num_envs=b, actions="options", **TINY)
    ref = hc.vector_env("v2xr", num_envs=b, **TINY)
    obs, _ = venv.reset(seed=1)
    ref_obs, _ = ref.reset(seed=1)
    assert venv.action_space.shape == (b, venv.n_agents, venv.n_peers)
    rng = np.random.default_rng(1)
    for _ in range(5):  # past an auto-reset (3 frames an episode)
        choice = rng.integers(0, venv.n_options, (b, venv.n_agents, venv.n_peers))
        req, reg = slot_actions(ref_obs, choice, "types", ref.config.reward.option_threshold)
        got = venv.step(choice)
        want = ref.step({"request": req.reshape(b, venv.n_agents, -1), "regions": reg})
        assert np.array_equal(got[1], want[1]) and np.array_equal(got[4]["bytes"], want[4]["bytes"])
        ref_obs = want[0]
        assert all(np.array_equal(got[0][k], ref_obs[k]) for k in ref_obs)


def test_the_torchrl_env_has_one_action_tensor_and_is_the_vector_env():
    from torchrl.envs.utils import check_env_specs

    env = hc.torchrl_env("v2xr", num_envs=2, seed=2, actions="options", **TINY)
    check_env_specs(env)
    assert env.action_spec["agents", "action"].shape == (2, env.core.n_agents, env.core.n_peers)
    env.set_seed(2)
    td = env.rollout(4, break_when_any_done=False)
    venv = hc.vector_env("v2xr", num_envs=2, actions="options", **TINY)
    venv.reset(seed=2)
    for t in range(4):
        _, rew, *_ = venv.step(td["agents", "action"][:, t].numpy())
        assert torch.allclose(td["next", "agents", "reward"][:, t, :, 0], torch.from_numpy(rew).float())


def test_the_gymnasium_ego_acts_by_options_and_passes_the_checker():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("hydracollab/V2XR-v1", actions="options", **TINY)
    check_env(env.unwrapped)
    ref = gymnasium.make("hydracollab/V2XR-v1", **TINY).unwrapped
    env = env.unwrapped
    obs, _ = env.reset(seed=4)
    ref_obs, _ = ref.reset(seed=4)
    assert env.action_space == option_action_space(env.core.config) and env.ego == ref.ego
    for _ in range(3):
        choice = env.action_space.sample()
        got = env.step(choice)
        want = ref.step(cells_of(ref_obs, choice, ref.core.config))
        ref_obs = want[0]
        assert got[1] == want[1] and got[4]["bytes"] == want[4]["bytes"]
    vec = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=2, actions="options", **TINY)
    vec.reset(seed=0)
    _, rewards, *_ = vec.step(vec.action_space.sample())
    assert rewards.shape == (2,)


def test_the_learned_gate_and_the_type_oracle_act_in_the_options_env():
    from baselines import make_for

    env = hc.parallel_env("v2xr", actions="options", **TINY)
    obs, _ = env.reset(seed=0)
    for name in ("csa_gate", "type_oracle"):
        policy = make_for(env, name)
        choice = policy.act_options(obs)
        assert set(choice) == set(env.agents)
        assert all(env.action_space(a).contains(choice[a]) for a in env.agents)
    ref = hc.parallel_env("v2xr", **TINY)
    ref_obs, _ = ref.reset(seed=0)
    gate = make_for(ref, "csa_gate")
    got = env.step(make_for(env, "csa_gate").act_options(obs))
    want = ref.step(gate.act(ref_obs))  # the gate's own cells: the adaptive masks of its choice
    assert got[1] == want[1]


@pytest.mark.parametrize("actions", ["cells", "options"])
def test_pettingzoo_api_on_the_options_and_flat_envs(actions):
    parallel_api_test(hc.parallel_env("v2xr", actions=actions, flat=True, **TINY), num_cycles=3)
    if actions == "options":
        parallel_api_test(hc.parallel_env("v2xr", actions=actions, **TINY), num_cycles=3)
    else:
        parallel_api_test(hc.parallel_env("v2xr", flat="action", **TINY), num_cycles=3)


@pytest.mark.parametrize("flat", [True, "action"])
def test_the_flat_pettingzoo_env_is_the_dict_env_through_the_flat_layout(flat):
    env = hc.parallel_env("v2xr", flat=flat, **TINY)
    ref = hc.parallel_env("v2xr", **TINY)
    obs, _ = env.reset(seed=3)
    ref_obs, _ = ref.reset(seed=3)
    cfg = ref.config
    assert env.action_space("cav_0") == layout.flat_action_space(cfg)
    rng = np.random.default_rng(3)
    while env.agents:
        for a in env.agents:
            if flat is True:
                assert env.observation_space(a).contains(obs[a])
                assert np.array_equal(obs[a], layout.flatten_observation(ref_obs[a], cfg))
            else:
                assert all(np.array_equal(obs[a][k], ref_obs[a][k]) for k in ref_obs[a])
        act = random_actions(ref, rng)
        obs, rew, *_ = env.step({a: layout.flatten_action(v) for a, v in act.items()})
        ref_obs, ref_rew, *_ = ref.step(act)
        assert rew == ref_rew


OPTION_BAD = st.one_of(
    st.integers(-(2**31), -1),
    st.integers(4, 2**31),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    agent=st.integers(0, 4),
    slot=st.integers(0, 3),
    value=OPTION_BAD,
    dtype=st.sampled_from(["int8", "int16", "int32", "int64", "float64"]),
)
def test_a_bad_option_is_an_action_error_naming_the_agent_and_changes_no_state(agent, slot, value, dtype):
    env, ref = _BAD_ENVS
    env.reset(seed=7)
    ref.reset(seed=7)
    names = env.possible_agents
    good = {a: np.zeros(env.n_peers, dtype=np.int64) for a in names}
    bad = dict(good)
    info = np.iinfo(dtype) if dtype != "float64" else None
    v = value if info is None else int(np.clip(value, info.min, info.max))
    arr = np.zeros(env.n_peers, dtype=dtype)
    arr[slot] = v
    if dtype != "float64" and 0 <= v < 4:  # clipped into the valid range: not a bad action
        return
    bad[names[agent]] = arr
    with pytest.raises(ActionError, match=names[agent]):
        env.step(bad)
    got, want = env.step(good), ref.step(good)
    assert got[1] == want[1]


_BAD_ENVS = (hc.parallel_env("v2xr", actions="options", **TINY), hc.parallel_env("v2xr", actions="options", **TINY))


def test_wrong_shapes_and_agents_are_action_errors():
    env = hc.parallel_env("v2xr", actions="options", **TINY)
    env.reset(seed=0)
    names = env.possible_agents
    good = {a: np.zeros(env.n_peers, dtype=np.int64) for a in names}
    for bad, pattern in (
        ({**good, names[1]: np.zeros(env.n_peers + 1, dtype=np.int64)}, f"{names[1]}.*shape"),
        ({k: v for k, v in good.items() if k != names[0]}, f"missing.*{names[0]}"),
        ({**good, names[2]: np.full(env.n_peers, 0.5)}, f"{names[2]}.*dtype"),
        ({**good, names[2]: [[0, 1], [2]]}, f"{names[2]}"),
    ):
        with pytest.raises(ActionError, match=pattern):
            env.step(bad)
    venv = hc.vector_env("v2xr", num_envs=2, actions="options", **TINY)
    venv.reset(seed=0)
    bad = np.zeros((2, venv.n_agents, venv.n_peers), dtype=np.int64)
    bad[1, 3, 0] = 9
    with pytest.raises(ActionError, match=f"env 1, agent '{venv.possible_agents[3]}'"):
        venv.step(bad)
