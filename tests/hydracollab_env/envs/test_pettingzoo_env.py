import warnings

import numpy as np
import pytest
from conftest import SMALL
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, state_test

import hydracollab_env as hc
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.envs.pettingzoo_env import INFO_KEYS, ActionError
from hydracollab_env.reward.scoring import info_keys
from hydracollab_env.scenarios import PRESETS

#: every check below runs on every preset
preset = pytest.mark.parametrize("scenario", PRESETS)


def make(scenario="v2xr", **kw):
    over = {k: dict(v) for k, v in SMALL.items()}
    for k, v in kw.items():
        over[k] = {**over.get(k, {}), **v} if isinstance(v, dict) else v
    return hc.parallel_env(scenario, **over)


def rollout(env, seed, options=None):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options=options)
    trace = [(obs, info)]
    while env.agents:
        trace.append(env.step(random_actions(env, rng)))
    return trace


def assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b))


@preset
def test_pettingzoo_parallel_api(scenario):
    parallel_api_test(make(scenario), num_cycles=15)


@preset
def test_pettingzoo_seed_test(scenario):
    parallel_seed_test(lambda: make(scenario))


def test_pettingzoo_max_cycles_test_on_the_module():
    max_cycles_test(hc)


@preset
def test_pettingzoo_state_test_passes_without_a_warning(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo's state checks warn on a bad shape, class or zeros
        state_test(hc.env(scenario, **SMALL), make(scenario), num_cycles=5)


def test_state_is_every_agents_own_maps_in_agent_order_and_a_copy():
    env = make("v2xr")
    with pytest.raises(RuntimeError, match="before reset"):
        env.state()
    obs, _ = env.reset(seed=3)
    state = env.state()
    t = env.n_types
    assert state.shape == env.state_space.shape == (len(env.possible_agents) * t, *env.grid_shape)
    assert state.dtype == np.float32 and env.state_space.contains(state)
    for i, a in enumerate(env.possible_agents):
        assert np.array_equal(state[i * t : (i + 1) * t], obs[a]["own"])
    state[:] = 0.5  # a copy: the env's observation is untouched
    assert not np.array_equal(env.state(), state)
    obs, *_ = env.step(random_actions(env, np.random.default_rng(0)))
    assert np.array_equal(env.state()[:t], obs[env.possible_agents[0]]["own"])


def test_render_mode_must_be_one_the_metadata_lists_and_human_draws_a_window():
    assert make("v2xr").metadata["render_modes"] == ["human", "rgb_array"]
    with pytest.raises(ValueError, match="ansi.*human"):
        make("v2xr", render_mode="ansi")
    env = make("v2xr", render_mode="human")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # headless (Agg): drawn, not shown, and no "cannot show" warning
        assert env.render() is None
        assert env.render() is None
    image = env._window["artist"].get_array()
    assert image.ndim == 3 and image.shape[2] == 3 and image.std() > 0
    env.close()
    assert env._window == {}


@preset
def test_pettingzoo_aec_api_and_render(scenario):
    api_test(hc.env(scenario, **SMALL), num_cycles=10)
    render_test(lambda render_mode=None: hc.env(scenario, render_mode=render_mode, **SMALL))


#: torchrl's wrapper on 18 agents takes ~1 min: the crowded preset's check runs in the claims tier
@pytest.mark.parametrize(
    "scenario", [pytest.param(p, marks=pytest.mark.claims) if p == "v2xr_dense" else p for p in PRESETS]
)
@pytest.mark.slow
def test_torchrl_wrapper_passes_check_env_specs_and_rolls_out(scenario):
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    env = PettingZooWrapper(env=make(scenario), return_state=False, use_mask=False)
    check_env_specs(env)
    td = env.rollout(15, break_when_any_done=False)
    assert td.batch_size[0] == 15
    counts = {k: n for k, n in hc.make_config(scenario).agents.counts.items() if n}
    assert {g: len(m) for g, m in env.group_map.items()} == counts
    for group, n in counts.items():
        assert td["next", group, "reward"].shape[-2:] == (n, 1)


@preset
@pytest.mark.parametrize("mode", ["replay", "live"])
def test_same_seed_same_whole_episode(scenario, mode):
    a = rollout(make(scenario, scene={"mode": mode}), 7)
    b = rollout(make(scenario, scene={"mode": mode}), 7)
    assert len(a) == 13
    assert_same(a, b)


@preset
def test_replay_gives_the_same_observations_as_live(scenario):
    for ep in range(2):
        live = rollout(make(scenario, scene={"mode": "live"}), 3, {"episode": ep})
        replay = rollout(make(scenario, scene={"mode": "replay"}), 3, {"episode": ep})
        assert_same(live, replay)


#: (agents, peer slots, feature types, grid rows, grid cols) of each preset
SHAPES = {
    "v2xr": (5, 4, 3, 32, 128),
    "v2x_radar": (2, 1, 3, 128, 128),
    "uav": (5, 4, 5, 64, 64),
    "v2xr_dense": (18, 6, 3, 32, 128),
}


@preset
def test_spaces_are_cached_and_observations_belong_to_them(scenario):
    env = make(scenario)
    a = env.possible_agents[0]
    assert env.observation_space(a) is env.observation_space(a)
    assert env.action_space(a) is env.action_space(a)
    obs, _ = env.reset(seed=0)
    for agent, o in obs.items():
        assert env.observation_space(agent).contains(o)
    n, p, t, h, w = SHAPES[scenario]
    assert len(env.possible_agents) == n
    assert obs[a]["peers"].shape == (p, t, h, w) and obs[a]["available"].shape == ((p + 1) * t,)
    assert env.unwrapped.config.scenario == scenario


@preset
def test_info_keys_present_at_reset_as_zeros_and_numeric_every_step(scenario):
    env = make(scenario)
    _, info = env.reset(seed=1)
    for a in env.agents:
        assert set(INFO_KEYS) <= set(info[a]) and all(v == 0.0 for v in info[a].values())
    _, _, _, _, info = env.step(random_actions(env, np.random.default_rng(0)))
    for inf in info.values():
        assert set(inf) == set(info_keys(env.unwrapped.config)) >= set(INFO_KEYS)
        assert all(isinstance(v, float) for v in inf.values())


@preset
@pytest.mark.parametrize("baseline", ["none", "local"])
def test_reward_equals_its_terms_and_ap_is_a_fraction(scenario, baseline):
    env = make(scenario, reward={"baseline": baseline, "gamma": 0.3})
    rng = np.random.default_rng(2)
    env.reset(seed=2)
    while env.agents:
        _, rew, _, _, info = env.step(random_actions(env, rng))
        for a, r in rew.items():
            i = info[a]
            assert 0.0 <= i["ap"] <= 1.0 and 0.0 <= i["ap_local"] <= 1.0
            want = i["ap"] - (i["ap_local"] if baseline == "local" else 0.0) - 0.3 * i["bytes"] / 1e6
            assert r == pytest.approx(want, abs=1e-12)
            assert r == pytest.approx(i["reward_ap"] + i["reward_baseline"] + i["reward_bytes"], abs=1e-12)
            assert i["bytes"] == i["bytes_inter"] + i["bytes_late"] <= i["bytes_requested"]


@preset
def test_bytes_never_exceed_a_budget_in_the_env(scenario):
    env = make(scenario, comm={"budget_bytes": 5e4})
    obs, _ = env.reset(seed=3)
    assert obs[env.possible_agents[0]]["budget"][0] == pytest.approx(5e4 / env.max_frame_bytes)
    rng = np.random.default_rng(3)
    while env.agents:
        _, _, _, _, info = env.step(random_actions(env, rng))
        assert all(i["bytes"] <= 5e4 for i in info.values())


def _with(a, agent, **fields):
    return {**a, agent: {**a[agent], **fields}}


#: (corruption of a good joint action, error pattern); `n` = the preset's agent names
BAD = [
    (lambda a, n: _with(a, n[0], request=a[n[0]]["request"][:-1]), r"{0}.*request.*shape"),
    (lambda a, n: _with(a, n[1], regions=a[n[1]]["regions"][0]), r"{1}.*regions.*shape"),
    (lambda a, n: _with(a, n[0], regions=a[n[0]]["regions"].astype(float) + 0.5), r"{0}.*regions.*dtype"),
    (lambda a, n: _with(a, n[-1], regions=np.full_like(a[n[-1]]["regions"], np.nan, dtype=float)), r"{-1}.*NaN"),
    (lambda a, n: _with(a, n[-1], regions=a[n[-1]]["regions"] + 3), r"{-1}.*regions.*\[0, 2\]"),
    (lambda a, n: _with(a, n[1], request=a[n[1]]["request"] - 2), r"{1}.*request.*\[0, 1\]"),
    (lambda a, n: {k: v for k, v in a.items() if k != n[-1]}, r"missing.*{-1}"),
    (lambda a, n: {**a, "cav_99": a[n[0]]}, r"unknown agent.*cav_99"),
    (lambda a, n: {**a, n[0]: {"request": a[n[0]]["request"]}}, r"{0}.*keys"),
    (lambda a, n: [1, 2], r"expected a dict"),
]


@preset
@pytest.mark.parametrize("case", range(len(BAD)))
def test_bad_actions_raise_a_clear_error_and_change_no_state(scenario, case):
    corrupt, pattern = BAD[case]
    env, ref = make(scenario), make(scenario)
    env.reset(seed=4)
    ref.reset(seed=4)
    names = env.possible_agents
    message = pattern.replace("{0}", names[0]).replace("{1}", names[1]).replace("{-1}", names[-1])
    good = random_actions(env, np.random.default_rng(4))
    with pytest.raises(ActionError, match=message):
        env.step(corrupt(good, names))
    assert_same(env.step(good), ref.step(good))


def test_step_after_the_end_and_bad_episode_are_errors():
    env = make(episode={"max_cycles": 1})
    env.reset(seed=0)
    env.step(random_actions(env, np.random.default_rng(0)))
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    with pytest.raises(ValueError, match="episode"):
        env.reset(options={"episode": 99})


@preset
def test_render_returns_an_rgb_frame_headless(scenario):
    env = make(scenario, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(random_actions(env, np.random.default_rng(0)))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.std() > 10  # something is drawn


def test_replay_cache_changes_nothing_and_is_not_aliased_by_observations():
    cached, plain = make(), make(scene={"replay_cache_frames": 0})
    first = rollout(cached, 5, {"episode": 1})
    for obs in first[0][0].values():  # a user scribbling on observations must not reach the cache
        obs["own"][:] = 7.0
        obs["peers"][:] = 7.0
    again = rollout(cached, 5, {"episode": 1})
    assert cached.source.memo_frames > 0
    assert_same(again, rollout(plain, 5, {"episode": 1}))


@pytest.mark.parametrize("bad", ["a", float("nan"), 1.5, True, "3"])
def test_regression_a_bad_reset_episode_is_refused_naming_it_and_reseeds_nothing(bad):
    env = make()
    env.reset(seed=3)
    state = env.core.rngs[0].bit_generator.state
    with pytest.raises(ValueError, match=r"options\['episode'\]"):
        env.reset(seed=99, options={"episode": bad})
    assert env.core.rngs[0].bit_generator.state == state  # the failed reset did not reseed first
    with pytest.raises(ValueError, match="reset options: expected a dict"):
        env.reset(seed=99, options="abc")
    assert env.core.rngs[0].bit_generator.state == state


def test_regression_a_grad_tensor_or_a_ragged_list_as_an_action_is_an_action_error():
    torch = pytest.importorskip("torch")
    env = make()
    env.reset(seed=0)
    actions = random_actions(env, np.random.default_rng(0))
    frame = env.frame.index
    a = env.agents[0]
    grad = {**actions, a: {**actions[a], "request": torch.ones(actions[a]["request"].shape, requires_grad=True)}}
    with pytest.raises(ActionError, match=rf"action\['{a}'\]\['request'\]"):
        env.step(grad)
    ragged = {**actions, a: {**actions[a], "regions": [[0, 1], [2]]}}
    with pytest.raises(ActionError, match=rf"action\['{a}'\]\['regions'\]"):
        env.step(ragged)
    assert env.frame.index == frame


def test_big_endian_actions_are_read_by_value_in_both_envs():
    # issue 23: the range check read a byte-swapped view: 2 << 56 as ">i8" passed as "nothing", a valid
    # big-endian action crashed the vector env and was refused by the single env
    env = hc.parallel_env("v2xr", **SMALL)
    venv = hc.vector_env("v2xr", num_envs=2, **SMALL)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    venv.reset(seed=0, options={"episode": [0, 0]})
    rng = np.random.default_rng(0)
    native = random_actions(env, rng)
    swapped = {a: {k: v.astype(v.dtype.newbyteorder(">")) for k, v in act.items()} for a, act in native.items()}
    _, r_native, _, _, i_native = env.step(native)
    env.reset(seed=0, options={"episode": 0})
    _, r_swapped, _, _, i_swapped = env.step(swapped)
    assert r_native == r_swapped and [i["bytes"] for i in i_native.values()] == [i["bytes"] for i in i_swapped.values()]
    batch = {k: np.stack([np.stack([swapped[a][k] for a in env.possible_agents])] * 2) for k in ("request", "regions")}
    _, rewards, *_ = venv.step(batch)
    assert np.allclose(rewards[0], [r_native[a] for a in env.possible_agents])
    bad = {a: dict(act) for a, act in native.items()}
    bad["cav_0"]["regions"] = np.full(env.action_space("cav_0")["regions"].shape, 2 << 56, dtype=">i8")
    with pytest.raises(ActionError, match="values must lie in"):
        env.step(bad)
    big = {k: v.copy() for k, v in batch.items()}
    big["regions"] = big["regions"].astype(">i8")
    big["regions"][1, 2, 0, 0, 0] = 2 << 56
    with pytest.raises(ActionError, match="env 1, agent 'cav_2'"):
        venv.step(big)


def test_the_versioned_module_is_v1_and_v0_names_it():
    from hydracollab_env import hydracollab_v1

    assert hydracollab_v1.parallel_env("v2xr", **SMALL).metadata["name"] == "hydracollab_v1"
    with pytest.raises(ImportError, match="hydracollab_v1"):
        from hydracollab_env import hydracollab_v0  # noqa: F401


@pytest.mark.parametrize("actions", ["options", "cells"])
def test_the_aec_env_refuses_a_bad_action_when_it_is_given_names_the_agent_and_stays_usable(actions):
    """Hardening IV, 10: cav_0's bad action was buffered and raised at the cycle's last agent, then on
    every step until reset()."""
    env, ref = hc.env("v2xr", actions=actions, **SMALL), hc.env("v2xr", actions=actions, **SMALL)
    env.reset(seed=3)
    ref.reset(seed=3)
    p = env.unwrapped.n_peers
    good = np.zeros(p, dtype=np.int64) if actions == "options" else env.action_space("cav_0").sample()
    bad = np.array([9] + [0] * (p - 1)) if actions == "options" else {"request": good["request"]}
    first = env.agent_selection
    with pytest.raises(ActionError, match=first):
        env.step(bad)
    assert env.agent_selection == first  # nothing buffered, the same agent still to act
    for e in (env, ref):
        for _ in range(len(e.agents)):
            e.step(good)
    assert env.rewards == ref.rewards
    for a in env.agents:
        assert all(np.array_equal(env.observe(a)[k], ref.observe(a)[k]) for k in ref.observe(a))
    last = env.agents[-1]
    for _ in range(len(env.agents) - 1):
        env.step(good)
    assert env.agent_selection == last
    with pytest.raises(ActionError, match=last):  # the cycle's last agent too, before the parallel step
        env.step(bad)
    env.step(good)
    for _ in range(len(ref.agents)):
        ref.step(good)
    assert env.rewards == ref.rewards
