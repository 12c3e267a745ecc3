"""Geometry of the v2x_radar intersection and the uav drones' cameras."""

import numpy as np
import pytest
from conftest import synthetic_frame

from hydracollab_env import make_config
from hydracollab_env.scenarios.roads import road_layout
from hydracollab_env.sensing.perception import mount_heights
from hydracollab_env.sensing.sensors import camera_view, visibility, visibility_reference


def corner_frame():
    """The CAV south of the junction heading north; a car on the west arm; the RSU at the corner."""
    boxes = [[2, -30, 4.5, 1.8, np.pi / 2], [-30, 2, 4.5, 1.8, 0.0], [2, 20, 4.5, 1.8, -np.pi / 2]]
    return synthetic_frame(boxes, [[2, -30, np.pi / 2], [6, 6, 0]], [0, -1])


def test_corner_buildings_hide_cross_traffic_from_the_vehicle_but_not_from_the_roadside_unit():
    cfg = make_config("v2x_radar")
    layout = road_layout(cfg)
    assert len(layout.buildings) == 4 and np.all(layout.building_heights > cfg.agents.mount_height_m["rsu"])
    f, heights = corner_frame(), mount_heights(cfg)
    vis = visibility(f, heights, 16, layout).visible
    assert vis[0, 1] == 0.0 and vis[1, 1] == 1.0  # west-arm car: hidden by the south-west building, seen by the RSU
    assert vis[0, 2] == 1.0  # the car straight ahead across the junction: open road
    assert visibility(f, heights, 16).visible[0, 1] == 1.0  # without buildings nothing hides it
    for a in range(2):
        assert np.array_equal(vis[a], visibility_reference(f, a, heights[a], 16, layout))


def test_intersection_agents_have_world_aligned_square_grids_on_one_lattice():
    import hydracollab_env as hc

    env = hc.parallel_env(
        "v2x_radar", scene={"split": "test", "bank_episodes": {"train": 2, "test": 3}}, episode={"max_cycles": 4}
    )
    env.reset(seed=0)
    cfg = env.config
    assert env.grid_shape == (128, 128)
    for g in env.frame_state.perception.grids:
        x0, _, y0, _ = g.extent
        assert (x0 / cfg.bev.cell_m) == pytest.approx(round(x0 / cfg.bev.cell_m)) and (
            y0 / cfg.bev.cell_m
        ) == pytest.approx(round(y0 / cfg.bev.cell_m))


@pytest.mark.parametrize(
    "azimuth, depression, seen, unseen",
    [
        (0.0, np.pi / 4, [(40, 0), (60, 20)], [(-40, 0), (0, 0), (0, 40)]),  # front, 45 deg down
        (np.pi, np.pi / 4, [(-40, 0)], [(40, 0), (0, 0)]),  # rear
        (np.pi / 2, np.pi / 4, [(0, 40)], [(0, -40), (40, 0)]),  # left
        (0.0, np.pi / 2, [(0, 0), (10, 5), (-15, -10)], [(40, 0), (0, 40)]),  # bottom, nadir
    ],
)
def test_a_drone_camera_sees_its_ground_footprint_only(azimuth, depression, seen, unseen):
    cam = make_config("uav").sensors.camera
    pts = np.array(seen + unseen, dtype=np.float64)
    f = synthetic_frame(np.c_[pts, np.full((len(pts), 2), 2.0), np.zeros(len(pts))], [[0, 0, 0]], [-1])
    in_view, slant, ray, _ = camera_view(
        f, np.array([40.0]), np.zeros(len(pts)), azimuth, depression, np.radians(cam.hfov_deg), np.radians(cam.vfov_deg)
    )
    assert in_view[0].tolist() == [True] * len(seen) + [False] * len(unseen)
    assert slant[0] == pytest.approx(np.hypot(np.hypot(pts[:, 0], pts[:, 1]), 40.0))  # range grows off nadir


def test_compiled_camera_view_agrees_with_the_pinhole_formula():
    rng = np.random.default_rng(8)
    pose = np.c_[rng.normal(0, 30, (4, 2)), rng.uniform(-np.pi, np.pi, 4)]
    xy, z = rng.normal(0, 60, (40, 2)), rng.uniform(0, 3, 40)
    heights = np.full(4, 40.0)
    az, dep, hfov, vfov = 0.7, np.pi / 4, np.radians(90), np.radians(70)
    f = synthetic_frame(np.c_[xy, np.full((40, 2), 2.0), np.zeros(40)], pose, [-1] * 4)
    in_view, slant, ray, right = camera_view(f, heights, z, az, dep, hfov, vfov)
    for a in range(4):
        psi = pose[a, 2] + az
        fwd_axis = np.array([np.cos(dep) * np.cos(psi), np.cos(dep) * np.sin(psi), -np.sin(dep)])
        right_axis = np.array([np.sin(psi), -np.cos(psi), 0.0])
        up_axis = np.cross(right_axis, fwd_axis)
        for t in range(40):
            v = np.array([*(xy[t] - pose[a, :2]), z[t] - heights[a]])
            fw, rt, up = v @ fwd_axis, v @ right_axis, v @ up_axis
            assert in_view[a, t] == (fw > 0 and abs(rt) <= fw * np.tan(hfov / 2) and abs(up) <= fw * np.tan(vfov / 2))
            assert slant[a, t] == pytest.approx(np.linalg.norm(v), abs=1e-9)
            assert np.allclose(ray[a, t], v[:2] / np.linalg.norm(v), atol=1e-12)
        assert np.allclose(right[a], right_axis[:2])
    assert in_view.any() and not in_view.all()
