"""comm.sensor_info: each live peer's self-report of its sensors, estimated from its own detections,
in the observation and the pre-round bytes; off by default, and it never changes an outcome."""

import numpy as np

import baselines
import hydracollab_env as hc
from hydracollab_env.config import SENSOR_KINDS
from hydracollab_env.sensing.self_report import FLAG_REACH, REACH_QUANTILE, RETURNS_SCALE, nominal_range, sensor_reports


def envs(small_overrides, **extra):
    off = hc.parallel_env("v2xr", **small_overrides, **extra)
    on = hc.parallel_env("v2xr", **small_overrides, **{**extra, "comm": {"sensor_info": True}})
    return off, on


def test_off_by_default_the_observation_is_the_papers(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    obs, _ = env.reset(seed=0)
    assert "sensor_info" not in obs["cav_0"] and "sensor_info" not in env.observation_space("cav_0").spaces


def test_reports_are_the_senders_own_detections_reach_and_count(small_overrides):
    _, env = envs(small_overrides)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    perc, cfg = u.frame_state.perception, u.config
    rep = sensor_reports(perc, cfg)
    assert rep.shape == (len(u.possible_agents), 2, 3) and rep.dtype == np.float32
    for a in range(len(u.possible_agents)):
        for k, s in enumerate(("lidar", "radar")):
            boxes = perc.detections.of(a, s)
            d = np.hypot(boxes[:, 0] - perc.frame.agent_pose[a, 0], boxes[:, 1] - perc.frame.agent_pose[a, 1])
            reach = min(1.0, np.quantile(d, REACH_QUANTILE) / nominal_range(cfg, s)) if len(d) else 0.0
            if not perc.has_sensor[a, SENSOR_KINDS.index(s)]:
                assert (rep[a, k] == 0).all()
                continue
            assert abs(rep[a, k, 0] - min(1.0, len(d) / RETURNS_SCALE)) < 1e-6
            assert abs(rep[a, k, 1] - reach) < 1e-6 and rep[a, k, 2] == float(reach < FLAG_REACH)
    # each slot holds its peer's report, zeros for a peer out of range
    slots = u.frame_state.geometry.slots
    for i, a in enumerate(u.possible_agents):
        live = obs[a]["peer_mask"].astype(bool)
        for p, j in enumerate(slots[i]):
            np.testing.assert_array_equal(obs[a]["sensor_info"][p], rep[j] if live[p] else 0.0)
    assert env.observation_space("cav_0")["sensor_info"].contains(obs["cav_0"]["sensor_info"])


def test_the_report_costs_its_bytes_in_the_pre_round_and_changes_no_outcome(small_overrides):
    off, on = envs(small_overrides)
    o_off, _ = off.reset(seed=1)
    o_on, _ = on.reset(seed=1)
    policy = baselines.make_for(off, "where2comm", threshold=0.3)
    for _ in range(3):
        act = policy.act(o_off)
        live = {a: int(o_on[a]["peer_mask"].sum()) for a in o_on}  # the slots of the frame this step scores
        o_off, r_off, _, _, i_off = off.step(act)
        o_on, r_on, _, _, i_on = on.step(act)
        for a in i_off:
            assert r_off[a] == r_on[a] and i_off[a]["bytes"] == i_on[a]["bytes"]
            assert i_on[a]["bytes_premap"] - i_off[a]["bytes_premap"] == 24 * live[a]  # 2 sensors x 3 float32


def test_a_soiled_lidar_reports_a_shorter_reach(small_overrides):
    clear = {"scene": {**small_overrides["scene"], "weather": "clear"}}
    healthy = hc.parallel_env("v2xr", **{**small_overrides, **clear}, comm={"sensor_info": True})
    soiled = hc.parallel_env(
        "v2xr", **{**small_overrides, **clear}, comm={"sensor_info": True}, sensors={"lidar": {"degraded_prob": 1.0}}
    )
    reach = {}
    for name, env in (("healthy", healthy), ("soiled", soiled)):
        vals = []
        for ep in range(env.n_episodes):
            env.reset(seed=0, options={"episode": ep})
            u = env.unwrapped
            vals.append(sensor_reports(u.frame_state.perception, u.config)[:, 0, 1])
        reach[name] = float(np.mean(vals))
    assert reach["soiled"] < 0.75 * reach["healthy"]
