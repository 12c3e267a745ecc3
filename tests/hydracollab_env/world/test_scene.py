import json
import os
import warnings

import numpy as np
import pytest

from hydracollab_env import make_config
from hydracollab_env.world.scene import BankError, CacheError, LiveScene, SceneBank, simulate_episode


@pytest.fixture()
def cfg(tmp_path):
    return make_config(
        "v2xr", scene={"cache_dir": str(tmp_path), "bank_episodes": {"train": 2, "test": 2}}, episode={"max_cycles": 6}
    )


def test_live_traffic_is_deterministic_per_seed_and_differs_across_seeds(cfg):
    scene = LiveScene(cfg)
    a = simulate_episode(scene, 5, 8)
    b = simulate_episode(scene, 5, 8)
    c = simulate_episode(scene, 6, 8)
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.agent_pose, b.agent_pose)
    assert a.boxes.shape != c.boxes.shape or not np.array_equal(a.boxes, c.boxes)


def test_connected_vehicles_are_traffic_and_the_rsu_stands_still(cfg):
    ep = simulate_episode(LiveScene(cfg), 11, 10)
    cav = ep.agent_vehicle[:4]
    assert np.all(cav >= 0) and ep.agent_vehicle[4] == -1
    assert np.array_equal(ep.agent_pose[:, :4, :2], ep.boxes[:, cav, :2])  # a CAV is its own vehicle
    assert np.all(ep.agent_pose[-1, :4, 0] > ep.agent_pose[0, :4, 0] + 10)  # they drive (IDM)
    assert np.all(ep.agent_pose[:, 4] == ep.agent_pose[0, 4])
    assert ep.is_truck.sum() >= 2 and np.all(ep.boxes[0, ep.is_truck, 2] == cfg.scene.truck_length_m)


def test_bank_round_trip_without_pickles(cfg):
    bank = SceneBank.generate(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    bank.save(path, cfg)
    with np.load(path, allow_pickle=False) as z:
        assert json.loads(str(z["meta"]))["format_version"] >= 1
        assert json.loads(str(z["config"]))["scenario"] == "v2xr"
    loaded = SceneBank.load(path, cfg, "test")
    assert [e.seed for e in loaded.episodes] == [cfg.scene.test_seed_start + k for k in range(2)]
    for a, b in zip(bank.episodes, loaded.episodes):
        assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.agent_pose, b.agent_pose)
        assert np.array_equal(a.is_truck, b.is_truck) and np.array_equal(a.agent_vehicle, b.agent_vehicle)


def test_train_and_test_banks_use_disjoint_seeds(cfg):
    tr = SceneBank.get(cfg, "train", progress=False)
    te = SceneBank.get(cfg, "test", progress=False)
    assert not {e.seed for e in tr.episodes} & {e.seed for e in te.episodes}


def test_truncated_bank_is_refused_then_rebuilt(cfg):
    SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(BankError, match="truncated"):
        SceneBank.load(path, cfg, "test")
    with pytest.warns(UserWarning, match="rebuilding"):
        bank = SceneBank.get(cfg, "test", progress=False)
    assert len(bank) == 2
    SceneBank.load(path, cfg, "test")  # the rebuilt file is whole again


@pytest.mark.parametrize("meta", ["[1, 2]", '"a string"', "[" * 100_000 + "]" * 100_000, "null"])
def test_regression_a_bank_whose_meta_is_no_json_object_is_refused_then_rebuilt(cfg, meta):
    """Issue 35 item 17: a meta that is a JSON list, a string or deeply nested raised AttributeError or
    RecursionError instead of being rebuilt."""
    SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array(meta)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(BankError):
        SceneBank.load(path, cfg, "test")
    with pytest.warns(UserWarning, match="rebuilding"):
        bank = SceneBank.get(cfg, "test", progress=False)
    assert len(bank) == 2
    SceneBank.load(path, cfg, "test")


def test_bank_made_with_another_configuration_is_refused(cfg, tmp_path):
    SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    other = make_config(
        "v2xr", scene={"cache_dir": str(tmp_path), "bank_episodes": {"train": 2, "test": 2}}, episode={"max_cycles": 9}
    )
    with pytest.raises(BankError, match="does not match"):
        SceneBank.load(path, other, "test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SceneBank.load(path, cfg, "test")


def test_an_intersection_scene_leaves_highway_traffic_of_the_same_process_unchanged():
    from hydracollab_env.world.scene import LiveScene, simulate_episode

    highway = make_config("v2xr")
    before = simulate_episode(LiveScene(highway), 11, 6)
    simulate_episode(LiveScene(make_config("v2x_radar")), 11, 6)  # highway-env writes IDM constants onto the class
    after = simulate_episode(LiveScene(highway), 11, 6)
    assert np.array_equal(before.boxes, after.boxes)


def test_regression_a_bank_with_corrupt_compressed_data_is_rebuilt_with_a_warning(cfg):
    import zipfile

    first = SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:  # overwrite the middle of the boxes member's compressed bytes
        info = z.getinfo("boxes.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 64
    rng = np.random.default_rng(0)
    data[start : start + 256] = rng.integers(0, 256, 256, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))
    with pytest.raises(BankError):
        SceneBank.load(path, cfg, "test")
    with pytest.warns(UserWarning, match="rebuilding"):
        bank = SceneBank.get(cfg, "test", progress=False)
    assert np.array_equal(bank.episodes[0].boxes, first.episodes[0].boxes)


@pytest.mark.parametrize("field", ["agent_vehicle", "n_vehicles"])
def test_regression_a_valid_npz_with_inconsistent_contents_is_rebuilt(cfg, field):
    SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[field] = arrays[field] + 1000  # vehicle indices / counts past the boxes stored
    np.savez_compressed(path, **arrays)
    with pytest.raises(BankError, match=field):
        SceneBank.load(path, cfg, "test")
    with pytest.warns(UserWarning, match="rebuilding"):
        assert len(SceneBank.get(cfg, "test", progress=False)) == 2


def test_regression_a_folder_in_the_banks_place_is_a_clear_error_before_any_build(cfg, monkeypatch):
    path = SceneBank.path_for(cfg, "test")
    path.mkdir(parents=True)
    monkeypatch.setattr(SceneBank, "generate", classmethod(lambda *a, **k: pytest.fail("built a bank")))
    with pytest.raises(CacheError, match="is a folder"):
        SceneBank.get(cfg, "test", progress=False)
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temp file left behind


def test_regression_a_cache_path_under_a_regular_file_names_hydracollab_cache(tmp_path):
    (tmp_path / "afile").write_text("x")
    cfg = make_config("v2xr", scene={"cache_dir": str(tmp_path / "afile" / "cache")})
    with pytest.raises(CacheError, match="HYDRACOLLAB_CACHE") as err:
        SceneBank.get(cfg, "test", progress=False)
    assert "afile is a file" in str(err.value)


def test_regression_a_cache_that_refuses_the_write_keeps_the_bank_in_memory_with_one_warning(cfg, monkeypatch):
    built = []
    real = SceneBank.generate.__func__

    def generate(cls, *a, **k):
        built.append(1)
        return real(cls, *a, **k)

    def refuse(self, path, config):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(SceneBank, "generate", classmethod(generate))
    monkeypatch.setattr(SceneBank, "save", refuse)
    with pytest.warns(UserWarning, match="keeping it in memory"):
        first = SceneBank.get(cfg, "test", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = SceneBank.get(cfg, "test", progress=False)  # no second warning, no second build
    assert again is first and built == [1] and not SceneBank.path_for(cfg, "test").exists()


@pytest.mark.slow
def test_regression_a_non_writable_numba_cache_does_not_break_the_import(tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import hydracollab_env

    src = Path(hydracollab_env.__file__).parent
    shutil.copytree(src, tmp_path / "hydracollab_env", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "hydracollab_env" / "__pycache__").write_text("a file where numba's cache folder would go")
    blocked = tmp_path / "not_a_home"
    blocked.write_text("x")
    env = {
        **{k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"},
        "HOME": str(blocked),
        "XDG_CACHE_HOME": str(blocked / "cache"),
        "HYDRACOLLAB_CACHE": str(tmp_path / "cache"),
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    code = "import hydracollab_env, numba; import numpy as np; "
    code += "from hydracollab_env.decision.masks import gaussian_smooth; "
    code += "print(gaussian_smooth(np.ones((3, 3))).shape, numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "is not writable" in out.stderr and str(tmp_path / "cache" / "numba") in out.stdout


def test_regression_a_fifo_in_a_banks_place_is_refused_and_rebuilt_not_read(cfg):
    # issue 23: np.load blocked forever on a FIFO where the bank file should be
    import os

    SceneBank.get(cfg, "test", progress=False)
    path = SceneBank.path_for(cfg, "test")
    path.unlink()
    os.mkfifo(path)
    with pytest.raises(BankError, match="not a regular file"):
        SceneBank.load(path, cfg, "test")
    with pytest.warns(UserWarning, match="rebuilding"):
        bank = SceneBank.get(cfg, "test", progress=False)
    assert len(bank) == 2 and path.is_file()
