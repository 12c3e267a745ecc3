"""Free space (sensing/free_space.py): where each agent's own sensors see the ground."""

import numpy as np
from conftest import SMALL, synthetic_frame

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.scenarios.roads import road_layout
from hydracollab_env.sensing.free_space import seen_maps, seen_maps_reference
from hydracollab_env.sensing.perception import perceive
from hydracollab_env.sensing.persistence import blocked_sectors
from hydracollab_env.sensing.sensors import _angular_extent, _with_buildings


def two_cavs(**sensors):
    """cav_0 at the origin heading +x, a car 10 m ahead of it, cav_1 far behind; clear weather, no cover."""
    lidar = {"degraded_prob": 0.0, **sensors.pop("lidar", {})}
    cfg = make_config(
        "v2xr",
        agents={"n_cav": 2, "n_rsu": 0},
        scene={"weather": "clear"},
        sensors={"lidar": lidar, **sensors},
        comm={"free_space": True},
    )
    boxes = [[0, 0, 4.6, 1.9, 0], [10, 0, 4.6, 1.9, 0], [-60, 0, 4.6, 1.9, 0]]
    frame = synthetic_frame(boxes, [[0, 0, 0], [-60, 0, 0]], [0, 2], seed=4)
    return cfg, perceive(frame, cfg)


def cell(perc, agent, x, y):
    g = perc.grids[agent]
    return int(np.floor(y / g.cell) - g.iy0), int(np.floor(x / g.cell) - g.ix0)


def test_the_ground_behind_a_car_is_unknown_and_in_front_of_it_seen():
    cfg, perc = two_cavs()
    lidar = seen_maps(perc, cfg)[0, 0]
    assert lidar[cell(perc, 0, 5.0, 0.3)] == 1  # between the sensor and the car
    assert lidar[cell(perc, 0, 20.0, 0.3)] == 0  # in its shadow
    assert lidar[cell(perc, 0, 20.0, 8.0)] == 1  # beside the shadow
    assert lidar[cell(perc, 0, -20.0, 0.3)] == 1  # behind the sensor, nothing in the way


def test_beyond_the_reach_is_unknown_and_fog_shortens_it():
    cfg, perc = two_cavs()
    lidar, radar = seen_maps(perc, cfg)[0]
    far = cell(perc, 0, -45.0, 8.0)  # 45.7 m: within the 70 m lidar and the 150 m radar
    assert lidar[far] == 1 and radar[far] == 1
    fog = make_config("v2xr", agents={"n_cav": 2, "n_rsu": 0}, scene={"weather": "fog"},
                      sensors={"lidar": {"degraded_prob": 0.0}}, comm={"free_space": True})  # fmt: skip
    fog_lidar, fog_radar = seen_maps(perceive(perc.frame, fog), fog)[0]
    assert fog_lidar[far] == 0 and fog_radar[far] == 1  # fog: 28 m for the lidar, radar weather-proof


def test_a_blocked_window_sector_is_unknown_and_the_rest_is_as_unblocked():
    cfg, perc = two_cavs(lidar={"blockage_prob": 1.0, "blockage_width_deg": 90.0})
    clear_cfg, clear_perc = two_cavs()
    blocked, free = seen_maps(perc, cfg)[0, 0], seen_maps(clear_perc, clear_cfg)[0, 0]
    centre, half = blocked_sectors(4, 0, 2, 1.0, 90.0)[0]
    g = perc.grids[0]
    rows, cols = np.mgrid[0 : g.height, 0 : g.width]
    x, y = (g.ix0 + cols + 0.5) * g.cell, (g.iy0 + rows + 0.5) * g.cell
    off = np.abs(np.angle(np.exp(1j * (np.arctan2(y, x) - centre))))
    inside, outside = off < half - 1e-6, off > half + 1e-6
    assert inside.any() and not blocked[inside].any()
    assert np.array_equal(blocked[outside], free[outside])


def test_an_agent_without_a_sensor_sees_nothing_with_it():
    cfg = make_config(
        "v2xr",
        agents={"n_cav": 2, "n_rsu": 0, "per_agent_suites": {"cav_1": ["radar"]}},
        comm={"free_space": True},
    )
    frame = synthetic_frame([[0, 0, 4.6, 1.9, 0], [-60, 0, 4.6, 1.9, 0]], [[0, 0, 0], [-60, 0, 0]], [0, 1])
    seen = seen_maps(perceive(frame, cfg), cfg)
    assert not seen[1, 0].any() and seen[1, 1].any()


def test_the_kernel_matches_its_plain_loop_on_a_replayed_v2_frame():
    env = hc.parallel_env("v2xr", version=2, **SMALL)
    env.reset(seed=0, options={"episode": 2})
    env.step({a: env.action_space(a).sample() for a in env.agents})
    u = env.unwrapped
    perc, cfg = u.frame_state.perception, u.config
    seen = seen_maps(perc, cfg)
    for a in range(len(perc.grids)):
        for k, s in enumerate(("lidar", "radar")):
            assert np.array_equal(seen[a, k], seen_maps_reference(perc, cfg, a, s)), (a, s)
    obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert obs["cav_0"]["free_space"].shape == (2, 32, 128)
    assert np.array_equal(obs["cav_0"]["free_space"], seen_maps(u.frame_state.perception, cfg)[0])


def test_the_kernel_matches_its_plain_loop_among_buildings():
    # v2x_radar's corner buildings: occluders whose extents span many bearing bins of the kernel's index
    env = hc.parallel_env("v2x_radar", version=2, **SMALL)
    env.reset(seed=0, options={"episode": 1})
    u = env.unwrapped
    perc, cfg = u.frame_state.perception, u.config
    seen = seen_maps(perc, cfg)
    boxes, _ = _with_buildings(perc.frame, road_layout(cfg))
    for a in range(len(perc.grids)):
        dist, bearing, lo, hi = (x[0] for x in _angular_extent(boxes, perc.frame.agent_pose[a : a + 1]))
        g, (x0, y0) = perc.grids[a], perc.frame.agent_pose[a, :2]
        for k, s in enumerate(("lidar", "radar")):
            for r, c in np.argwhere(seen[a, k] != seen_maps_reference(perc, cfg, a, s)):
                # grid-aligned facades put some cells exactly on an occluder's edge ray or exactly at its
                # centre's distance: there the two float paths may break the tie differently, nowhere else
                dx, dy = (g.ix0 + c + 0.5) * g.cell - x0, (g.iy0 + r + 0.5) * g.cell - y0
                gap = (np.arctan2(dy, dx) - bearing + np.pi) % (2 * np.pi) - np.pi
                edge = np.minimum(np.abs(gap - lo), np.abs(gap - hi)) < 1e-9
                at_distance = (np.abs(dist - np.hypot(dx, dy)) < 1e-9) & (gap >= lo - 1e-9) & (gap <= hi + 1e-9)
                assert (edge | at_distance).any(), (a, s, r, c)
    assert 0 < seen.mean() < 1  # the buildings hide part of the grid
