"""Scenarios are registered objects: the built-in presets keep their configs byte for byte, and a
scenario of a user's (an object, a subclass, ``module:Class``, an installed plug-in) runs through every
entry point that takes a preset's name."""

from __future__ import annotations

import dataclasses
import json
import textwrap
from pathlib import Path

import gymnasium
import pytest
from conftest import install_package

import hydracollab_env as hc
from agents import checkpoint as ckpt
from hydracollab_env import ConfigError
from hydracollab_env.scenarios import PRESETS, Scenario, available, checked_config, get, make_config, register
from hydracollab_env.scenarios import registry as reg

FIXTURE = Path(__file__).resolve().parents[2] / "data" / "preset_configs.json"


@pytest.fixture(autouse=True)
def registry_as_it_was(monkeypatch):
    """What a test registers leaves the registry (and the id table) when it ends."""
    monkeypatch.setattr(reg, "_SCENARIOS", dict(reg._SCENARIOS))
    monkeypatch.setattr(reg, "_PLUGINS", dict(reg._PLUGINS))
    monkeypatch.setattr(hc, "GYMNASIUM_IDS", dict(hc.GYMNASIUM_IDS))


SMALL = {"scene": {"split": "test", "bank_episodes": {"train": 2, "test": 2}}, "episode": {"max_cycles": 4}}


def test_every_preset_config_is_the_one_it_was_before_the_presets_became_scenarios():
    # tests/data/preset_configs.json: make_config(preset, version=v).to_dict() of the if-chain in config.py (7f72aa5)
    want = json.loads(FIXTURE.read_text())
    got = {f"{p}/v{v}": make_config(p, version=v).to_dict() for p in PRESETS for v in (1, 2)}
    for cfg in got.values():  # the keys added since, at their defaults (no behaviour of before moves)
        assert cfg["reward"].pop("terms") == {}
    assert got == want
    assert set(PRESETS) <= set(available())


def test_v2xr_dense_is_a_variant_of_v2xr_that_changes_only_its_overrides():
    dense, base = get("v2xr_dense"), make_config("v2xr").to_dict()
    assert dense.base == "v2xr"
    changed = {
        (section, key)
        for section, values in make_config("v2xr_dense").to_dict().items()
        if isinstance(values, dict)
        for key, value in values.items()
        if base[section].get(key) != value
    }
    overridden = {(s, k) for s, over in dense.overrides.items() for k in over}
    assert {("scene", "vehicles_count"), ("agents", "n_cav"), ("channel", "mode")} <= changed <= overridden


def test_a_variant_registered_by_object_runs_through_parallel_env_vector_env_and_gymnasium():
    mine = register(
        Scenario("test_sparse_v2xr", base="v2xr", overrides={"scene": {"vehicles_count": 20}, "agents": {"n_cav": 3}})
    )
    assert register(Scenario("test_sparse_v2xr", base="v2xr", overrides=dict(mine.overrides))) is mine  # again: no-op
    cfg = make_config("test_sparse_v2xr", **SMALL)
    assert cfg.scenario == "test_sparse_v2xr" and cfg.scene.vehicles_count == 20 and len(cfg.agents.names) == 4
    env = hc.parallel_env("test_sparse_v2xr", **SMALL)
    obs, _ = env.reset(seed=0)
    assert sorted(obs) == ["cav_0", "cav_1", "cav_2", "rsu_0"]
    assert hc.vector_env(mine, num_envs=2, **SMALL).config == env.config  # the object itself, registered
    assert hc.GYMNASIUM_IDS["hydracollab/test_sparse_v2xr-v1"] == "test_sparse_v2xr"
    ego = gymnasium.make("hydracollab/test_sparse_v2xr-v2", **SMALL)
    assert ego.unwrapped.core.config.scenario == "test_sparse_v2xr" and ego.unwrapped.core.config.version == 2
    # a dataclasses.replace of its config is checked as overrides are, against its own scenario
    replaced = dataclasses.replace(cfg, episode=dataclasses.replace(cfg.episode, max_cycles=5))
    assert checked_config(replaced) == replaced
    with pytest.raises(ConfigError, match="episode.max_cycles"):
        checked_config(dataclasses.replace(cfg, episode=dataclasses.replace(cfg.episode, max_cycles="5")))
    with pytest.raises(ConfigError, match="registered twice"):
        register(Scenario("test_sparse_v2xr", base="v2xr", overrides={"agents": {"n_cav": 2}}))


def test_a_module_class_name_is_imported_from_the_current_folder_and_keeps_that_name(tmp_path, monkeypatch):
    (tmp_path / "my_scenarios.py").write_text(
        textwrap.dedent(
            """
            from hydracollab_env.scenarios import Scenario, make_config

            class Busy(Scenario):
                default_gate = "my_gates/busy.pt"

                def config(self):
                    cfg = make_config("v2xr")
                    cfg.scene.vehicles_count = 50
                    return cfg
            """
        )
    )
    monkeypatch.chdir(tmp_path)
    cfg = make_config("my_scenarios:Busy", **SMALL)
    assert cfg.scenario == "my_scenarios:Busy" and cfg.scene.vehicles_count == 50
    assert "my_scenarios:Busy" in available()
    assert not any(s == "my_scenarios:Busy" for s in hc.GYMNASIUM_IDS.values())  # no id: Gymnasium reads the colon
    assert ckpt.default_gate("my_scenarios:Busy") == "my_gates/busy.pt"
    assert ckpt.default_gate("v2xr") == "checkpoints/v2xr/gamma_1.pt"


@pytest.mark.parametrize(
    "name, says",
    [
        ("v2xrr", r"unknown scenario 'v2xrr'.*did you mean 'v2xr'"),
        ("no_such_module_here:X", "cannot import module 'no_such_module_here'"),
        ("json:loads", "expected a hydracollab Scenario"),
        ("json:nothing", "has no 'nothing'"),
        ("", "unknown scenario ''"),
    ],
)
def test_a_bad_scenario_name_is_a_config_error_naming_it_and_registers_nothing(name, says):
    before = available()
    with pytest.raises(ConfigError, match=says):
        make_config(name)
    assert available() == before


def test_a_scenario_that_hands_out_one_config_object_never_sees_it_written_into():
    shared = make_config("v2xr")

    class Fixed(Scenario):
        name = "test_fixed"

        def config(self):
            return shared

    before = shared.to_dict()
    assert make_config(Fixed(), version=2, scene={"weather": "fog"}).scene.weather == "fog"
    assert make_config("test_fixed").scene.weather == before["scene"]["weather"] and shared.to_dict() == before
    with pytest.raises(ConfigError, match="config\\(\\) returned dict"):
        make_config(type("Bad", (Scenario,), {"name": "test_bad", "config": lambda self: {}})())


def test_a_scenario_without_settings_or_a_name_is_refused_clearly():
    with pytest.raises(NotImplementedError, match="define config"):
        make_config(Scenario("test_empty"))
    with pytest.raises(ConfigError, match="non-empty name"):
        register(Scenario(base="v2xr"))
    with pytest.raises(ConfigError, match="expected a hydracollab Scenario"):
        register(object())


def test_an_installed_plugin_is_listed_without_import_and_loaded_by_its_entry_point_name(tmp_path, monkeypatch):
    (tmp_path / "plugin_scenarios.py").write_text(
        "from hydracollab_env.scenarios import Scenario\n"
        "QUIET = Scenario(base='v2xr', overrides={'scene': {'vehicles_count': 12}})\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(reg, "installed", lambda group: [("test_quiet", "plugin_scenarios:QUIET"), ("v2xr", "x:Y")])
    monkeypatch.setattr(reg, "_PLUGINS_LISTED", False)
    with pytest.warns(UserWarning, match="'v2xr'.*skipped"):
        assert "test_quiet" in available()
    assert "plugin_scenarios" not in __import__("sys").modules  # listed, not imported
    cfg = make_config("test_quiet")
    assert cfg.scenario == "test_quiet" and cfg.scene.vehicles_count == 12


def test_the_fingerprint_moves_with_the_scenario_code_and_settings_and_only_then():
    class A(Scenario):
        name = "fp_a"

        def config(self):
            return make_config("v2xr")

    class B(Scenario):
        name = "fp_a"

        def config(self):
            return make_config("v2xr")  # the same code under another class name

    assert A().fingerprint() == A().fingerprint()
    assert A().fingerprint() != B().fingerprint()
    one = Scenario("fp_v", base="v2xr", overrides={"scene": {"vehicles_count": 20}})
    two = Scenario("fp_v", base="v2xr", overrides={"scene": {"vehicles_count": 21}})
    assert one.fingerprint() != two.fingerprint()
    assert one.fingerprint() == Scenario("fp_v", base="v2xr", overrides={"scene": {"vehicles_count": 20}}).fingerprint()


PLUGIN = """
from hydracollab_env.comm.fusion import Fusion
from hydracollab_env.scenarios import Scenario


class Quiet(Scenario):
    base = "v2xr"
    overrides = {"scene": {"vehicles_count": 15}, "agents": {"n_cav": 2}}


class Plain(Fusion):
    pass


def flat_bonus(reward_ap):
    return 0.0 * reward_ap + 0.01
"""


@pytest.mark.slow
def test_an_installed_scenario_plugin_runs_with_its_term_and_fusion_through_every_front_end(tmp_path):
    import subprocess
    import sys

    site = install_package(
        tmp_path, "hc_world_demo", PLUGIN, {"hydracollab.scenarios": {"quiet_demo": "hc_world_demo:Quiet"}}
    )
    code = textwrap.dedent(
        """
        import gymnasium, numpy as np
        from gymnasium.utils.env_checker import check_env
        from pettingzoo.test import parallel_api_test
        import hydracollab_env as hc
        from hydracollab_env.decision.actions import random_actions
        assert "quiet_demo" in hc.scenarios.available()
        mine = {"scene": {"split": "test", "bank_episodes": {"train": 2, "test": 2}}, "episode": {"max_cycles": 4},
                "comm": {"fusion": "hc_world_demo:Plain"}, "reward": {"terms": {"flat": "hc_world_demo:flat_bonus"},
                "option_credit": True}}
        env = hc.parallel_env("quiet_demo", **mine)
        obs, _ = env.reset(seed=0)
        assert sorted(obs) == ["cav_0", "cav_1", "rsu_0"], sorted(obs)
        _, _, _, _, infos = env.step(random_actions(env, np.random.default_rng(0)))
        assert all(i["reward_flat"] == 0.01 for i in infos.values())
        parallel_api_test(hc.parallel_env("quiet_demo", **mine), num_cycles=4)
        ego = gymnasium.make("hydracollab/quiet_demo-v1", **mine)
        check_env(ego.unwrapped)
        assert ego.unwrapped.core.config.scenario == "quiet_demo"
        hc.vector_env("quiet_demo", num_envs=2, **mine).reset(seed=0)
        hc.torchrl_env("quiet_demo", num_envs=2, seed=0, **mine).rollout(2)
        print("ok")
        """
    )
    env = dict(__import__("os").environ, PYTHONPATH=site)
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0 and "ok" in run.stdout, run.stderr[-3000:]
