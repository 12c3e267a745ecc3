import re
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env import ConfigError, make_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))  # cli: the --set parsing


def test_nested_overrides_apply_per_section():
    cfg = make_config("v2xr", comm={"budget_bytes": 2e5}, reward={"gamma": 0.05}, episode={"max_cycles": 7})
    assert cfg.comm.budget_bytes == 2e5
    assert cfg.reward.gamma == 0.05
    assert cfg.episode.max_cycles == 7
    assert cfg.comm.feature_channels == {"lidar": 64, "radar": 64, "lidar+radar": 64}
    assert cfg.comm.box_dim == 8 and cfg.reward.iou == 0.5
    assert (cfg.bev.height, cfg.bev.width) == (32, 128)


def test_dict_fields_merge_instead_of_replacing():
    cfg = make_config("v2xr", comm={"feature_channels": {"radar": 16}})
    assert cfg.comm.feature_channels == {"lidar": 64, "radar": 16, "lidar+radar": 64}


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"comm": {"budget": 1}}, "comm.budget"),
        ({"nope": {}}, "nope"),
        ({"sensors": {"lidar": {"rnage_m": 3}}}, "sensors.lidar.rnage_m"),
        ({"reward": {"gamma": -1}}, "reward.gamma"),
        ({"reward": {"iou": 1.5}}, "reward.iou"),
        ({"scene": {"mode": "dream"}}, "scene.mode"),
        ({"scene": {"weather": "hail"}}, "scene.weather"),
        ({"scene": {"test_seed_start": 5}}, "scene.test_seed_start"),
        ({"bev": {"cell_m": 0.7}}, "bev.x_range_m"),
        ({"bev": {"geometry": "average"}}, "bev.geometry"),
        ({"agents": {"per_agent_suites": {"cav_9": ["lidar"]}}}, "agents.per_agent_suites.cav_9"),
        ({"agents": {"suites": {"cav": ["sonar"], "rsu": ["lidar"]}}}, "agents.suites.cav"),
        ({"episode": {"max_cycles": 2.5}}, "episode.max_cycles"),
        ({"comm": {"range_m": "far"}}, "comm.range_m"),
        ({"comm": {"max_peers": 0}}, "comm.max_peers"),
        ({"comm": {"max_peers": 33}}, "comm.max_peers"),
        ({"comm": {"max_peers": 2.5}}, "comm.max_peers"),
        ({"comm": {"max_peers": "6"}}, "comm.max_peers"),
        ({"comm": {"max_peers": True}}, "comm.max_peers"),
    ],
)
def test_bad_config_names_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        make_config("v2xr", **overrides)


def test_unknown_scenario():
    with pytest.raises(ConfigError, match="scenario"):
        make_config("mars")


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"reward": {"gamma": float("inf")}}, "reward.gamma"),
        ({"reward": {"byte_scale": float("nan")}}, "reward.byte_scale"),
        ({"comm": {"budget_bytes": True}}, "comm.budget_bytes"),
        ({"comm": {"budget_bytes": "1e5"}}, "comm.budget_bytes"),
        ({"comm": {"budget_bytes": float("nan")}}, "comm.budget_bytes"),
        ({"comm": {"feature_channels": {"lidar": True}}}, "comm.feature_channels.lidar"),
        ({"scene": {"bank_episodes": {"train": 2, "test": 2.5}}}, "scene.bank_episodes"),
        ({"scene": {"bank_episodes": 3}}, "scene.bank_episodes"),
        ({"sensors": {"car_height_m": -1.0}}, "sensors.car_height_m"),
        ({"sensors": {"truck_height_m": float("nan")}}, "sensors.truck_height_m"),
        ({"sensors": {"lidar": {"weather_range_factor": {"fog": -0.4}}}}, "sensors.lidar.weather_range_factor.fog"),
        ({"sensors": {"camera": {"weather_noise_factor": {"snow": float("nan")}}}}, "sensors.camera.weather_noise"),
        ({"sensors": {"radar": {"guardrail_clutter_rate": -1.0}}}, "sensors.radar.guardrail_clutter_rate"),
        ({"sensors": {"radar": {"truck_clutter_rate": float("nan")}}}, "sensors.radar.truck_clutter_rate"),
        ({"sensors": {"lidar": {"false_positive_rate": -0.1}}}, "sensors.lidar.false_positive_rate"),
        ({"sensors": {"radar": {"geometry_weight": float("nan")}}}, "sensors.radar.geometry_weight"),
        ({"sensors": {"radar": {"clutter_score": (0.8, 0.3)}}}, "sensors.radar.clutter_score"),
        ({"scene": {"vehicles_count": 0}}, "scene.vehicles_count"),
        ({"scene": {"vehicles_count": 2}}, "scene.vehicles_count"),
        ({"agents": {"n_cav": 40}}, "scene.vehicles_count"),
        ({"agents": {"rsu_offset_m": (1.0,)}}, "agents.rsu_offset_m"),
        ({"agents": {"rsu_offset_m": (float("nan"), 1.0)}}, "agents.rsu_offset_m"),
        ({"agents": {"rsu_grid_offset_m": (1.0,)}}, "agents.rsu_grid_offset_m"),
        ({"agents": {"cav_grid_ahead_m": float("nan")}}, "agents.cav_grid_ahead_m"),
        ({"scenario": "uav"}, "scenario"),
    ],
)
def test_regression_bad_numbers_are_config_errors_naming_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        make_config("v2xr", **overrides)


def test_regression_a_fractional_max_cycles_is_refused_not_truncated():
    import hydracollab_env as hc

    with pytest.raises(ConfigError, match="episode.max_cycles"):
        hc.parallel_env("v2xr", max_cycles=2.7)
    assert hc.parallel_env("v2xr", max_cycles=3).config.episode.max_cycles == 3


def test_a_config_handed_to_a_constructor_is_validated_and_names_the_key():
    # issue 23: HydraCollabEnv(config=c) and VectorEnv(config=c) stepped a loss of 2 and a rate of -6 Mbps
    from hydracollab_env.envs.core import VectorEnv
    from hydracollab_env.envs.pettingzoo_env import HydraCollabEnv

    for key, value in (("loss", 2.0), ("rate_mbps", -6.0)):
        c = make_config("v2xr")
        setattr(c.channel, key, value)
        with pytest.raises(ConfigError, match=f"channel.{key}"):
            HydraCollabEnv(config=c)
        with pytest.raises(ConfigError, match=f"channel.{key}"):
            VectorEnv(num_envs=2, config=c)
    with pytest.raises(ConfigError, match="expected a hydracollab Config"):
        HydraCollabEnv(config={"channel": {}})
    with pytest.raises(ValueError, match="not both"):
        VectorEnv(num_envs=2, config=make_config("v2xr"), channel={"loss": 0.1})


def test_a_byte_price_that_overflows_the_reward_is_refused():
    # issue 23: gamma = 1e308 with byte_scale = 1e-300 passed and gave a -inf reward
    with pytest.raises(ConfigError, match="reward.gamma"):
        make_config("v2xr", reward={"gamma": 1e308, "byte_scale": 1e-300})
    make_config("v2xr", reward={"gamma": 64.0, "byte_scale": 1.0})  # a steep, finite price is fine
    # issue 35 item 7: gamma = 1e40 passed, and the torchrl env's float32 reward was -inf
    with pytest.raises(ConfigError, match="float32"):
        make_config("v2xr", reward={"gamma": 1e40})


def test_the_largest_accepted_byte_price_keeps_a_float32_reward_finite(small_overrides):
    import numpy as np

    from hydracollab_env.config import MAX_FRAME_BYTES, MAX_REWARD

    gamma = 0.99 * MAX_REWARD / MAX_FRAME_BYTES * 1e6  # just inside the bound at byte_scale 1e6
    cfg = make_config("v2xr", reward={"gamma": gamma})
    worst = -cfg.reward.gamma * MAX_FRAME_BYTES / cfg.reward.byte_scale * len(cfg.agents.names)  # a team's total
    assert np.isfinite(np.float32(worst))
    env = hc.torchrl_env("v2xr", num_envs=1, **small_overrides, reward={"gamma": gamma})
    td = env.rand_step(env.reset())
    assert bool(td["next", "agents", "reward"].isfinite().all())


def test_numpy_scalars_are_numbers_and_a_huge_int_is_a_named_error():
    # issue 23: _apply refused np.int64(2), and 2**64 for a float key raised a raw TypeError
    import numpy as np

    cfg = make_config("v2xr", episode={"max_cycles": np.int64(20)}, channel={"rate_mbps": np.float32(12.0)})
    assert cfg.episode.max_cycles == 20 and isinstance(cfg.episode.max_cycles, int)
    assert cfg.channel.rate_mbps == 12.0
    make_config("v2xr", reward={"gamma": np.float16(0.5)}, comm={"box_dim": np.int32(8)})
    with pytest.raises(ConfigError, match="channel.rate_mbps"):
        make_config("v2xr", channel={"rate_mbps": 2**64 * 10**300})
    with pytest.raises(ConfigError, match="channel.rate_mbps"):
        make_config("v2xr", channel={"rate_mbps": 2**64})


def test_set_items_parse_into_nested_overrides_that_the_config_checks():
    from cli import merge_overrides, parse_overrides

    over = parse_overrides(
        ["scene.weather=fog", "channel.rate_mbps=6", "channel.mode=shared", "comm.budget_bytes=null",
         "reward.team=true", "scene.weather=snow", "bev.calibration_weather=[[\"clear\", 1.0]]"]
    )  # fmt: skip
    assert over == {
        "scene": {"weather": "snow"},  # the later item wins
        "channel": {"rate_mbps": 6, "mode": "shared"},
        "comm": {"budget_bytes": None},
        "reward": {"team": True},
        "bev": {"calibration_weather": [["clear", 1.0]]},
    }
    cfg = make_config("v2xr", **{k: v for k, v in over.items() if k != "bev"})
    assert cfg.scene.weather == "snow" and cfg.channel.rate_mbps == 6.0 and cfg.comm.budget_bytes is None
    assert merge_overrides({"scene": {"mode": "replay", "weather": "clear"}}, over)["scene"] == {
        "mode": "replay",
        "weather": "snow",
    }
    for bad in ("fog", "weather=fog", "scene.=fog", ".weather=fog"):
        with pytest.raises(ConfigError, match="section.key=value"):
            parse_overrides([bad])
    with pytest.raises(ConfigError, match="scene.wether"):
        make_config("v2xr", **parse_overrides(["scene.wether=fog"]))


@pytest.mark.parametrize(
    ("over", "key"),
    [
        ({"comm": {"feature_channels": {"lidar_radar": 128}}}, "comm.feature_channels.lidar_radar"),
        ({"sensors": {"lidar": {"weather_range_factor": {"bogus": 1.0}}}}, "sensors.lidar.weather_range_factor.bogus"),
        ({"sensors": {"camera": {"weather_noise_factor": {"haze": 1.0}}}}, "sensors.camera.weather_noise_factor.haze"),
        ({"agents": {"mount_height_m": {"bogus": 1.0}}}, "agents.mount_height_m.bogus"),
    ],
)
def test_regression_a_mistyped_key_inside_a_dict_field_is_named(over, key):
    """Issue 35 item 6: keys inside dict-valued fields were taken unchecked (a typo silently did nothing)."""
    with pytest.raises(ConfigError, match=key.replace("+", "\\\\+")):
        make_config("v2xr", **over)
    make_config("uav")  # the presets' own keys (cameras, drone mounts) still pass


@pytest.mark.parametrize(
    ("item", "says"),
    [
        ("type_sensors.lidar=5", "type_sensors.lidar"),
        ("agents.suites.cav=5", "agents.suites.cav"),
        ("sensors.radar.clutter_score=[0.3]", "sensors.radar.clutter_score"),
        ("comm.feature_channels=5", "comm.feature_channels: expected a dict"),
        ("agents.mount_height_m=5", "agents.mount_height_m: expected a dict"),
        ("sensors.lidar.range_m=null", "not optional"),
        ("reward.gamma=" + "[" * 3000 + "]" * 3000, "nested too deep"),
    ],
)
def test_regression_a_set_of_the_wrong_shape_is_a_config_error_naming_its_key(item, says):
    """Issue 35 item 15: these --set items crashed inside validation (TypeError, ValueError, AttributeError,
    RecursionError); each is a ConfigError naming the key."""
    from cli import parse_overrides

    with pytest.raises(ConfigError, match=re.escape(says)):
        hc.make_config("v2xr", **parse_overrides([item]))
    assert hc.make_config("v2xr", comm={"budget_bytes": None}).comm.budget_bytes is None  # optional keys take null


@pytest.mark.parametrize(
    ("item", "key"),
    [
        ("bev.cell_m=0.001", "bev.cell_m"),
        ("sensors.lidar.false_positive_rate=1e12", "sensors.lidar.false_positive_rate"),
        ("sensors.radar.guardrail_clutter_rate=1e9", "sensors.radar.guardrail_clutter_rate"),
        ("agents.uav_spacing_m=1e300", "agents.uav_spacing_m"),
        ("scene.train_seed_start=1e30", "scene.train_seed_start"),
        ('scene.cache_dir="' + "a" * 5000 + '"', "scene.cache_dir"),
        ('scene.cache_dir="/dev/null"', "scene.cache_dir"),
    ],
)
def test_regression_values_that_crashed_later_are_refused_by_the_config(item, key):
    """Issue 35 item 16: the config took these and the env crashed or exhausted memory later (a 0.001 m
    grid is 7.3 GiB of maps, 10^12 false positives a frame, a 10^300 m formation, a 10^30 seed, a
    5,000-character or /dev/null cache folder); each is a ConfigError naming the key."""
    from cli import parse_overrides

    with pytest.raises(ConfigError, match=re.escape(key)):
        hc.make_config("v2xr", **parse_overrides([item]))


@pytest.mark.parametrize("dt", [8.650638230858957e-23, 0.3, 0.0, -0.1, 1.5, 0.001])
def test_regression_a_frame_length_highway_env_cannot_step_is_refused(dt):
    """scene.frame_dt_s = 8.7e-23 passed the config (0 < dt <= 1) and highway-env failed ('Maximum allowed
    dimension exceeded'); 0.3 s ran at round(1 / 0.3) = 3 Hz while the sensors moved the drones by 0.3 s."""
    with pytest.raises(ConfigError, match="scene.frame_dt_s"):
        make_config("v2xr", scene={"frame_dt_s": dt})
    assert make_config("v2xr", scene={"frame_dt_s": 0.05}).scene.frame_dt_s == 0.05


def test_regression_agent_counts_are_bounded():
    """agents.n_cav = 1e308 passed as an integer and building the agents' names exhausted the memory."""
    for n in (10**12, 257):
        with pytest.raises(ConfigError, match="agents.n_cav"):
            make_config("v2xr", agents={"n_cav": n})
    with pytest.raises(ConfigError, match="scene.bank_episodes"):
        make_config("v2xr", scene={"bank_episodes": {"train": 5000, "test": 8}})


def _numeric_fields(cfg) -> list:
    """(section, key) of every plain number of a config's sections (not bools, not optional ones)."""
    import dataclasses

    out = []
    for f in dataclasses.fields(cfg):
        sec = getattr(cfg, f.name)
        if dataclasses.is_dataclass(sec):
            for g in dataclasses.fields(sec):
                v = getattr(sec, g.name)
                if isinstance(v, (int, float)) and not isinstance(v, bool) and "None" not in str(g.type):
                    out.append((f.name, g.name))
    return out


def _replaced(cfg, section: str, key: str, value):
    import dataclasses

    return dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **{key: value})})


@pytest.mark.parametrize("bad", ["abc", None, [1], True])
def test_a_config_object_handed_to_an_env_is_checked_as_overrides_are(bad):
    """Hardening IV, 13: ``HydraCollabEnv(config=c)`` took ``comm.range_m=True`` as 1 m and gave raw
    TypeErrors for "abc", None and [1]."""
    cfg = _replaced(make_config("v2xr"), "comm", "range_m", bad)
    with pytest.raises(ConfigError, match="comm.range_m"):
        hc.HydraCollabEnv(config=cfg)
    with pytest.raises(ConfigError, match="comm.range_m"):
        hc.vector_env("v2xr", num_envs=2, config=cfg)


def test_numpy_scalars_in_a_config_object_are_the_numbers_they_hold():
    import numpy as np

    from hydracollab_env.scenarios import PRESETS, checked_config

    cfg = _replaced(make_config("v2xr"), "comm", "max_peers", np.int64(3))
    got = checked_config(cfg)
    assert got == cfg and type(got.comm.max_peers) is int and hc.HydraCollabEnv(config=cfg).n_peers == 3
    for preset in PRESETS:
        for version in (1, 2):
            c = make_config(preset, version=version)
            assert checked_config(c) == c


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_any_number_of_a_config_object_replaced_by_a_wrong_kind_is_refused_by_name(data):
    cfg = make_config(data.draw(st.sampled_from(["v2xr", "uav", "v2xr_dense"])))
    section, key = data.draw(st.sampled_from(_numeric_fields(cfg)))
    bad = data.draw(st.one_of(st.text(max_size=4), st.none(), st.lists(st.integers(), max_size=2), st.booleans()))
    from hydracollab_env.scenarios import checked_config

    with pytest.raises(ConfigError, match=re.escape(f"{section}.{key}")):
        checked_config(_replaced(cfg, section, key, bad))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"agents": {"cav_grid_ahead_m": 1e308}}, "agents.cav_grid_ahead_m"),
        ({"agents": {"rsu_offset_m": [1e308, 0]}}, "agents.rsu_offset_m"),
        ({"agents": {"rsu_grid_offset_m": [1e308, 0]}}, "agents.rsu_grid_offset_m"),
        ({"scene": {"vehicles_density": 1e-300}}, "scene.vehicles_density"),
        ({"bev": {"x_range_m": float("-inf")}}, "bev.x_range_m"),
        ({"bev": {"y_range_m": float("nan")}}, "bev.y_range_m"),
        ({"bev": {"cell_m": float("inf")}}, "bev.cell_m"),
        ({"comm": {"range_m": 1e308}}, "comm.range_m"),
        ({"comm": {"box_dim": 18446744073709551616}}, "comm.box_dim"),
        ({"comm": {"box_dim": 10**12}}, "comm.box_dim"),
        ({"comm": {"feature_channels": {"lidar": 10**9}}}, "comm.feature_channels.lidar"),
    ],
)
def test_a_size_that_passes_its_type_and_then_overflows_is_refused_at_config_time(overrides, key):
    """Hardening IV, 9 and 16: these overflowed in the scene, the byte count (box_dim 2^64: 3.1e21 bytes,
    a reward of -3.1e14) or inside the check itself (x_range_m = -inf: a raw OverflowError)."""
    with pytest.raises(ConfigError, match=re.escape(key)):
        make_config("v2xr", **overrides)


def test_a_scene_whose_observation_would_not_fit_in_memory_is_refused_naming_max_peers():
    """Hardening IV, 21: 120 connected vehicles without comm.max_peers hit a raw memory error at 3.3 GB."""
    crowd = {"agents": {"n_cav": 120}, "scene": {"vehicles_count": 150}}
    with pytest.raises(ConfigError, match=r"681 MB of peer maps.*set comm.max_peers"):
        make_config("v2xr", **crowd)
    assert make_config("v2xr", **crowd, comm={"max_peers": 6}).comm.max_peers == 6
