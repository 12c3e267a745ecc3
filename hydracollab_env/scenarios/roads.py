"""Roads as objects: a :class:`Road` says what a scene's road is (its static geometry, its traffic,
where the agents stand, the constants its traffic drives by, how it draws); ``scene.road`` names one.

Built in: ``highway`` is highway-env's ``highway-v0`` (lanes along +x, centres y = 0, 4, 8, ...);
``intersection`` is ``intersection-v0`` (two 8 m roads crossing at the origin, along x and y, 111 m
arms) with four corner buildings that occlude. A user's road subclasses :class:`Road` and is
registered (:func:`register_road`) or named ``"module:Class"`` in ``scene.road``.

Agents: CAVs are vehicles of the traffic (highway: the ones nearest the traffic centre;
intersection: highway-env's ego approaching from +y, then its nearest neighbours), RSUs stand at a
fixed position, drones (``uav``) fly a cross formation above the traffic centre at the traffic's
initial median speed (highway) or hover (intersection).
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..config import Config, ConfigError
from ..plugins import closest, code_fingerprint, is_entry_point, load

HIGHWAY_BARRIER_SPAN_M = (1000.0, 6000.0)  # noise barriers from x = -1 km to 6 km (where the scenes drive)
INTERSECTION_ARM_M = 111.0  # highway-env intersection: access length 100 m + outer distance 11 m
INTERSECTION_HALF_WIDTH_M = 4.0  # one 4 m lane each way
INTERSECTION_MOUTH_M = 11.0  # road edges stop where the corner kerbs start
#: IDM constants highway-env's IntersectionEnv writes onto the IDMVehicle *class*
#: at reset; applied only while an intersection scene runs, so that they never
#: leak into a highway scene of the same process.
INTERSECTION_IDM = {"DISTANCE_WANTED": 7.0, "COMFORT_ACC_MAX": 6.0, "COMFORT_ACC_MIN": -3.0}


@dataclass(frozen=True)
class RoadLayout:
    """Static geometry of a scene, world frame, metres."""

    areas: np.ndarray  # (K, 4) drivable rectangles [x0, x1, y0, y1]
    edges: np.ndarray  # (E, 5) road-edge segments [x0, y0, x1, y1, outward]: outward +1 = left of x0->x1, -1 = right
    buildings: np.ndarray  # (B, 5) static occluders [x, y, length, width, yaw]
    building_heights: np.ndarray  # (B,)
    walls: np.ndarray  # (W, 5) radar reflectors [x0, y0, x1, y1, outward] (noise barriers, facades), as edges


class Road:
    """What a scene's road is. A subclass overrides :meth:`layout` and :meth:`traffic`, and where the
    defaults (the highway's) do not fit, the agents' placement, the traffic constants, :meth:`check`
    and :meth:`draw`. World frame, metres, radians."""

    name: str = ""

    def layout(self, config: Config) -> RoadLayout:
        """The static geometry sensors and rendering share: drivable areas, edges, buildings, walls."""
        raise NotImplementedError(f"road {self.name!r}: define layout(config)")

    def traffic(self, config: Config, common: dict):
        """The unwrapped highway-env env whose road the scene steps (`common`: highway-env's config keys
        every road shares: one controlled vehicle, the frame rate, offscreen rendering)."""
        raise NotImplementedError(f"road {self.name!r}: define traffic(config, common)")

    @contextmanager
    def constants(self):
        """The traffic's class-level constants, set while the scene resets and steps (default: none)."""
        yield

    def connected(self, xy: np.ndarray, ego: int, centre: float, n_cav: int) -> np.ndarray:
        """Indices (n_cav,) of the vehicles (positions `xy` (N, 2); highway-env's ego `ego`; the traffic's
        median x `centre`) that are connected: the nearest to the centre, in vehicle order."""
        return np.sort(np.argsort(np.abs(xy[:, 0] - centre), kind="stable")[:n_cav])

    def rsu_poses(self, config: Config, centre: float) -> np.ndarray:
        """(n_rsu, 3) [x, y, yaw] of the roadside units: every 80 m from the traffic centre, offset."""
        dx, dy = config.agents.rsu_offset_m
        poses = [[centre + dx + 80.0 * k, dy, 0.0] for k in range(config.agents.n_rsu)]
        return np.array(poses, dtype=np.float64).reshape(-1, 3)

    def formation(self, config: Config, centre: float, speeds: np.ndarray) -> tuple[float, float, float]:
        """The drones' cross centre (x, y) and their speed along +x (m/s): over the lanes' middle at
        the traffic's median speed (`speeds` (N,) m/s)."""
        return centre, 2.0 * config.scene.lanes_count - 2.0, float(np.median(speeds))

    def check(self, config: Config) -> None:
        """A :class:`ConfigError` naming the key where `config` does not fit this road (default: fits)."""

    def draw(self, ax, config: Config, view: tuple[float, float, float, float]) -> None:
        """What the drivable areas and buildings do not show (lane marks) inside `view` on a matplotlib axes."""

    def fingerprint(self) -> str:
        """sha256[:16] of the road's code: its classes' sources up to :class:`Road`."""
        return code_fingerprint(self, Road)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class Highway(Road):
    """highway-env's ``highway-v0``: ``scene.lanes_count`` lanes along +x, noise barriers on alternate sides."""

    name = "highway"

    def layout(self, config: Config) -> RoadLayout:
        sc = config.scene
        far = 1e5
        lo, hi = -2.0, 4.0 * sc.lanes_count - 2.0  # lanes 4 m wide, centres y = 0, 4, ...
        walls = []
        if sc.barrier_spacing_m > 0 and sc.barrier_length_m > 0:  # alternate sides, over the scenes' stretch
            for k, x0 in enumerate(
                np.arange(-HIGHWAY_BARRIER_SPAN_M[0], HIGHWAY_BARRIER_SPAN_M[1], sc.barrier_spacing_m)
            ):
                y, out = (lo - 1.0, -1.0) if k % 2 == 0 else (hi + 1.0, 1.0)  # 1 m beyond the road edge
                walls.append([x0, y, x0 + sc.barrier_length_m, y, out])
        return RoadLayout(
            areas=np.array([[-far, far, lo, hi]]),
            edges=np.array([[-far, lo, far, lo, -1.0], [-far, hi, far, hi, 1.0]]),
            buildings=np.zeros((0, 5)),
            building_heights=np.zeros(0),
            walls=np.array(walls, dtype=np.float64).reshape(-1, 5),
        )

    def traffic(self, config: Config, common: dict):
        import gymnasium as gym
        import highway_env  # noqa: F401  (registers the envs)

        sc = config.scene
        extra = {
            "lanes_count": sc.lanes_count,
            "vehicles_count": sc.vehicles_count,
            "vehicles_density": sc.vehicles_density,
            "observation": {"type": "TimeToCollision", "horizon": 1},
        }
        return gym.make("highway-v0", config={**common, **extra}).unwrapped

    def draw(self, ax, config: Config, view: tuple[float, float, float, float]) -> None:
        x0, x1 = view[:2]
        for k in range(1, config.scene.lanes_count):
            ax.plot([x0, x1], [4 * k - 2] * 2, color="white", lw=1, ls="--", zorder=1)


class Intersection(Road):
    """highway-env's ``intersection-v0`` with four corner buildings (``scene.building_*``) that occlude."""

    name = "intersection"

    def layout(self, config: Config) -> RoadLayout:
        sc = config.scene
        w, arm, mouth = INTERSECTION_HALF_WIDTH_M, INTERSECTION_ARM_M, INTERSECTION_MOUTH_M
        edges = []
        for side in (-w, w):
            for a, b in ((mouth, arm), (-arm, -mouth)):
                edges.append([side, a, side, b, -np.sign(side)])  # along the y road (direction +y, left = -x)
                edges.append([a, side, b, side, np.sign(side)])  # along the x road (direction +x, left = +y)
        c = sc.building_setback_m + sc.building_size_m / 2
        buildings = np.array(
            [[sx * c, sy * c, sc.building_size_m, sc.building_size_m, 0.0] for sx in (-1, 1) for sy in (-1, 1)]
        )
        walls = []  # the two facades of each corner building that face the roads (outward: into the building)
        near, far_side = sc.building_setback_m, sc.building_setback_m + sc.building_size_m
        for sx in (-1, 1):
            for sy in (-1, 1):
                walls.append([sx * near, sy * near, sx * near, sy * far_side, sx * sy * -1.0])  # faces the y road
                walls.append([sx * near, sy * near, sx * far_side, sy * near, sx * sy * 1.0])  # faces the x road
        return RoadLayout(
            areas=np.array([[-w, w, -arm, arm], [-arm, arm, -w, w]]),
            edges=np.array(edges, dtype=np.float64),
            buildings=buildings,
            building_heights=np.full(4, sc.building_height_m),
            walls=np.array(walls, dtype=np.float64),
        )

    def traffic(self, config: Config, common: dict):
        # the class itself: gym.make("intersection-v0") warns that a v2 exists (same class)
        from highway_env.envs.intersection_env import IntersectionEnv

        with self.constants():  # the constructor resets too
            return IntersectionEnv(
                config={**common, "initial_vehicle_count": config.scene.vehicles_count, "spawn_probability": 0.6}
            )

    @contextmanager
    def constants(self):
        from highway_env.vehicle.behavior import IDMVehicle

        saved = {k: getattr(IDMVehicle, k) for k in INTERSECTION_IDM}
        try:
            for k, v in INTERSECTION_IDM.items():
                setattr(IDMVehicle, k, v)
            yield
        finally:
            for k, v in saved.items():
                setattr(IDMVehicle, k, v)

    def connected(self, xy: np.ndarray, ego: int, centre: float, n_cav: int) -> np.ndarray:
        """The ego approaching the intersection first, then its nearest neighbours."""
        return np.argsort(np.hypot(*(xy - xy[ego]).T), kind="stable")[:n_cav]

    def rsu_poses(self, config: Config, centre: float) -> np.ndarray:
        """Every roadside unit at the corner offset ``agents.rsu_offset_m``."""
        dx, dy = config.agents.rsu_offset_m
        return np.array([[dx, dy, 0.0]] * config.agents.n_rsu, dtype=np.float64).reshape(-1, 3)

    def formation(self, config: Config, centre: float, speeds: np.ndarray) -> tuple[float, float, float]:
        return centre, 0.0, 0.0

    def check(self, config: Config) -> None:
        if config.agents.n_cav > 4:
            raise ConfigError("config agents.n_cav: the intersection has 4 approaches: at most 4 connected vehicles")


ROADS: dict[str, Road] = {}


def register_road(road: Road | type, name: str | None = None) -> Road:
    """Make `road` (an object or a :class:`Road` subclass) the road ``scene.road = name`` names
    (default: its ``name``); the same road again is a no-op, another under a taken name a ConfigError."""
    obj = road() if isinstance(road, type) and issubclass(road, Road) else road
    if not isinstance(obj, Road):
        raise ConfigError(f"config scene.road: expected a hydracollab Road (or subclass), got {type(obj).__name__}")
    name = obj.name if name is None else name
    if not isinstance(name, str) or not name:
        raise ConfigError(f"register_road {obj!r}: a road needs a non-empty name")
    known = ROADS.get(name)
    if known is not None and known is not obj and type(known) is not type(obj):
        raise ConfigError(f"road {name!r} is registered twice ({known!r} and {obj!r})")
    return ROADS.setdefault(name, obj)


def road_of(name: str) -> Road:
    """The road ``scene.road = name`` names: a registered name or ``"module:Class"`` (imported now and
    registered under that string); a :class:`ConfigError` naming ``scene.road`` otherwise."""
    if isinstance(name, str) and name in ROADS:
        return ROADS[name]
    if is_entry_point(name):
        return register_road(load(name, f"config scene.road {name!r}", ConfigError), name)
    raise ConfigError(
        f"config scene.road: expected one of {tuple(ROADS)} or 'module:Class' of your own, got {name!r}"
        f"{closest(name, ROADS)}"
    )


def road_layout(config: Config) -> RoadLayout:
    """The static geometry of `config`'s road (:meth:`Road.layout`)."""
    return road_of(config.scene.road).layout(config)


register_road(Highway)
register_road(Intersection)
BUILT_IN_ROADS = tuple(ROADS)  # their code is the package's (the caches key it by its modules)
