import dataclasses
import warnings

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.sensing import perception_store
from hydracollab_env.sensing.perception import perceive
from hydracollab_env.sensing.perception_store import PerceptionStore, PerceptionStoreError, perception_key
from hydracollab_env.world.scene import SceneBank


@pytest.fixture()
def cfg(tmp_path):
    return make_config(
        "v2xr", scene={"cache_dir": str(tmp_path), "bank_episodes": {"train": 2, "test": 2}}, episode={"max_cycles": 6}
    )


def same_perception(a, b) -> bool:
    """Every array of two FramePerceptions equal, dtypes included."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in ("detections", "splats"):
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if not (np.array_equal(u, v) and u.dtype == v.dtype):
                    return False
        elif f.name == "local_boxes":
            if len(x) != len(y) or not all(np.array_equal(u, v) and u.dtype == v.dtype for u, v in zip(x, y)):
                return False
        elif isinstance(x, np.ndarray) and not (np.array_equal(x, y) and x.dtype == y.dtype):
            return False
    return True


@pytest.mark.parametrize("scenario", ["v2xr", "v2x_radar", "uav"])
def test_every_stored_frame_equals_its_sensed_perception(tmp_path, scenario):
    cfg = make_config(
        scenario,
        scene={"cache_dir": str(tmp_path), "bank_episodes": {"train": 1, "test": 2}},
        episode={"max_cycles": 4},
    )
    bank = SceneBank.get(cfg, "test", progress=False)
    store = PerceptionStore.get(cfg, "test", bank, progress=False)
    loaded = PerceptionStore.load(PerceptionStore.path_for(cfg, "test"), cfg, "test", bank)
    for k, episode in enumerate(bank.episodes):
        for i in range(episode.n_frames):
            frame = episode.frame(i)
            sensed = perceive(frame, cfg)
            assert same_perception(sensed, store.perception(k, frame, cfg))
            assert same_perception(sensed, loaded.perception(k, frame, cfg))
    assert (store.conf_value > 0).all() and store.det_cut[-1] == len(store.det_boxes)


def test_a_frame_outside_its_episode_is_an_index_error(cfg):
    bank = SceneBank.get(cfg, "test", progress=False)
    store = PerceptionStore.get(cfg, "test", bank, progress=False)
    with pytest.raises(IndexError, match="episode 0 has no frame 7"):
        store.perception(0, dataclasses.replace(bank.episodes[0].frame(0), index=7), cfg)


def test_the_key_follows_what_perception_reads_and_ignores_how_frames_are_served(cfg):
    same = [
        {"reward": {"gamma": 3.0}},
        {"channel": {"mode": "shared"}},
        {"comm": {"budget_bytes": 1000.0}},
        {"scene": {"replay_cache_frames": 0, "mode": "live"}},
    ]
    for over in same:
        assert perception_key(make_config("v2xr", **over)) == perception_key(make_config("v2xr")), over
    other = [
        {"sensors": {"occlusion_samples": 8}},
        {"bev": {"det_threshold": 0.2}},
        {"scene": {"weather": "fog"}},
        {"agents": {"cav_grid_ahead_m": 10.0}},
    ]
    for over in other:
        assert perception_key(make_config("v2xr", **over)) != perception_key(make_config("v2xr")), over


def test_a_truncated_store_is_refused_then_rebuilt_with_a_warning(cfg):
    bank = SceneBank.get(cfg, "test", progress=False)
    first = PerceptionStore.get(cfg, "test", bank, progress=False)
    path = PerceptionStore.path_for(cfg, "test")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(PerceptionStoreError, match="truncated"):
        PerceptionStore.load(path, cfg, "test", bank)
    with pytest.warns(UserWarning, match="rebuilding"):
        again = PerceptionStore.get(cfg, "test", bank, progress=False)
    assert np.array_equal(again.det_boxes, first.det_boxes)
    PerceptionStore.load(path, cfg, "test", bank)  # whole again


@pytest.mark.parametrize(
    "field, change",
    [
        ("det_cut", lambda a: a[::-1].copy()),  # not monotone
        ("conf_index", lambda a: a + 10**9),  # cells outside the maps
        ("conf_value", lambda a: a * 0 + 2.0),  # confidences above 1
        ("det_agent", lambda a: a + 99),  # no such agent
        ("boxes", lambda a: a * np.nan),  # not finite
        ("frame_cut", lambda a: a[:-1]),  # episodes missing
    ],
)
def test_a_store_with_inconsistent_arrays_is_rebuilt_with_a_warning(cfg, field, change):
    bank = SceneBank.get(cfg, "test", progress=False)
    PerceptionStore.get(cfg, "test", bank, progress=False)
    path = PerceptionStore.path_for(cfg, "test")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[field] = change(arrays[field])
    np.savez_compressed(path, **arrays)
    with pytest.raises(PerceptionStoreError, match=field):
        PerceptionStore.load(path, cfg, "test", bank)
    with pytest.warns(UserWarning, match="rebuilding"):
        PerceptionStore.get(cfg, "test", bank, progress=False)
    PerceptionStore.load(path, cfg, "test", bank)


def test_a_store_of_other_sensing_code_is_rebuilt(cfg, monkeypatch):
    bank = SceneBank.get(cfg, "test", progress=False)
    PerceptionStore.get(cfg, "test", bank, progress=False)
    monkeypatch.setattr(perception_store, "package_code_key", lambda: "edited-sensors")
    with pytest.raises(PerceptionStoreError, match="code_key"):
        PerceptionStore.load(PerceptionStore.path_for(cfg, "test"), cfg, "test", bank)
    with pytest.warns(UserWarning, match="rebuilding"):
        PerceptionStore.get(cfg, "test", bank, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PerceptionStore.load(PerceptionStore.path_for(cfg, "test"), cfg, "test", bank)


def test_a_cache_that_refuses_the_write_keeps_the_store_in_memory_with_one_warning(cfg, monkeypatch):
    bank = SceneBank.get(cfg, "test", progress=False)

    def refuse(self, path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(PerceptionStore, "save", refuse)
    monkeypatch.setattr(perception_store, "_IN_MEMORY", {})
    with pytest.warns(UserWarning, match="keeping it in memory"):
        first = PerceptionStore.get(cfg, "test", bank, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = PerceptionStore.get(cfg, "test", bank, progress=False)
    assert again is first and not PerceptionStore.path_for(cfg, "test").exists()


def test_a_cold_replay_senses_only_to_build_the_store_and_matches_live_mode(cfg, monkeypatch):
    """Cold replay (no memo) senses each frame of the split once, building the store, and then
    never again; its observations and rewards are those of live mode on the same scene."""
    from hydracollab_env.envs import frames

    over = {"scene": {"cache_dir": cfg.scene.cache_dir, "bank_episodes": {"train": 2, "test": 2}}}
    over["episode"] = {"max_cycles": 6}
    replay = hc.parallel_env("v2xr", **{**over, "scene": {**over["scene"], "replay_cache_frames": 0}})
    live = hc.parallel_env("v2xr", **{**over, "scene": {**over["scene"], "mode": "live"}})
    sensed = []
    real = perceive

    def counting(frame, config):
        sensed.append(frame.index)
        return real(frame, config)

    monkeypatch.setattr(perception_store, "perceive", counting)
    monkeypatch.setattr(frames, "perceive", counting)
    obs_r, _ = replay.reset(seed=0, options={"episode": 1})
    assert len(sensed) == 2 * 7  # the store: both episodes' 7 frames
    obs_l, _ = live.reset(seed=0, options={"episode": 1})
    rng = np.random.default_rng(0)
    while replay.agents:
        act = {
            a: {"request": rng.integers(0, 2, replay.n_peers * replay.n_types), "regions": rng.integers(0, 3, s.shape)}
            for a, s in ((a, replay.action_space(a)["regions"]) for a in replay.agents)
        }
        obs_r, rew_r, _, _, _ = replay.step(act)
        obs_l, rew_l, _, _, _ = live.step(act)
        assert rew_r == rew_l
        for a in obs_r:
            for k in obs_r[a]:
                assert np.array_equal(obs_r[a][k], obs_l[a][k]), (a, k)
    assert len(sensed) == 2 * 7 + 7  # live sensed its own 7 frames; replay nothing more
