"""Errors that persist (fidelity III): AR(1) series, blocked window sectors, their knobs at zero."""

import numpy as np
import pytest
from conftest import SMALL, synthetic_frame
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.config import SENSOR_KINDS, ConfigError
from hydracollab_env.sensing.perception import mount_heights, sensor_table
from hydracollab_env.sensing.persistence import (
    ar1_reference,
    ar1_series,
    blocked_sectors,
    in_sector,
    in_sector_reference,
)
from hydracollab_env.sensing.self_report import report_fields, sector_of, sensor_reports
from hydracollab_env.sensing.sensors import sense, visibility


def test_ar1_series_matches_its_recursion_and_is_the_same_at_random_access():
    key, shape, rho = (7, 3), (4, 5), 0.8
    innov = np.stack([np.random.default_rng([*key, k]).standard_normal(shape) for k in range(30)])
    ref = ar1_reference(innov, rho)
    assert np.allclose(np.stack([ar1_series(key, shape, rho, k) for k in range(30)]), ref, atol=1e-12)
    assert np.array_equal(ar1_series((9, 9), shape, rho, 12), ar1_series((9, 9), shape, rho, 12))
    later = ar1_series((11, 1), shape, rho, 20)  # straight to frame 20 of a fresh key
    innov = np.stack([np.random.default_rng([11, 1, k]).standard_normal(shape) for k in range(21)])
    assert np.allclose(later, ar1_reference(innov, rho)[20])


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_ar1_offsets_correlate_at_lag_one_as_configured_and_stay_unit_variance(rho):
    z = np.stack([ar1_series((123, int(rho * 10)), (4000,), rho, k) for k in range(12)])
    lag1 = np.mean([np.corrcoef(z[k], z[k + 1])[0, 1] for k in range(11)])
    assert lag1 == pytest.approx(rho, abs=0.03)
    assert z.std() == pytest.approx(1.0, abs=0.03)
    lag3 = np.mean([np.corrcoef(z[k], z[k + 3])[0, 1] for k in range(9)])
    assert lag3 == pytest.approx(rho**3, abs=0.03)  # first order: the correlation falls geometrically


def test_a_detections_offset_persists_across_frames_with_offset_correlation():
    # one target 20 m dead ahead of one lidar, 10 frames of 80 episodes: the x offsets from the truth
    # correlate from frame to frame as configured, with the same spread as fresh draws
    def offsets(rho):
        sensors = {"offset_correlation": rho, "lidar": {"false_positive_rate": 0.0, "degraded_prob": 0.0}}
        cfg = make_config("v2xr", sensors=sensors, scene={"weather": "clear"})
        has = np.zeros((1, len(SENSOR_KINDS)), dtype=bool)
        has[0, 0] = True
        x = np.full((80, 10), np.nan)
        for seed in range(80):
            for k in range(10):
                f = synthetic_frame([[20.0, 0, 4.6, 1.9, 0]], [[0.0, 0.0, 0.0]], [-1], seed=seed, index=k)
                det = sense(f, visibility(f, np.array([1.9]), 16), has, cfg)
                x[seed, k] = det.boxes[0, 0] - 20.0 if len(det.boxes) else np.nan
        pairs = np.stack([x[:, :-1].ravel(), x[:, 1:].ravel()])
        pairs = pairs[:, ~np.isnan(pairs).any(axis=0)]
        return np.corrcoef(pairs)[0, 1], np.nanstd(x)

    fresh, sd_fresh = offsets(0.0)
    kept, sd_kept = offsets(0.9)
    assert abs(fresh) < 0.15 and kept == pytest.approx(0.9, abs=0.1)
    assert sd_kept == pytest.approx(sd_fresh, rel=0.2)  # the same sigma, only correlated


@given(
    st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=30),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.floats(0.01, 3.0),
)
@settings(max_examples=200, deadline=None)
def test_in_sector_matches_its_plain_loop(points, yaw, centre, half):
    xy = np.array(points, dtype=np.float64)
    pose = np.array([[1.0, -2.0, yaw]])
    sectors = np.array([[centre, half]])
    agent = np.zeros(len(xy), dtype=np.int64)
    got, ref = in_sector(pose, xy, agent, sectors), in_sector_reference(pose, xy, agent, sectors)
    bearing = np.arctan2(xy[:, 1] + 2.0, xy[:, 0] - 1.0) - yaw - centre
    off = np.abs((bearing + np.pi) % (2 * np.pi) - np.pi)
    clear = np.abs(off - half) > 1e-9  # away from the sector's edge, where rounding decides
    assert np.array_equal(got[clear], ref[clear])


def test_blocked_sectors_persist_over_the_episode_and_follow_their_prevalence():
    a = blocked_sectors(3, 0, 5, 0.5, 90.0)
    assert np.array_equal(a, blocked_sectors(3, 0, 5, 0.5, 90.0))
    assert set(np.round(a[:, 1], 9)) <= {0.0, round(np.pi / 4, 9)}
    shares = np.mean([blocked_sectors(s, 1, 5, 0.1, 90.0)[:, 1] > 0 for s in range(2000)])
    assert shares == pytest.approx(0.1, abs=0.015)
    assert not blocked_sectors(3, 0, 5, 0.0, 90.0)[:, 1].any()


def _ring_frame(index: int, seed: int):
    # an RSU at the origin, heading +x, and 12 cars on a ring of 25 m, one every 30 degrees
    ang = np.radians(np.arange(0, 360, 30))
    boxes = [[25 * np.cos(a), 25 * np.sin(a), 4.6, 1.9, a] for a in ang]
    return synthetic_frame(boxes, [[0.0, 0.0, 0.0]], [-1], seed=seed, index=index)


def test_a_blocked_sector_detects_nothing_there_frame_after_frame_and_shows_in_its_return_counts():
    over = {"blockage_prob": 1.0, "blockage_width_deg": 90.0, "blockage_transmission": 0.0, "false_positive_rate": 0}
    over["degraded_prob"] = 0.0
    clear = {"weather": "clear"}
    cfg = make_config("v2xr", sensors={"lidar": over}, comm={"sensor_info": True, "sensor_sectors": 4}, scene=clear)
    sector = blocked_sectors(11, 0, 1, 1.0, 90.0)[0]
    has = np.zeros((1, len(SENSOR_KINDS)), dtype=bool)
    has[0, 0] = True
    seen_inside = 0
    seen_outside = 0
    for k in range(10):
        f = _ring_frame(k, 11)
        det = sense(f, visibility(f, np.array([6.0]), 16), has, cfg)
        bearing = np.arctan2(det.boxes[:, 1], det.boxes[:, 0]) - sector[0]
        inside = np.abs((bearing + np.pi) % (2 * np.pi) - np.pi) < sector[1]
        seen_inside += int(inside.sum())
        seen_outside += int((~inside).sum())
    assert seen_inside == 0 and seen_outside >= 60  # 9 of 12 cars outside, p_detect ~0.97 at 25 m
    # the sector report (what a receiver sees of it): the blocked quarter reads 0 where the others count cars
    from types import SimpleNamespace

    f = _ring_frame(0, 11)
    det = sense(f, visibility(f, np.array([6.0]), 16), has, cfg)
    perc = SimpleNamespace(grids=[None], detections=det, frame=f, has_sensor=has)
    rep = sensor_reports(perc, cfg)[0, 0]  # lidar
    assert len(rep) == len(report_fields(cfg)) == 7
    centre_sector = sector_of(np.array([sector[0]]), 4)[0]
    truth = np.zeros(4)
    np.add.at(truth, sector_of(np.arctan2(det.boxes[:, 1], det.boxes[:, 0]), 4), 1.0)
    assert np.allclose(rep[3:], np.minimum(1.0, truth / 8.0))
    assert rep[3 + centre_sector] < rep[3:].max()


def test_sector_of_splits_the_circle_evenly_from_behind():
    b = np.array([-np.pi, -np.pi / 2 - 1e-9, -np.pi / 2, 0.0, np.pi / 2, np.pi - 1e-9, np.pi])
    assert sector_of(b, 4).tolist() == [0, 0, 1, 2, 3, 3, 0]


def test_every_knob_at_zero_is_v1_and_refuses_out_of_range_values():
    base = make_config("v2xr")
    assert base.sensors.offset_correlation == 0 and base.sensors.noise_draw == 0
    assert base.sensors.lidar.blockage_prob == 0 and base.sensors.radar.blockage_prob == 0
    assert base.comm.sensor_sectors == 0 and not base.channel.pose_error_on
    assert report_fields(make_config("v2xr", comm={"sensor_info": True})) == ("returns", "reach", "flag")
    for bad in (
        {"sensors": {"offset_correlation": 1.0}},
        {"sensors": {"offset_correlation": -0.1}},
        {"sensors": {"noise_draw": -1}},
        {"sensors": {"noise_draw": 1.5}},
        {"sensors": {"lidar": {"blockage_prob": 1.5}}},
        {"sensors": {"radar": {"blockage_width_deg": 0.0}}},
        {"sensors": {"lidar": {"blockage_transmission": 2.0}}},
        {"comm": {"sensor_sectors": 37}},
        {"comm": {"sensor_sectors": True}},
        {"channel": {"pose_drift_m": -0.1}},
        {"channel": {"pose_drift_tau_s": 0.0}},
        {"channel": {"pose_bias_deg": 200.0}},
    ):
        with pytest.raises(ConfigError, match=next(iter(bad)) + "."):
            make_config("v2xr", **bad)


def _frame_detections(cfg, episode: int = 0, frame: int = 2):
    env = hc.parallel_env("v2xr", **{**SMALL, **{k: v for k, v in cfg.items()}})
    env.reset(seed=0, options={"episode": episode})
    for _ in range(frame):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    u = env.unwrapped
    return u.frame_state.frame, u.config


def test_noise_draw_redraws_the_noise_of_the_same_frames_and_keeps_their_world():
    frame, cfg0 = _frame_detections({})
    heights = mount_heights(cfg0)
    vis = visibility(frame, heights, cfg0.sensors.occlusion_samples)
    has = sensor_table(cfg0)
    cfg1 = make_config("v2xr", sensors={"noise_draw": 1})
    a, a_again = sense(frame, vis, has, cfg0, heights), sense(frame, vis, has, cfg0, heights)
    b = sense(frame, vis, has, cfg1, heights)
    assert np.array_equal(a.boxes, a_again.boxes)
    assert not (len(a.boxes) == len(b.boxes) and np.array_equal(a.boxes, b.boxes))
    # the persistent world stays: blocked sectors and pose drift read no noise draw
    from hydracollab_env.comm.link import pose_errors

    drift = {"pose_drift_m": 0.2, "pose_drift_deg": 0.2, "pose_bias_m": 0.1}
    e0 = pose_errors(frame, make_config("v2xr", channel=drift))
    e1 = pose_errors(frame, make_config("v2xr", channel=drift, sensors={"noise_draw": 3}))
    assert np.array_equal(e0, e1) and np.abs(e0).max() > 0
    jitter = {"pose_noise_m": 0.2}
    j0 = pose_errors(frame, make_config("v2xr", channel=jitter))
    j1 = pose_errors(frame, make_config("v2xr", channel=jitter, sensors={"noise_draw": 3}))
    assert not np.array_equal(j0, j1)


def test_pose_drift_persists_with_its_correlation_time_and_bias_is_constant():
    from hydracollab_env.comm.link import pose_errors

    def series(channel, seed, n=40):
        cfg = make_config("v2xr", channel=channel)
        frames = [synthetic_frame([[0, 0, 5, 2, 0]], [[0, 0, 0]] * 5, [-1] * 5, seed=seed, index=k) for k in range(n)]
        return np.stack([pose_errors(f, cfg) for f in frames])

    bias = series({"pose_bias_m": 0.3, "pose_bias_deg": 0.3}, 1)
    assert np.allclose(bias, bias[0]) and np.abs(bias[0]).max() > 0
    tau, dt = 2.0, 0.1  # a short tau so that 40 frames show the decay
    drift = np.concatenate([series({"pose_drift_m": 0.2, "pose_drift_tau_s": tau}, s) for s in range(60)], axis=1)
    x = drift[:, :, 0]
    lag = lambda k: np.mean([np.corrcoef(x[t], x[t + k])[0, 1] for t in range(40 - k)])  # noqa: E731
    assert lag(1) == pytest.approx(np.exp(-dt / tau), abs=0.03)
    assert lag(10) == pytest.approx(np.exp(-10 * dt / tau), abs=0.08)
    assert x.std() == pytest.approx(0.2, rel=0.1)


def _ghost_counts(persistent: bool) -> list:
    """Per frame where the truck is detected: (truck ghosts, wall ghosts, truck ghosts' ranges) of one radar
    at (-150, 6) seeing a truck at (-130, 2) beside v2xr's noise barrier at y = -3 (x in [-200, -50])."""
    radar = {"persistent_ghosts": persistent, "guardrail_clutter_rate": 0.0, "wall_ghost_prob": 0.5}
    cfg = make_config("v2xr", sensors={"radar": radar}, agents={"n_cav": 2, "n_rsu": 0})
    has = np.zeros((2, len(SENSOR_KINDS)), dtype=bool)
    has[0, 1] = True  # agent 0's radar only
    out = []
    for k in range(16):
        boxes = [[-150, 6, 4.6, 1.9, 0], [-130, 2, 12.0, 2.5, 0], [400, 6, 4.6, 1.9, 0]]
        f = synthetic_frame(boxes, [[-150, 6, 0], [400, 6, 0]], [0, 2], heights=[1.5, 3.5, 1.5],
                            trucks=[False, True, False], seed=22, index=k)  # fmt: skip
        det = sense(f, visibility(f, np.array([1.9, 1.9]), 16), has, cfg)
        xy = det.boxes[:, :2] - [-150, 6]
        d, b = np.hypot(*xy.T), np.arctan2(xy[:, 1], xy[:, 0])
        truck_bearing = np.arctan2(-4, 20)
        seen_truck = ((d > 15) & (d < 25) & (np.abs(b - truck_bearing) < 0.1)).any()
        behind = (d > 22.5) & (np.abs(b - truck_bearing) < 0.2)
        if seen_truck:
            out.append((int(behind.sum()), int((det.boxes[:, 1] < -4).sum()), tuple(np.round(np.sort(d[behind]), 1))))
    return out


def test_persistent_ghosts_keep_their_count_and_place_while_the_geometry_holds():
    kept, fresh = _ghost_counts(True), _ghost_counts(False)
    assert len(kept) >= 8 and len(fresh) >= 8  # the truck is detected in most frames
    assert len({(t, w) for t, w, _ in kept}) == 1 and len({r for *_, r in kept}) == 1
    assert kept[0][0] >= 1 and kept[0][1] >= 1  # episode 22: a truck ghost and a wall ghost, every frame
    assert len({(t, w) for t, w, _ in fresh}) > 1  # drawn anew every frame
    assert make_config("v2xr").sensors.radar.persistent_ghosts is False
