"""World versions: v1 is 0.2.0's world (every new knob at 0), v2 the persistent-error world of fidelity III."""

import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from conftest import SMALL

import hydracollab_env as hc
from hydracollab_env import hydracollab_v1, hydracollab_v2, make_config
from hydracollab_env.config import WORLD_VERSIONS, ConfigError
from hydracollab_env.decision.layout import sensor_info_shape

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))  # cli: the --set parsing


def test_v1_is_the_default_config_and_v2_lays_its_sourced_knobs_over_the_preset():
    assert make_config("v2xr").to_dict() == make_config("v2xr", version=1).to_dict()
    v2 = make_config("v2xr", version=2)
    assert v2.version == 2
    assert v2.channel.pose_drift_m == 0.2 and v2.channel.pose_drift_tau_s == 60.0
    assert v2.sensors.offset_correlation == 0.9
    assert v2.sensors.lidar.blockage_prob == 0.1 and v2.sensors.radar.blockage_prob == 0.1
    assert v2.comm.sensor_info and v2.comm.sensor_sectors == 8 and v2.comm.free_space
    assert v2.reward.ap_value == "dataset" and make_config("v2xr").reward.ap_value == "frame"
    assert sensor_info_shape(v2) == (4, 2, 11)
    # the preset's own fields stay, and a caller's override wins over the version's
    assert make_config("v2xr_dense", version=2).comm.max_peers == 6
    assert make_config("v2xr", version=2, sensors={"offset_correlation": 0.0}).sensors.offset_correlation == 0.0
    for bad in (0, 3, "2", 1.5, True):
        with pytest.raises(ConfigError, match="version"):
            make_config("v2xr", version=bad)
    assert set(WORLD_VERSIONS) == {1, 2}


def test_the_versioned_modules_build_their_world_and_refuse_another():
    assert hydracollab_v2.parallel_env("v2xr", **SMALL).metadata["name"] == "hydracollab_v2"
    assert hydracollab_v2.parallel_env("v2xr", **SMALL).unwrapped.config.version == 2
    assert hydracollab_v1.parallel_env("v2xr", **SMALL).unwrapped.config.version == 1
    assert hc.parallel_env("v2xr", **SMALL).metadata["name"] == "hydracollab_v1"
    with pytest.raises(ValueError, match="hydracollab_v1: version=2"):
        hydracollab_v1.parallel_env("v2xr", version=2)
    with pytest.raises(ValueError, match="hydracollab_v2: version=1"):
        hydracollab_v2.env("v2xr", version=1)


def test_the_v2_ids_build_the_v2_world_and_the_v1_ids_the_v1_world():
    for scenario, name in (("v2xr", "V2XR"), ("v2xr_dense", "V2XRDense")):
        one = gymnasium.make(f"hydracollab/{name}-v1", **SMALL).unwrapped.core.config
        two = gymnasium.make(f"hydracollab/{name}-v2", **SMALL).unwrapped.core.config
        assert (one.scenario, one.version, two.scenario, two.version) == (scenario, 1, scenario, 2)
        assert two.to_dict() == make_config(scenario, version=2, **SMALL).to_dict()


def test_v2_changes_what_the_sensors_report_and_v1_keeps_the_defaults_numbers():
    def rollout(**kw):
        env = hc.parallel_env("v2xr", **SMALL, **kw)
        obs, _ = env.reset(seed=0, options={"episode": 1})
        rewards = []
        for _ in range(4):
            act = {}
            for a in env.agents:  # every type from every peer, every cell intermediate
                space = env.action_space(a)
                act[a] = {
                    "request": np.ones(space["request"].shape, np.int8),
                    "regions": np.full(space["regions"].shape, 2),
                }
            obs, rew, *_ = env.step(act)
            rewards.append([rew[a] for a in sorted(rew)])
        return np.array(rewards), obs

    base, _ = rollout()
    one, _ = rollout(version=1)
    two, obs2 = rollout(version=2)
    assert np.array_equal(base, one)
    assert not np.array_equal(base, two)
    assert obs2["cav_0"]["sensor_info"].shape == (4, 2, 11)
    assert obs2["cav_0"]["free_space"].shape == (2, 32, 128)


def test_the_command_line_sets_the_version_and_a_v2_gate_reads_the_sector_reports():
    from cli import parse_overrides

    from agents.csa_gate import CSAGate, GateConfig, flops_per_frame

    assert parse_overrides(["version=2", "scene.weather=fog"]) == {"version": 2, "scene": {"weather": "fog"}}
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_overrides(["gate_top_k=2"])  # only the version is a top-level key on the command line
    env = hydracollab_v2.parallel_env("v2xr", **SMALL)
    cfg = GateConfig.for_env(env)
    assert cfg.sensor_info == 2 * 11  # lidar and radar, 3 numbers and 8 sectors each
    assert flops_per_frame(CSAGate(cfg), len(env.possible_agents)) > 0
