"""The caches know the user's code: a user's scenario or road is part of its scene bank's and stored
perception's keys, so editing it rebuilds what it shapes; the presets' cache names do not move."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hydracollab_env.scenarios import PRESETS, make_config
from hydracollab_env.scenarios.code_key import user_code_key
from hydracollab_env.sensing.perception_store import PerceptionStore, package_code_key
from hydracollab_env.world.scene import SceneBank

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("preset", PRESETS)
def test_a_preset_has_no_user_code_and_keeps_its_cache_names(preset):
    cfg = make_config(preset)
    assert user_code_key(cfg) == ""
    n = cfg.scene.bank_episodes["test"]
    assert SceneBank.path_for(cfg, "test").name == f"{preset}_test_{cfg.scene_key()}_e{n}.npz"
    assert PerceptionStore.expected_meta(cfg, "test")["code_key"] == package_code_key()


WORLD = """
import numpy as np
from hydracollab_env.scenarios import Scenario
from hydracollab_env.scenarios.roads import Highway, RoadLayout


class Walled(Highway):
    def layout(self, config):
        base = super().layout(config)
        building = np.array([BUILDING])  # [x, y, length, width, yaw]
        return RoadLayout(base.areas, base.edges, building, np.array([30.0]), base.walls)


class Mine(Scenario):
    base = "v2xr"
    overrides = {"scene": {"road": "my_world:Walled"}}
"""

RUN = """
import hashlib, json, sys
import hydracollab_env as hc
from hydracollab_env.sensing.perception_store import PerceptionStore
from hydracollab_env.world.scene import SceneBank

out = {}
for name in ("my_world:Mine", "v2xr"):
    scene = {"mode": "replay", "split": "test", "bank_episodes": {"train": 1, "test": 1}, "cache_dir": sys.argv[1]}
    over = {"scene": scene, "episode": {"max_cycles": 3}}
    env = hc.parallel_env(name, **over)
    env.reset(seed=0)
    cfg = env.config
    store = PerceptionStore.load(PerceptionStore.path_for(cfg, "test"), cfg, "test", SceneBank.get(cfg, "test"))
    out[name] = {"bank": SceneBank.path_for(cfg, "test").name, "code": store.meta["code_key"],
                 "det": hashlib.sha256(store.det_boxes.tobytes()).hexdigest()}
print(json.dumps(out))
"""


def run(tmp_path: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-B", "-c", RUN, str(tmp_path / "cache")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_editing_a_users_road_rebuilds_its_bank_and_perception_and_leaves_the_presets_caches_alone(tmp_path):
    module = tmp_path / "my_world.py"
    module.write_text(textwrap.dedent(WORLD).replace("BUILDING", "[1e5, 2.0, 30.0, 3.0, 0.0]"))  # far from the scenes
    first = run(tmp_path)
    cache = tmp_path / "cache"
    preset_files = {p.name: p.read_bytes() for p in cache.iterdir() if p.name.startswith("v2xr_")}
    assert len(preset_files) == 2  # the preset's bank and its stored perception
    # a 20 m wall on the median amid the test episode's agents (x 320-390 m at its start)
    module.write_text(textwrap.dedent(WORLD).replace("BUILDING", "[345.0, 6.0, 20.0, 1.0, 0.0]"))
    second = run(tmp_path)
    mine, again = first["my_world:Mine"], second["my_world:Mine"]
    assert mine["bank"].startswith("my_world-Mine_test_") and again["bank"] != mine["bank"]  # the road's code moved
    assert again["code"] != mine["code"]
    assert again["det"] != mine["det"]  # the wall hides one side from the other
    assert second["v2xr"] == first["v2xr"]
    assert {p.name: p.read_bytes() for p in cache.iterdir() if p.name.startswith("v2xr_")} == preset_files
