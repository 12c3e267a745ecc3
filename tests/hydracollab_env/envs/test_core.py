"""The vector env is B single envs stepped together: the same numbers, step for step."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env.decision.actions import ActionError
from hydracollab_env.reward.scoring import INFO_KEYS, info_keys

B = 4


def batched_actions(venv, rng) -> dict:
    s = venv.action_space
    return {
        "request": rng.integers(0, 2, s["request"].shape).astype(np.int8),
        "regions": rng.integers(0, 3, s["regions"].shape).astype(np.int64),
    }


def one_env_actions(actions: dict, b: int, agents: list) -> dict:
    return {a: {"request": actions["request"][b, k], "regions": actions["regions"][b, k]} for k, a in enumerate(agents)}


def assert_obs_equal(batch: dict, b: int, single: dict, agents: list) -> None:
    for k, a in enumerate(agents):
        for key, value in single[a].items():
            assert np.array_equal(batch[key][b, k], value), (b, a, key)


LINK = {"loss": 0.6, "latency_frames": 2, "pose_noise_m": 0.3, "pose_noise_deg": 0.3}


@pytest.mark.parametrize(
    "mode, comm, channel, fusion",
    [
        ("replay", {}, {}, {}),
        ("live", {}, {}, {}),
        ("replay", {"budget_bytes": 2e4}, {}, {}),
        ("replay", {"fusion": "max"}, {}, {}),
        ("replay", {}, LINK, {}),  # loss, latency and pose error: per scene, the same draws
        ("replay", {}, LINK, {"compensation": "none"}),
        ("replay", {}, LINK, {"age_weight": 0.07}),  # velocity compensation (the default) and age weights
        ("replay", {}, {**LINK, "mode": "shared", "rate_mbps": 1.0}, {"age_weight": 0.07}),
        ("replay", {"max_peers": 2, "range_m": 60.0}, {}, {}),  # K nearest in range, empty slots
        ("replay", {"max_peers": 6}, {**LINK, "mode": "shared", "rate_mbps": 3.0}, {}),  # K > A - 1: padded
    ],
)
def test_b_scenes_give_exactly_what_b_single_envs_give_across_auto_resets(mode, comm, channel, fusion, small_overrides):
    # the vector env runs one exchange over all B x A agents (merge_scenes); budgets, max fusion and link effects too
    over = {**small_overrides, "scene": {**small_overrides["scene"], "mode": mode}, "episode": {"max_cycles": 5}}
    over["comm"] = {**small_overrides.get("comm", {}), **comm}
    over["channel"] = channel
    over["fusion"] = fusion
    venv = hc.vector_env("v2xr", num_envs=B, **over)
    envs = [hc.parallel_env("v2xr", **over) for _ in range(B)]
    agents = venv.possible_agents
    episodes = [0, 1, 2, 1]
    obs, info = venv.reset(seed=7, options={"episode": episodes})
    singles = [e.reset(seed=7 + b, options={"episode": episodes[b]})[0] for b, e in enumerate(envs)]
    for b in range(B):
        assert_obs_equal(obs, b, singles[b], agents)
    assert all(np.all(info[k] == 0) for k in INFO_KEYS)
    rng = np.random.default_rng(0)
    for t in range(12):  # two auto-resets: episode ends at steps 5 and 10
        actions = batched_actions(venv, rng)
        obs, rew, term, trunc, info = venv.step(actions)
        assert rew.shape == (B, len(agents)) and not term.any()
        for b, env in enumerate(envs):
            o, r, _, tr, inf = env.step(one_env_actions(actions, b, agents))
            for k, a in enumerate(agents):
                assert rew[b, k] == r[a] and trunc[b, k] == tr[a]
                assert all(np.all(info[key][b, k] == inf[a][key]) for key in info_keys(venv.config)), (t, b, a)
                assert np.array_equal(venv.last_detections[b][k], env.last_detections[a])
            if tr[agents[0]]:
                assert info["_final"][b]
                assert_obs_equal(info["final_observation"], b, o, agents)
                o, _ = env.reset()
            assert_obs_equal(obs, b, o, agents)
        assert info["_final"].sum() == (B if t in (4, 9) else 0)


def test_batched_actions_are_checked_whole_and_errors_name_the_env_and_agent(small_overrides):
    venv = hc.vector_env("v2xr", num_envs=2, **small_overrides)
    venv.reset(seed=0)
    good = batched_actions(venv, np.random.default_rng(0))
    bad = {**good, "regions": good["regions"].copy()}
    bad["regions"][1, 3, 0, 0, 0] = 5
    with pytest.raises(ActionError, match="env 1, agent 'cav_3'"):
        venv.step(bad)
    with pytest.raises(ActionError, match="expected shape"):
        venv.step({**good, "request": good["request"][:1]})
    frames = [s.frame.index for s in venv.states]
    venv.step(good)  # the failed steps changed nothing
    assert [s.frame.index for s in venv.states] == [f + 1 for f in frames]
    assert venv.observation_space["peers"].shape == (2, 5, 4, 3, 32, 128)


def test_sub_envs_share_one_scene_bank_and_memo(small_overrides):
    venv = hc.vector_env("v2xr", num_envs=3, **small_overrides)
    venv.reset(seed=0, options={"episode": 0})
    stores = {id(s.store) for s in venv.sources}
    assert len(stores) == 1 and venv.sources[0].memo_frames == 1  # three sub-envs on one frame: memoised once


def test_a_bad_episode_in_a_batched_reset_changes_no_sub_env(small_overrides):
    venv = hc.vector_env("v2xr", num_envs=2, **small_overrides)
    venv.reset(seed=0, options={"episode": [0, 1]})
    before = [(s.episode, s.frame.index) for s in venv.states]
    with pytest.raises(ValueError, match="episode 9 of sub-env 1: reset options"):
        venv.reset(seed=5, options={"episode": [2, 9]})
    assert [(s.episode, s.frame.index) for s in venv.states] == before


@pytest.mark.parametrize("mode", ["replay", "live"])
def test_a_restored_snapshot_continues_exactly_across_auto_resets(mode, small_overrides):
    import json

    over = {**small_overrides, "scene": {**small_overrides.get("scene", {}), "mode": mode}}
    a = hc.vector_env("v2xr", num_envs=2, **over)
    a.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(3):
        a.step(batched_actions(a, rng))
    snap = json.loads(json.dumps(a.snapshot()))  # what a checkpoint carries
    state = rng.bit_generator.state
    b = hc.vector_env("v2xr", num_envs=2, **over)
    obs_b = b.restore(snap)
    assert all(np.array_equal(obs_b[k], a.observations(a._peer_buffer())[k]) for k in obs_b if k != "peers")
    steps = 2 * a.config.episode.max_cycles  # through at least one auto-reset
    ra, rb = np.random.default_rng(), np.random.default_rng()
    ra.bit_generator.state = rb.bit_generator.state = state
    for _ in range(steps):
        out_a, out_b = a.step(batched_actions(a, ra)), b.step(batched_actions(b, rb))
        assert np.array_equal(out_a[1], out_b[1])
        assert all(np.array_equal(out_a[0][k], out_b[0][k]) for k in out_a[0])
        assert np.array_equal(out_a[4]["frame"], out_b[4]["frame"])


def test_a_snapshot_with_messages_in_flight_is_refused_not_silently_inexact(small_overrides):
    # issue 23: snapshot() / restore() dropped the messages in flight with latency_frames > 0 (rewards
    # after a restore differed by up to 0.057 within 3 steps), though the docstring promised exactness
    venv = hc.vector_env("v2xr", num_envs=2, channel={"latency_frames": 2}, **small_overrides)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="latency_frames = 2"):
        venv.snapshot()
    plain = hc.vector_env("v2xr", num_envs=2, **small_overrides)
    plain.reset(seed=0)
    with pytest.raises(ValueError, match="latency_frames = 2"):
        venv.restore(plain.snapshot())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    bad=st.one_of(
        st.floats(allow_nan=True), st.text(max_size=3), st.booleans(), st.integers(max_value=-1),
        st.lists(st.integers(0, 9), min_size=3, max_size=3), st.lists(st.floats(0.5, 2.0), min_size=2, max_size=2),
    )
)  # fmt: skip
def test_regression_a_bad_seed_or_count_is_refused_by_name_and_reseeds_nothing(small_overrides, bad):
    """Issue 35 item 22: a float, string, bool or negative seed (or a list of them, or of the wrong length)
    and a non-integer num_envs were coerced or failed inside numpy; each is a ValueError naming it, and
    the env's next seeded episode is the one it would have been."""
    over = {**small_overrides, "episode": {"max_cycles": 3}}
    env, ref = hc.vector_env("v2xr", num_envs=2, **over), hc.vector_env("v2xr", num_envs=2, **over)
    env.reset(seed=4)
    ref.reset(seed=4)
    with pytest.raises(ValueError, match="vector_env reset seed"):
        env.reset(seed=bad)
    with pytest.raises(ValueError, match="num_envs"):
        hc.vector_env("v2xr", num_envs=bad if not isinstance(bad, int) or isinstance(bad, bool) else 0, **over)
    a = {"request": np.zeros((2, 5, 12), dtype=np.int8), "regions": np.zeros((2, 5, 4, 32, 128), dtype=np.int8)}
    assert np.array_equal(env.step(a)[1], ref.step(a)[1])
