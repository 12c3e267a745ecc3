"""Roads are objects: the built-in two keep their geometry and placement rules, and a road of a
user's (``scene.road = "module:Class"`` or registered) shapes the traffic, the agents' places, the
sensors' occluders and the drawing, with no branch in the package."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
from matplotlib.figure import Figure

import hydracollab_env as hc
from hydracollab_env import ConfigError
from hydracollab_env.scenarios import make_config
from hydracollab_env.scenarios.roads import ROADS, Highway, Intersection, Road, register_road, road_layout, road_of
from hydracollab_env.world.scene import LiveScene


def test_the_highway_connects_the_vehicles_nearest_the_traffic_centre_in_vehicle_order():
    xy = np.array([[0.0, 0], [50, 4], [48, 0], [100, 8], [52, 4]])
    assert Highway().connected(xy, ego=0, centre=50.0, n_cav=3).tolist() == [1, 2, 4]


def test_the_intersection_connects_the_ego_first_then_its_nearest_neighbours():
    xy = np.array([[0.0, 0], [0, 60], [3, 57], [40, 0], [0, 50]])
    assert Intersection().connected(xy, ego=1, centre=0.0, n_cav=3).tolist() == [1, 2, 4]


def test_roadside_units_stand_every_80_m_on_the_highway_and_at_the_corner_of_the_intersection():
    cfg = make_config("v2xr", agents={"n_rsu": 2, "rsu_offset_m": [5.0, -6.0]})
    assert Highway().rsu_poses(cfg, 100.0).tolist() == [[105.0, -6.0, 0.0], [185.0, -6.0, 0.0]]
    assert Intersection().rsu_poses(cfg, 100.0).tolist() == [[5.0, -6.0, 0.0]] * 2
    assert Highway().rsu_poses(make_config("v2xr", agents={"n_rsu": 0}), 0.0).shape == (0, 3)


def test_the_intersection_refuses_more_connected_vehicles_than_approaches():
    with pytest.raises(ConfigError, match="agents.n_cav: the intersection has 4 approaches"):
        make_config("v2x_radar", agents={"n_cav": 5})
    assert len(make_config("v2x_radar", agents={"n_cav": 4}).agents.names) == 5


def test_the_highway_draws_a_lane_mark_between_every_two_lanes():
    ax = Figure().add_subplot()
    Highway().draw(ax, make_config("v2xr", scene={"lanes_count": 3}), (0.0, 100.0, -5.0, 15.0))
    assert [tuple(line.get_ydata()) for line in ax.lines] == [(2.0, 2.0), (6.0, 6.0)]
    Intersection().draw(ax, make_config("v2x_radar"), (0.0, 1.0, 0.0, 1.0))
    assert len(ax.lines) == 2


@pytest.mark.parametrize(
    "name, says",
    [
        ("highwya", "did you mean 'highway'"),
        ("json:loads", "expected a hydracollab Road"),
        ("nope_mod:R", "cannot import"),
    ],
)
def test_a_bad_road_is_a_config_error_naming_scene_road(name, says):
    before = dict(ROADS)
    with pytest.raises(ConfigError, match=f"scene.road.*{says}"):
        make_config("v2xr", scene={"road": name})
    assert ROADS == before


USER_ROAD = """
import numpy as np
from hydracollab_env.scenarios.roads import Highway, RoadLayout


class WalledHighway(Highway):
    '''The highway with one tall building on the median at x = 0 and the roadside units 10 m apart.'''

    def layout(self, config):
        base = super().layout(config)
        return RoadLayout(base.areas, base.edges, np.array([[0.0, 30.0, 8.0, 8.0, 0.0]]), np.array([20.0]), base.walls)

    def rsu_poses(self, config, centre):
        return np.array([[centre + 10.0 * k, -8.0, 0.0] for k in range(config.agents.n_rsu)]).reshape(-1, 3)
"""


def test_a_users_road_named_module_class_shapes_placement_geometry_and_the_env(tmp_path, monkeypatch):
    (tmp_path / "my_roads.py").write_text(textwrap.dedent(USER_ROAD))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("hydracollab_env.scenarios.roads.ROADS", dict(ROADS))
    over = {"scene": {"road": "my_roads:WalledHighway", "mode": "live"}, "agents": {"n_rsu": 2}}
    cfg = make_config("v2xr", **over)
    road = road_of(cfg.scene.road)
    assert isinstance(road, Highway) and type(road).__name__ == "WalledHighway"
    assert road_layout(cfg).buildings.tolist() == [[0.0, 30.0, 8.0, 8.0, 0.0]]
    scene = LiveScene(cfg)
    frame = scene.reset(1_000_003)
    rsu = frame.agent_pose[frame.agent_vehicle < 0]
    assert rsu[1, 0] - rsu[0, 0] == 10.0 and (rsu[:, 1] == -8.0).all()
    plain = LiveScene(make_config("v2xr", scene={"mode": "live"}, agents={"n_rsu": 2})).reset(1_000_003)
    assert np.array_equal(frame.boxes, plain.boxes)  # the same highway-env traffic
    env = hc.parallel_env("v2xr", episode={"max_cycles": 2}, **over)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"cav_0", "cav_1", "cav_2", "cav_3", "rsu_0", "rsu_1"}


def test_a_road_registered_by_object_is_found_by_name_and_twice_is_refused(monkeypatch):
    monkeypatch.setattr("hydracollab_env.scenarios.roads.ROADS", dict(ROADS))

    class Narrow(Highway):
        name = "narrow_test"

    road = register_road(Narrow)
    assert road_of("narrow_test") is road and register_road(Narrow) is road
    assert make_config("v2xr", scene={"road": "narrow_test"}).scene.road == "narrow_test"

    class Other(Road):
        name = "narrow_test"

    with pytest.raises(ConfigError, match="registered twice"):
        register_road(Other)
    with pytest.raises(NotImplementedError, match="define layout"):
        Road().layout(make_config("v2xr"))
