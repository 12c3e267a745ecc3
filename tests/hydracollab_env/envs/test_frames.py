"""Frame sources and the env's read-only state: what a frame is before any action."""

import dataclasses

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env.envs.frame_state import FrameState
from hydracollab_env.envs.frames import LiveSource, ReplaySource, frame_source
from hydracollab_env.reward.scoring import ground_truths


def test_env_state_is_a_read_only_view_of_the_current_frame(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    assert env.frame_state is None and env.frame is None
    obs, _ = env.reset(seed=0, options={"episode": 1})
    s = env.frame_state
    assert isinstance(s, FrameState) and s.episode == 1 and s.frame.index == 0 and s.frame is env.frame
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.ap_local = np.zeros(5)
    with pytest.raises(AttributeError):
        env.frame_state = s
    with pytest.raises(ValueError, match="read-only"):
        s.ground_truth[0][:] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        s.ap_local[:] = 0.0
    want = ground_truths(s.frame, s.perception)
    assert all(np.array_equal(a, b) for a, b in zip(s.ground_truth, want))
    assert np.array_equal(obs["cav_0"]["own"], s.perception.type_confidence[0])
    assert np.array_equal(obs["cav_0"]["peers"], s.geometry.peer_conf[0])
    p, (h, w) = env.n_peers, env.grid_shape
    silent = {
        a: {"request": np.zeros(p * env.n_types, np.int8), "regions": np.zeros((p, h, w), np.int64)} for a in env.agents
    }
    env.step(silent)
    assert env.frame_state.frame.index == 1 and all(
        env.last_gt[a] is s.ground_truth[i] for i, a in enumerate(env.possible_agents)
    )


def test_replay_memo_holds_at_most_the_configured_frames_and_gives_the_same_state(small_overrides):
    cfg = hc.make_config("v2xr", **{**small_overrides, "scene": {**small_overrides["scene"], "replay_cache_frames": 3}})
    source = frame_source(cfg)
    assert isinstance(source, ReplaySource)
    rng = np.random.default_rng(0)
    first = [source.start(0, rng)] + [source.advance() for _ in range(5)]
    assert source.memo_frames == 3
    again = [source.start(0, rng)] + [source.advance() for _ in range(5)]
    for a, b in zip(first, again):
        assert a.frame.index == b.frame.index and np.array_equal(a.ap_local, b.ap_local)
        assert np.array_equal(a.geometry.peer_conf, b.geometry.peer_conf)
        assert a.geometry.peer_conf is not b.geometry.peer_conf  # fresh maps: never aliased


def test_a_bad_episode_index_is_refused_before_anything_changes(small_overrides):
    cfg = hc.make_config("v2xr", **small_overrides)
    source = frame_source(cfg)
    rng = np.random.default_rng(0)
    state = source.start(1, rng)
    with pytest.raises(ValueError, match=r"expected 0\.\.2, got 3"):
        source.start(3, rng)
    assert source.advance().frame.index == state.frame.index + 1
    assert isinstance(frame_source(hc.make_config("v2xr", scene={"mode": "live"})), LiveSource)
