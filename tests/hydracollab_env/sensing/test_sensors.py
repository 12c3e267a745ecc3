import numpy as np
import pytest
from conftest import live_frame, synthetic_frame
from shapely.geometry import LineString
from shapely.geometry import box as shapely_box

from hydracollab_env import make_config
from hydracollab_env.scenarios.roads import road_layout
from hydracollab_env.sensing.perception import sensor_table
from hydracollab_env.sensing.sensors import (
    _angular_extent,
    _area_windows,
    _edge_windows,
    _noisy_copies,
    _ranging_terms,
    lidar_conditions,
    ranging_sigma,
    sense,
    visibility,
    visibility_reference,
    wall_ghosts,
)
from hydracollab_env.world.boxes import box_corners
from hydracollab_env.world.scene import LiveScene
from hydracollab_env.world.weather import episode_weather


def two_cars_in_a_row():
    # agent 0 at the origin, car 1 right ahead, car 2 behind car 1 (hidden), agent 3 beside car 2
    boxes = [[0, 0, 5, 2, 0], [10, 0, 5, 2, 0], [20, 0, 5, 2, 0], [20, 8, 5, 2, 0]]
    return synthetic_frame(boxes, [[0, 0, 0], [20, 8, 0]], [0, 3])


def test_vehicle_behind_another_is_hidden_from_a_car_but_not_from_a_high_mount():
    f = two_cars_in_a_row()
    vis = visibility(f, np.array([1.9, 1.9]), 16).visible
    assert vis[0, 2] == 0.0  # fully occluded from agent 0
    assert vis[0, 1] == 1.0
    assert vis[0, 0] == 0.0  # own box
    assert vis[1, 2] == 1.0  # the peer sees it
    high = visibility(f, np.array([12.0, 1.9]), 16).visible
    assert high[0, 2] == 1.0  # a mast-mounted sensor looks over a car's roof


def test_trucks_occlude_even_high_mounted_sensors():
    boxes = [[0, 0, 5, 2, 0], [10, 0, 8, 2.5, 0], [16, 0, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, 0, 0]], [0], heights=[1.5, 3.5, 1.5], trucks=[False, True, False])
    assert visibility(f, np.array([6.0]), 16).visible[0, 2] == 0.0


def test_compiled_visibility_agrees_with_plain_loop_on_real_traffic():
    cfg = make_config("v2xr")
    f = live_frame(cfg, 1_000_003, 5)
    heights = np.array([1.9] * 4 + [6.0])
    fast = visibility(f, heights, 16).visible
    for a in range(len(heights)):
        assert np.array_equal(fast[a], visibility_reference(f, a, heights[a], 16))
    assert (fast < 1).sum() > 5  # dense traffic really occludes


def test_compiled_angular_extents_agree_with_corner_bearings():
    f = live_frame(make_config("v2xr"), 1_000_003, 2)
    dist, bearing, lo, hi = _angular_extent(f.boxes, f.agent_pose)
    rel = f.boxes[None, :, :2] - f.agent_pose[:, None, :2]
    assert np.allclose(dist, np.hypot(rel[..., 0], rel[..., 1]), atol=1e-12)
    assert np.allclose(bearing, np.arctan2(rel[..., 1], rel[..., 0]), atol=1e-12)
    for a in range(len(f.agent_pose)):
        for t in range(len(f.boxes)):
            c = box_corners(f.boxes[t : t + 1])[0] - f.agent_pose[a, :2]
            d = [(np.arctan2(y, x) - bearing[a, t] + np.pi) % (2 * np.pi) - np.pi for x, y in c]
            assert lo[a, t] == pytest.approx(min(d), abs=1e-12) and hi[a, t] == pytest.approx(max(d), abs=1e-12)


def test_compiled_noisy_copies_agree_with_plain_formula():
    rng = np.random.default_rng(4)
    n_a, n = 3, 7
    gt = np.c_[rng.normal(0, 20, (n, 2)), rng.uniform(3, 6, n), rng.uniform(1.5, 2.5, n), rng.normal(0, 1, n)]
    u, z, p_det, score = rng.random((n_a, n)), rng.normal(size=(n_a, n, 6)), rng.random((n_a, n)), rng.random((n_a, n))
    s1, s2 = rng.random((n_a, n)), rng.random((n_a, n))
    d1 = rng.normal(size=(n_a, n, 2))
    d2 = rng.normal(size=(n_a, n, 2))
    det, agent, target = _noisy_copies(gt, u, z, p_det, s1, d1, s2, d2, np.full(n_a, 0.2), np.full(n_a, 0.05), score)
    want = []
    for a in range(n_a):
        for t in range(n):
            if u[a, t] < p_det[a, t]:
                xy = gt[t, :2] + s1[a, t] * z[a, t, 0] * d1[a, t] + s2[a, t] * z[a, t, 1] * d2[a, t]
                size = [max(gt[t, 2] + 0.2 * z[a, t, 2], 0.5), max(gt[t, 3] + 0.1 * z[a, t, 3], 0.4)]
                sc = min(max(score[a, t] * np.exp(0.15 * z[a, t, 5]), 0.02), 0.98)
                want.append([a, t, *xy, *size, gt[t, 4] + 0.05 * z[a, t, 4], sc])
    want = np.array(want)
    assert 0 < len(det) < n_a * n
    assert np.array_equal(agent, want[:, 0]) and np.array_equal(target, want[:, 1])
    assert np.allclose(det, want[:, 2:], atol=1e-12)


@pytest.mark.parametrize("fov_deg", [360.0, 120.0])
def test_compiled_ranging_terms_agree_with_plain_formula(fov_deg):
    rng = np.random.default_rng(6)
    dist, bearing, visible = rng.uniform(0, 150, (3, 9)), rng.uniform(-np.pi, np.pi, (3, 9)), rng.random((3, 9))
    yaw, carried = rng.uniform(-np.pi, np.pi, 3), np.array([True, False, True])
    half = np.radians(fov_deg) / 2 if fov_deg < 360 else np.inf
    reach, noise = np.array([120.0, 90.0, 60.0]), np.array([1.5, 1.0, 3.0])  # per agent
    p_det, score = _ranging_terms(dist, bearing, visible, yaw, carried, reach, 0.1, 0.9, half, 0.95)
    sigma = (
        ranging_sigma(
            make_config("v2xr", sensors={"lidar": {"pos_noise_m": 0.05, "pos_noise_per_m": 0.002}}).sensors.lidar, dist
        )
        * noise[:, None]
    )
    r = dist / reach[:, None]
    v = np.clip((visible - 0.1) / 0.9, 0, 1)
    want = 0.9 * np.sqrt(v) * np.clip(1 - r**2, 0, 1) * carried[:, None]
    if fov_deg < 360:
        want *= np.abs((bearing - yaw[:, None] + np.pi) % (2 * np.pi) - np.pi) <= half
    assert np.allclose(p_det, want, atol=1e-12) and (p_det[1] == 0).all() and (p_det > 0).any()
    assert np.allclose(sigma, (0.05 + 0.002 * dist) * noise[:, None], atol=1e-12)
    assert np.allclose(score, 0.95 * (0.35 + 0.65 * v) * (1 - 0.6 * r**2), atol=1e-12)


@pytest.mark.parametrize("scenario", ["v2xr", "v2x_radar"])
def test_compiled_edge_clipping_agrees_with_shapely(scenario):
    layout = road_layout(make_config(scenario))
    centres = np.array([[0.0, 0.0], [30.0, 5.0], [-60.0, 2.0], [5.0, -90.0]])
    reach = np.array([20.0, 50.0, 8.0, 30.0])
    t0, t1, length = _edge_windows(layout.edges, centres, reach)
    for a, (c, r) in enumerate(zip(centres, reach)):
        square = shapely_box(c[0] - r, c[1] - r, c[0] + r, c[1] + r)
        for e, (x0, y0, x1, y1, _) in enumerate(layout.edges):
            want = LineString([(x0, y0), (x1, y1)]).intersection(square).length
            assert length[a, e] == pytest.approx(want, abs=1e-6)
            if want > 0:
                assert np.hypot(x1 - x0, y1 - y0) * (t1[a, e] - t0[a, e]) == pytest.approx(want, abs=1e-6)
    assert (length > 0).any() and (length == 0).any()


@pytest.mark.parametrize("scenario", ["v2xr", "v2x_radar"])
def test_compiled_drivable_windows_agree_with_shapely(scenario):
    layout = road_layout(make_config(scenario))
    centres = np.array([[0.0, 0.0], [30.0, 5.0], [-60.0, 2.0], [5.0, -90.0]])
    reach = np.array([20.0, 50.0, 8.0, 30.0])
    lo, hi, area = _area_windows(layout.areas, centres, reach)
    for a, (c, r) in enumerate(zip(centres, reach)):
        square = shapely_box(c[0] - r, c[1] - r, c[0] + r, c[1] + r)
        for k, (x0, x1, y0, y1) in enumerate(layout.areas):
            clip = shapely_box(x0, y0, x1, y1).intersection(square)
            assert area[a, k] == pytest.approx(clip.area, abs=1e-6)
            if clip.area > 0:
                assert np.allclose(
                    [*lo[a, k], *hi[a, k]], [clip.bounds[0], clip.bounds[1], clip.bounds[2], clip.bounds[3]]
                )
    assert (area > 0).any()


def _detections(weather: str, seed: int = 1, **sensors):
    cfg = make_config("v2xr", scene={"weather": weather}, sensors=sensors, agents={"n_cav": 2, "n_rsu": 0})
    boxes = [[0, 0, 5, 2, 0]] + [
        [x, 4.0 * (k % 3), 5, 2, 0] for k, x in enumerate(np.arange(-140, 141, 7.0)) if abs(x) > 6
    ]
    f = synthetic_frame(boxes, [[0, 0, 0], [400, 0, 0]], [0, -1], seed=seed)
    vis = visibility(f, np.array([1.9, 1.9]), 16)
    return f, sense(f, vis, sensor_table(cfg), cfg)


def test_fog_shortens_lidar_range_and_leaves_radar_alone():
    far = {}
    for weather in ("clear", "fog"):
        f, det = _detections(weather, lidar={"false_positive_rate": 0.0})
        lid = det.of(0, "lidar")
        far[weather] = np.abs(lid[:, 0]).max()
        far[weather + "_radar"] = len(det.of(0, "radar"))
    assert far["fog"] < 0.45 * 70 < far["clear"]
    assert far["fog_radar"] == far["clear_radar"]


def test_radar_clutter_lies_along_guardrails_and_behind_trucks():
    boxes = [[0, 0, 5, 2, 0], [20, 4, 8, 2.5, 0]]
    cfg = make_config(
        "v2xr",
        agents={"n_cav": 1, "n_rsu": 1},
        sensors={"radar": {"guardrail_clutter_rate": 20.0, "truck_clutter_rate": 5.0}},
    )
    f = synthetic_frame(boxes, [[0, 0, 0], [500, -4, 0]], [0, -1], heights=[1.5, 3.5], trucks=[False, True])
    vis = visibility(f, np.array([1.9, 6.0]), 16)
    rad = sense(f, vis, sensor_table(cfg), cfg).of(0, "radar")
    far_from_cars = (
        np.min(np.hypot(rad[:, None, 0] - f.boxes[None, :, 0], rad[:, None, 1] - f.boxes[None, :, 1]), axis=1) > 2.5
    )
    clutter = rad[far_from_cars]
    on_rail = (np.abs(clutter[:, 1] - (-2.3)) < 2) | (np.abs(clutter[:, 1] - 14.3) < 2)
    behind_truck = (clutter[:, 0] > 20) & (np.abs(clutter[:, 1] - clutter[:, 0] * 4 / 20) < 3)
    assert len(clutter) >= 10
    assert np.all(on_rail | behind_truck)
    assert behind_truck.sum() >= 1


def test_detections_are_a_function_of_episode_frame_and_agent():
    _, a = _detections("clear", seed=3)
    _, b = _detections("clear", seed=3)
    _, c = _detections("clear", seed=4)
    assert np.array_equal(a.boxes, b.boxes)
    assert not np.array_equal(a.boxes, c.boxes) or len(a.boxes) != len(c.boxes)


@pytest.mark.parametrize("sensor", ["lidar", "radar"])
def test_detection_rate_falls_with_range(sensor):
    near, far = [], []
    for seed in range(20):
        f, det = _detections(
            "clear", seed=seed, lidar={"false_positive_rate": 0.0}, radar={"guardrail_clutter_rate": 0.0}
        )
        d = np.abs(det.of(0, sensor)[:, 0])
        near.append((d < 30).sum())
        far.append(((d > 40) & (d < 70)).sum())
    assert np.mean(near) / 7 > np.mean(far) / 5  # near cars (7 per side band) found more often


def test_radar_clutter_hurts_lidar_radar_fusion_but_not_lidar(tmp_path):
    from hydracollab_env.reward.metrics import APAccumulator
    from hydracollab_env.reward.scoring import ground_truth, in_roi
    from hydracollab_env.sensing.bev import cell_sums
    from hydracollab_env.sensing.perception import decode, perceive

    ap = {}
    for clutter in (True, False):
        radar = {} if clutter else {"guardrail_clutter_rate": 0.0, "truck_clutter_rate": 0.0}
        cfg = make_config("v2xr", sensors={"radar": radar})
        scene = LiveScene(cfg)
        accs = {"lidar": APAccumulator(), "lidar+radar": APAccumulator()}
        for seed in (1_000_000, 1_000_001):
            f = scene.reset(seed)
            for _ in range(12):
                perc = perceive(f, cfg)
                for name, sensors in (("lidar", [0]), ("lidar+radar", [0, 1])):
                    m = np.isin(perc.entry_sensor, sensors)
                    boxes = decode(
                        cell_sums(perc.splats.select(m), perc.entry_agent[m], perc.grids),
                        perc.grids,
                        cfg.bev.det_threshold,
                        cfg.bev.nms_iou,
                    )
                    for a in range(len(boxes)):
                        accs[name].add(in_roi(boxes[a], perc, a), ground_truth(f, perc, a))
                for _ in range(3):
                    f = scene.advance()
        ap[clutter] = {k: v.ap() for k, v in accs.items()}
    assert ap[True]["lidar"] == ap[False]["lidar"]
    assert ap[True]["lidar+radar"][0.5] < ap[False]["lidar+radar"][0.5] - 0.01
    assert ap[True]["lidar+radar"][0.3] < ap[False]["lidar+radar"][0.3] - 0.01


def test_mixed_weather_is_drawn_per_episode_with_its_shares_and_fixed_within_it():
    cfg = make_config("v2xr")
    assert cfg.scene.weather == "mixed"  # V2X-R's conditions: normal, fog, snow in equal shares
    drawn = [episode_weather(cfg.scene, 1_000_000 + k) for k in range(600)]
    assert set(drawn) == {"clear", "fog", "snow"}
    assert all(abs(drawn.count(w) / 600 - 1 / 3) < 0.06 for w in ("clear", "fog", "snow"))
    assert drawn == [episode_weather(cfg.scene, 1_000_000 + k) for k in range(600)]
    rainy = make_config("v2xr", scene={"weather_shares": {"clear": 0, "rain": 1, "fog": 0, "snow": 0}})
    assert {episode_weather(rainy.scene, k) for k in range(20)} == {"rain"}
    assert episode_weather(make_config("v2xr", scene={"weather": "fog"}).scene, 5) == "fog"


def _lone_pair(weather: str, **lidar):
    cfg = make_config(
        "v2xr",
        scene={"weather": weather},
        agents={"n_cav": 2, "n_rsu": 0, "suites": {"cav": ["lidar"]}},
        sensors={"lidar": {"false_positive_rate": 0.0, "degraded_prob": 0.0, **lidar}},
    )
    frame = synthetic_frame([[0, 4, 5, 2, 0], [400, 4, 5, 2, 0]], [[0, 4, 0], [400, 4, 0]], [0, 1], seed=2)
    return cfg, frame


def test_snow_adds_false_lidar_returns_near_the_sensor_and_only_in_snow():
    for weather in ("clear", "fog", "snow"):
        cfg, frame = _lone_pair(weather, snow_clutter_rate=20.0)
        det = sense(frame, visibility(frame, np.full(2, 1.9), 16), sensor_table(cfg), cfg)
        reach = np.hypot(*(det.boxes[:, :2] - frame.agent_pose[det.agent, :2]).T)
        if weather != "snow":
            assert len(det.boxes) == 0  # nothing to see, no clutter
        else:
            assert len(det.boxes) > 20 and (reach <= cfg.sensors.lidar.snow_clutter_range_m).all()
            assert (reach >= 0.2 * cfg.sensors.lidar.snow_clutter_range_m - 1e-9).all()  # not on the car itself


def test_a_degraded_lidar_is_drawn_per_agent_and_episode_from_its_seed():
    cfg = make_config("v2xr", scene={"weather": "clear"})
    p = cfg.sensors.lidar
    rsus = lambda seed, index=0: synthetic_frame([[0, 0, 5, 2, 0]], [[0, 0, 0]] * 5, [-1] * 5, seed=seed, index=index)  # noqa: E731
    draws = np.array([lidar_conditions(rsus(k), cfg, 5)[0] for k in range(400)])
    assert set(np.unique(draws)) == {p.degraded_range_factor, 1.0}
    assert abs((draws < 1).mean() - p.degraded_prob) < 0.03
    assert (draws < 1).any(axis=1).mean() > 0.3  # many episodes have one degraded peer: context per agent
    again = lidar_conditions(rsus(7, 30), cfg, 5)
    assert np.array_equal(again[0], draws[7])  # fixed within the episode


def _wall_ghosts_reference(walls, sensor_xy, target_xy, agent, reach, u, prob):
    """Plain loops: mirror each target across each wall line; keep it when both are on the open side,
    the specular point lies on the segment and the ghost within reach."""
    out, who = [], []
    for k in range(len(target_xy)):
        for w, (x0, y0, x1, y1, outward) in enumerate(walls):
            p0, d = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
            length = np.hypot(*d)
            d = d / length
            n = np.array([-d[1], d[0]])
            s_a, s_t = (sensor_xy[k] - p0) @ n, (target_xy[k] - p0) @ n
            ghost = target_xy[k] - 2 * s_t * n
            if not (s_a * outward < 0 and s_t * outward < 0 and u[k, w] < prob):
                continue
            hit = sensor_xy[k] + s_a / (s_a + s_t) * (ghost - sensor_xy[k])
            if 0 <= (hit - p0) @ d <= length and np.hypot(*(ghost - sensor_xy[k])) <= reach[agent[k]]:
                out.append(ghost)
                who.append(agent[k])
    return np.array(out).reshape(-1, 2), np.array(who, dtype=np.int64)


def test_wall_ghosts_are_mirror_images_behind_walls_and_differ_by_position():
    walls = road_layout(make_config("v2xr")).walls
    assert len(walls) > 10 and set(walls[:, 4]) == {-1.0, 1.0}  # barriers on both sides, in turn
    rng = np.random.default_rng(0)
    sensor = np.c_[rng.uniform(-100, 1500, 60), rng.uniform(-1, 13, 60)]
    target = sensor + rng.normal(0, 30, (60, 2)) * [1, 0.15]
    agent = np.arange(60) % 5
    reach = np.full(5, 150.0)
    got = wall_ghosts(np.random.default_rng(3), walls, sensor, target, agent, reach, 0.5)
    u = np.random.default_rng(3).random((60, len(walls)))
    want = _wall_ghosts_reference(walls, sensor, target, agent, reach, u, 0.5)
    assert len(got[0]) > 5 and np.allclose(got[0], want[0], atol=1e-9) and np.array_equal(got[1], want[1])
    y_lo, y_hi = walls[walls[:, 4] < 0, 1][0], walls[walls[:, 4] > 0, 1][0]
    assert ((got[0][:, 1] < y_lo) | (got[0][:, 1] > y_hi)).all()  # behind the walls, off the road
    # the same car seen from two places: a ghost only where the specular point falls on a barrier
    x0, x1 = walls[0, 0], walls[0, 2]
    car = np.array([[x0 + 20, 4.0]])
    one = np.zeros(1, dtype=np.int64)
    near = wall_ghosts(np.random.default_rng(0), walls, np.array([[x0 + 10, 0.0]]), car, one, reach, 1.0)
    gap = [x1 - x0 + 60, 0]  # past the barrier's end, where the opposite side has none either
    away = wall_ghosts(np.random.default_rng(0), walls, np.array([[x1 + 60, 0.0]]), car + gap, one, reach, 1.0)
    assert len(near[0]) >= 1 and len(away[0]) == 0


# --- what the fusion knows of each view's precision (bev.calibration, issue 22)


def _calibration_case():
    from hydracollab_env.sensing.sensors import Detections

    frame = synthetic_frame([[5.0, 0.0, 4.5, 1.8, 0.0]], [[0.0, 0.0, 0.0], [-60.0, 3.0, 0.0]], [0, -1], seed=7)
    ranges = np.array([5.0, 20.0, 35.0, 60.0])  # within fog's lidar reach, snow's, clear's only, and again
    boxes = np.c_[ranges, np.zeros(4), np.full(4, 4.5), np.full(4, 1.8), np.zeros(4), np.full(4, 0.8)]
    det = Detections(
        boxes=np.r_[boxes, boxes], agent=np.zeros(8, dtype=np.int64), sensor=np.repeat(np.array([0, 1]), 4)
    )
    return frame, det, ranges


def test_trained_calibration_never_reads_the_weather_or_the_lidar_condition():
    from hydracollab_env.sensing.calibration import noise_sigmas
    from hydracollab_env.sensing.perception import mount_heights

    frame, det, _ = _calibration_case()
    sig = {}
    for cal in ("trained", "matched"):
        for weather in ("clear", "fog", "snow"):
            for degraded in (0.0, 1.0):
                cfg = make_config(
                    "v2xr",
                    bev={"calibration": cal},
                    scene={"weather": weather},
                    sensors={"lidar": {"degraded_prob": degraded}},
                )
                sig[cal, weather, degraded] = noise_sigmas(det, frame, cfg, mount_heights(cfg))
    trained = [v for k, v in sig.items() if k[0] == "trained"]
    assert all(np.array_equal(trained[0], v) for v in trained)
    assert not np.allclose(sig["matched", "clear", 0.0], sig["matched", "fog", 0.0])
    assert np.allclose(sig["matched", "fog", 1.0][:4], 2.0 * sig["matched", "fog", 0.0][:4])  # the iced cover
    assert all(np.array_equal(v[4:], trained[0][4:]) for v in sig.values())  # radar: weather-proof, both ways


def test_trained_lidar_precision_is_the_training_mix_among_the_weathers_that_reach_each_range():
    from hydracollab_env.sensing.calibration import noise_sigmas
    from hydracollab_env.sensing.perception import mount_heights

    frame, det, ranges = _calibration_case()
    cfg = make_config("v2xr", scene={"weather": "fog"})  # trained on clear / fog / snow thirds
    lidar = cfg.sensors.lidar
    base = lidar.pos_noise_m + lidar.pos_noise_per_m * ranges
    nf = lidar.weather_noise_factor
    # fog reaches 28 m, snow 42 m, clear 70 m: the mean squared factor of those that reach
    want = np.array(
        [
            np.sqrt((nf["clear"] ** 2 + nf["fog"] ** 2 + nf["snow"] ** 2) / 3),
            np.sqrt((nf["clear"] ** 2 + nf["fog"] ** 2 + nf["snow"] ** 2) / 3),
            np.sqrt((nf["clear"] ** 2 + nf["snow"] ** 2) / 2),
            1.0,
        ]
    )
    got = noise_sigmas(det, frame, cfg, mount_heights(cfg))[:4]
    assert np.allclose(got[:, 0], base * want) and np.allclose(got[:, 2], lidar.yaw_noise_rad * want)
    clear_trained = make_config("v2x_radar", scene={"weather": "fog"})  # trained in clear weather only
    assert clear_trained.bev.calibration_weather["clear"] == 1.0
    healthy_clear = make_config("v2x_radar", bev={"calibration": "matched"}, sensors={"lidar": {"degraded_prob": 0}})
    assert np.allclose(
        noise_sigmas(det, frame, clear_trained, mount_heights(clear_trained)),
        noise_sigmas(det, frame, healthy_clear, mount_heights(healthy_clear)),
    )


def test_an_unknown_calibration_or_a_bad_training_mix_is_refused_by_name():
    from hydracollab_env.config import ConfigError

    with pytest.raises(ConfigError, match="bev.calibration"):
        make_config("v2xr", bev={"calibration": "oracle"})
    with pytest.raises(ConfigError, match="bev.calibration_weather"):
        make_config("v2xr", bev={"calibration_weather": {"clear": 0, "rain": 0, "fog": 0, "snow": 0}})
    with pytest.raises(ConfigError, match="bev.calibration_weather"):
        make_config("v2xr", bev={"calibration_weather": {"clear": -1.0}})
