"""Typed configuration of a hydracollab scenario: the schema.

Every section is a dataclass with ``validate()``; ``scenarios.make_config`` builds a
scenario's config and applies nested overrides (:func:`apply_overrides`), e.g.::

    make_config("v2xr", comm={"budget_bytes": 2e5}, reward={"gamma": 0.05})

An unknown section or key, a wrong type or an impossible value raises
:class:`ConfigError` naming ``section.key``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .plugins import is_entry_point

CAMERAS = ("cam_front", "cam_rear", "cam_left", "cam_right", "cam_bottom")
SENSOR_KINDS = ("lidar", "radar") + CAMERAS  # global sensor order: every (A, S) table uses it
WEATHERS = ("clear", "rain", "fog", "snow")
AGENT_KINDS = ("cav", "rsu", "uav")


def agent_kind(name: str) -> str:
    """The kind of agent `name` (one of :data:`AGENT_KINDS`): its name up to the first "_" ("rsu_0" -> "rsu")."""
    return name.split("_")[0]


METRICS = ("iou", "distance")
HEADLINE_METRICS = {"iou": "ap@0.7", "distance": "map"}  # the AP column tables and plots lead with, per metric
V2X_TYPES = ("lidar", "radar", "lidar+radar")  # feature types of the V2X presets


GEOMETRY_WEIGHTINGS = ("precision", "evidence")
CALIBRATIONS = ("trained", "matched")  # bev.calibration: what the fusion knows of each view's precision


# scene fields that change what sensors see, never the traffic: not part of a bank's key
SENSING_ONLY_SCENE_FIELDS = (
    "mode",
    "split",
    "cache_dir",
    "weather",
    "weather_shares",
    "barrier_spacing_m",
    "barrier_length_m",
    "replay_cache_frames",
)


MAX_FRAME_BYTES = 1e12  # bytes one receiver could get in a frame, far above any preset's (reward range checks)
MAX_REWARD = 1e30  # the most a frame's byte price may reach: float32 (the torchrl env's rewards) ends at 3.4e38


class ConfigError(ValueError):
    """A configuration key is unknown or its value is impossible."""


MAX_SEED_START = 2**31 - 10**7  # the scene seeds count up from a split's start
MAX_RATE_PER_FRAME = 1000.0  # false positives / clutter returns per sensor per frame (Poisson mean)
MAX_GRID_CELLS = 1024  # BEV cells along an axis
MAX_SPACING_M = 10_000.0  # the drones' cross formation
MAX_DISTANCE_M = 10_000.0  # metres: an agent's offsets and grid placement, a grid's half-extent (any road is shorter)
MAX_FEATURE_DIM = 4096  # floats a feature cell or box carries (D_l, D_b): 16 kB, far above any detector's 64
#: one scene's peer maps (A x P x T x H x W float32): the exchange holds several times this (3.3 GB measured at
#: 120 connected vehicles without comm.max_peers, 702 MB of maps); v2xr_dense holds 5.3 MB
MAX_OBSERVATION_BYTES = 256 * 2**20
MAX_AGENTS = 256  # agents of a kind: every receiver observes A - 1 peers' maps, A x (A - 1) a frame
MAX_PEER_SLOTS = 32  # comm.max_peers: the most slots a gate checkpoint holds (agents/checkpoint.py)
MAX_BANK_EPISODES = 1000  # a split's bank is simulated once, ~2 s an episode here: 1,000 is half an hour


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"config {key}: {msg}")


def is_int(v) -> bool:
    """An integer that is not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_finite(v) -> bool:
    """A finite real number that is not a bool (and not a string); a Python int too large for a
    float is not finite."""
    if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, (bool, np.bool_)):
        return False
    try:
        return bool(np.isfinite(float(v)))
    except OverflowError:
        return False


def _check_number(value, key: str, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> None:
    """`value` a finite real (not a bool or string) within [lo, hi] ((lo, hi] with lo_open)."""
    ok = _is_finite(value) and (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value <= hi)
    bounds = f"{'(' if lo_open else '['}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
    _check(ok, key, f"expected a finite number in {bounds}, got {value!r}")


def _check_pair(value, key: str) -> None:
    """`value` a pair of finite reals (x, y), metres, each within +-MAX_DISTANCE_M."""
    ok = isinstance(value, (tuple, list)) and len(value) == 2
    ok = ok and all(_is_finite(v) and abs(v) <= MAX_DISTANCE_M for v in value)
    _check(ok, key, f"expected (x, y): two finite numbers of metres within +-{MAX_DISTANCE_M:g}, got {value!r}")


def _check_weather_shares(value, key: str) -> None:
    """`value` a dict of a share >= 0 for each of WEATHERS, not all 0."""
    ok = (
        isinstance(value, dict)
        and set(value) == set(WEATHERS)
        and all(_is_finite(v) and v >= 0 for v in value.values())
        and sum(value.values()) > 0
    )
    _check(ok, key, f"expected a share >= 0 for each of {WEATHERS} (not all 0), got {value!r}")


@dataclass
class SceneConfig:
    """Traffic simulation (highway-env) and scene banks."""

    mode: str = "replay"  # "live" steps highway-env; "replay" reads a scene bank
    split: str = "train"  # "train" | "test": disjoint seed ranges
    road: str = "highway"  # a registered road (scenarios.roads): "highway" (highway-v0) | "intersection" | module:Class
    lanes_count: int = 4  # highway only
    vehicles_count: int = 30  # traffic vehicles besides the connected ones' pick
    vehicles_density: float = 2.0  # highway-env spacing factor (higher = denser)
    truck_fraction: float = 0.15  # share of traffic made large vehicles (radar multipath)
    truck_length_m: float = 8.0
    truck_width_m: float = 2.5
    frame_dt_s: float = 0.1  # one frame = one highway-env road step of this length
    weather: str = "clear"  # one of WEATHERS (degrades lidar and cameras), or "mixed": drawn per episode ...
    # ... with these shares; the default follows V2X-R, whose evaluation has normal, foggy and snowy
    # scenes (Huang et al. 2024: every test scene in each of the three conditions), rain not among them
    weather_shares: dict = field(default_factory=lambda: {"clear": 1 / 3, "rain": 0.0, "fog": 1 / 3, "snow": 1 / 3})
    # highway noise barriers (concrete walls: radar multipath, sensors.radar.wall_ghost_prob): one
    # barrier_length_m stretch every barrier_spacing_m, on alternate sides of the road (0: none)
    barrier_spacing_m: float = 400.0
    barrier_length_m: float = 150.0
    building_setback_m: float = 7.0  # intersection: corner buildings start this far from the road centre lines
    building_size_m: float = 30.0  # intersection: side of each square corner building
    building_height_m: float = 15.0
    train_seed_start: int = 0
    test_seed_start: int = 1_000_000
    bank_episodes: dict = field(default_factory=lambda: {"train": 32, "test": 8})
    cache_dir: str | None = None  # None: $HYDRACOLLAB_CACHE or ~/.cache/hydracollab
    replay_cache_frames: int = 512  # replayed frames whose perception is memoised (~0.5 MB each; 0: off)

    def validate(self) -> None:
        _check(self.mode in ("live", "replay"), "scene.mode", f"expected 'live' or 'replay', got {self.mode!r}")
        _check(self.split in ("train", "test"), "scene.split", f"expected 'train' or 'test', got {self.split!r}")
        _check(isinstance(self.road, str), "scene.road", f"expected a road's name, got {self.road!r}")
        _check(
            self.building_setback_m >= 4.5,
            "scene.building_setback_m",
            "buildings must stand off the 8 m road (>= 4.5 m)",
        )
        _check(self.building_size_m > 0 and self.building_height_m > 0, "scene.building_size_m", "sizes must be > 0")
        _check(1 <= self.lanes_count <= 8, "scene.lanes_count", f"expected 1..8, got {self.lanes_count}")
        _check(0 <= self.vehicles_count <= 200, "scene.vehicles_count", f"expected 0..200, got {self.vehicles_count}")
        # highway-env's spacing factor (its default 1, the presets 2-3): 0.1 spaces the traffic 10x wider
        _check_number(self.vehicles_density, "scene.vehicles_density", 0.1, 10.0)
        _check(0.0 <= self.truck_fraction <= 1.0, "scene.truck_fraction", "expected [0, 1]")
        _check(self.truck_length_m > 0 and self.truck_width_m > 0, "scene.truck_length_m", "sizes must be > 0")
        hz = 1.0 / self.frame_dt_s if _is_finite(self.frame_dt_s) and self.frame_dt_s > 0 else 0.0
        _check(  # highway-env steps at an integer frequency and a frame is one step: 1..100 Hz
            1 <= hz <= 100 and abs(hz - round(hz)) < 1e-9 * hz,
            "scene.frame_dt_s",
            f"expected 1 / n s for an integer n in 1..100 (0.1 = 10 Hz), got {self.frame_dt_s!r}",
        )
        _check(
            self.weather in WEATHERS + ("mixed",),
            "scene.weather",
            f"expected one of {WEATHERS + ('mixed',)}, got {self.weather!r}",
        )
        _check(self.train_seed_start >= 0 and self.test_seed_start >= 0, "scene.train_seed_start", "seeds must be >= 0")
        for k in ("train_seed_start", "test_seed_start"):  # highway-env and numpy seeds are 32-bit
            _check(
                getattr(self, k) <= MAX_SEED_START,
                f"scene.{k}",
                f"expected <= {MAX_SEED_START}, got {getattr(self, k)!r}",
            )
        if self.cache_dir is not None:
            _check(
                isinstance(self.cache_dir, str) and 0 < len(self.cache_dir) <= 1024,
                "scene.cache_dir",
                f"expected a folder path of 1..1024 characters, got {str(self.cache_dir)[:40]!r}...",
            )
            _check(
                not os.path.exists(self.cache_dir) or os.path.isdir(self.cache_dir),
                "scene.cache_dir",
                f"{self.cache_dir!r} exists and is not a folder",
            )
        _check(
            abs(self.test_seed_start - self.train_seed_start) >= 100_000,
            "scene.test_seed_start",
            "train and test seed ranges must be disjoint (start at least 100000 apart)",
        )
        _check(self.replay_cache_frames >= 0, "scene.replay_cache_frames", "must be >= 0")
        _check_weather_shares(self.weather_shares, "scene.weather_shares")
        _check_number(self.barrier_spacing_m, "scene.barrier_spacing_m", 0.0)  # 0: no barriers
        _check_number(self.barrier_length_m, "scene.barrier_length_m", 0.0, self.barrier_spacing_m)
        _check(
            isinstance(self.bank_episodes, dict)
            and set(self.bank_episodes) == {"train", "test"}
            and all(is_int(v) and 1 <= v <= MAX_BANK_EPISODES for v in self.bank_episodes.values()),
            "scene.bank_episodes",
            f"expected {{'train': n, 'test': n}} with 1 <= n <= {MAX_BANK_EPISODES}, got {self.bank_episodes!r}",
        )

    def split_seed_start(self, split: str | None = None) -> int:
        split = split or self.split
        return self.train_seed_start if split == "train" else self.test_seed_start


@dataclass
class AgentsConfig:
    """Who collaborates: connected vehicles picked from the traffic, roadside units, drones."""

    n_cav: int = 4
    n_rsu: int = 1
    n_uav: int = 0
    suites: dict = field(
        default_factory=lambda: {"cav": ["lidar", "radar"], "rsu": ["lidar", "radar"], "uav": list(CAMERAS)}
    )
    per_agent_suites: dict = field(default_factory=dict)  # e.g. {"cav_1": ["lidar"]}
    mount_height_m: dict = field(default_factory=lambda: {"cav": 1.9, "rsu": 6.0, "uav": 40.0})  # uav: flight altitude
    rsu_offset_m: tuple = (
        60.0,
        -4.0,
    )  # RSU position: highway: x ahead of the traffic centre at t=0, y; intersection: absolute
    rsu_grid_offset_m: tuple = (0.0, 10.0)  # RSU grid centre relative to its pose (looks over the road)
    cav_grid_ahead_m: float = 0.0  # CAV grid centre this far ahead of the vehicle along its heading
    uav_spacing_m: float = 30.0  # cross formation: the centre drone and one this far ahead, behind, left and right

    @property
    def names(self) -> list[str]:
        return [f"{kind}_{k}" for kind, n in self.counts.items() for k in range(n)]

    @property
    def counts(self) -> dict:
        return {"cav": self.n_cav, "rsu": self.n_rsu, "uav": self.n_uav}

    def suite(self, name: str) -> tuple[str, ...]:
        if name in self.per_agent_suites:
            return tuple(self.per_agent_suites[name])
        return tuple(self.suites[agent_kind(name)])

    def validate(self) -> None:
        for kind, n in self.counts.items():
            _check(is_int(n) and 0 <= n <= MAX_AGENTS, f"agents.n_{kind}", f"expected int 0..{MAX_AGENTS}, got {n!r}")
        _check(sum(self.counts.values()) >= 2, "agents.n_cav", "need at least 2 agents to collaborate")
        _check(self.n_uav <= 5, "agents.n_uav", f"the cross formation holds at most 5 drones, got {self.n_uav}")
        for kind, suite in self.suites.items():
            _check(kind in AGENT_KINDS, f"agents.suites.{kind}", f"unknown agent kind, expected one of {AGENT_KINDS}")
            for s in suite:
                _check(s in SENSOR_KINDS, f"agents.suites.{kind}", f"unknown sensor {s!r}, expected {SENSOR_KINDS}")
        for name, suite in self.per_agent_suites.items():
            _check(
                name in self.names, f"agents.per_agent_suites.{name}", f"unknown agent, expected one of {self.names}"
            )
            for s in suite:
                _check(
                    s in SENSOR_KINDS,
                    f"agents.per_agent_suites.{name}",
                    f"unknown sensor {s!r}, expected {SENSOR_KINDS}",
                )
        for kind, n in self.counts.items():
            if n:
                _check(kind in self.suites, f"agents.suites.{kind}", "missing suite")
                _check(self.mount_height_m.get(kind, 0) > 0, f"agents.mount_height_m.{kind}", "must be > 0")
        _check_number(self.uav_spacing_m, "agents.uav_spacing_m", 0.0, MAX_SPACING_M, lo_open=True)
        _check_pair(self.rsu_offset_m, "agents.rsu_offset_m")
        _check_pair(self.rsu_grid_offset_m, "agents.rsu_grid_offset_m")
        _check_number(self.cav_grid_ahead_m, "agents.cav_grid_ahead_m", -MAX_DISTANCE_M, MAX_DISTANCE_M)
        for kind in AGENT_KINDS:
            if kind in self.mount_height_m:
                _check_number(self.mount_height_m[kind], f"agents.mount_height_m.{kind}", 0.0, lo_open=True)
        for kind in self.mount_height_m:
            _check(kind in AGENT_KINDS, f"agents.mount_height_m.{kind}", f"unknown agent kind, expected {AGENT_KINDS}")


@dataclass
class LidarConfig:
    """Lidar model. Defaults: a 64-beam automotive lidar (V2X-R / OPV2V use ~120 m nominal;
    we use 70 m effective range for car-sized targets), cm-level ranging noise."""

    range_m: float = 70.0
    fov_deg: float = 360.0
    p_detect_max: float = 0.97
    min_visible_fraction: float = 0.15  # below this, no points land on the target
    pos_noise_m: float = 0.08  # sigma at 0 m ...
    pos_noise_per_m: float = 0.004  # ... growing with range (sparser points)
    size_noise_m: float = 0.10
    yaw_noise_rad: float = 0.03
    score_max: float = 0.92
    false_positive_rate: float = 0.2  # per frame, uniform in range
    # weather: attenuation shortens range, scattering adds noise (fog: Bijelic et al. CVPR 2020, about
    # half the range in moderate fog; snow: Hahner et al. CVPR 2022, attenuation plus returns from
    # flakes near the sensor, the snow_clutter_* below; rain: Kutila et al. 2018)
    weather_range_factor: dict = field(default_factory=lambda: {"clear": 1.0, "rain": 0.7, "fog": 0.4, "snow": 0.6})
    weather_noise_factor: dict = field(default_factory=lambda: {"clear": 1.0, "rain": 1.6, "fog": 2.5, "snow": 1.8})
    snow_clutter_rate: float = 3.0  # false near-range returns per frame in snow (clustered flakes) ...
    snow_clutter_range_m: float = 15.0  # ... within this range of the sensor
    # per-agent condition drawn per episode: a soiled or iced cover blocks part of the beams, which
    # shortens range and adds noise (a fusion knows it only with bev.calibration = "matched")
    degraded_prob: float = 0.1
    degraded_range_factor: float = 0.5
    degraded_noise_factor: float = 2.0
    # window blockage (fidelity III; sensing/persistence.py): per episode each agent's lidar window is
    # blocked over one azimuth sector with this probability (mud, a wet or snow-covered patch of the
    # cover: Bijelic et al., IV 2018; Heinzler et al., IV 2019 and RA-L 2020, where such a patch
    # removes the returns behind it and shows in the point density); inside it a return survives with
    # blockage_transmission. The sources measure the effect, not its prevalence: the prevalence is the
    # cover's degraded_prob (0.1), studied over [0, 0.3]. 0: off (v1)
    blockage_prob: float = 0.0
    blockage_width_deg: float = 90.0  # the blocked sector's width, [30, 180] degrees, centred at a uniform azimuth
    blockage_transmission: float = 0.05  # share of returns that get through the blocked sector, [0, 0.5]


@dataclass
class RadarConfig:
    """4D imaging radar: long range, weather-proof, coarse geometry, multipath clutter
    (Huang et al., V2X-R; Yang et al., V2X-Radar: radar points are sparse and noisy)."""

    range_m: float = 150.0
    fov_deg: float = 360.0
    p_detect_max: float = 0.9
    min_visible_fraction: float = 0.05
    pos_noise_m: float = 0.35
    pos_noise_per_m: float = 0.006
    size_noise_m: float = 0.6
    yaw_noise_rad: float = 0.25
    score_max: float = 0.7
    geometry_weight: float = 0.25  # weight of radar boxes in a fused feature's geometry (bev.geometry = "evidence")
    guardrail_clutter_rate: float = 15.0  # false targets per frame along both guardrails within +-range
    truck_clutter_rate: float = 1.5  # multipath ghosts per detected large vehicle per frame
    clutter_score: tuple = (0.3, 0.75)
    # multipath off walls (highway noise barriers, building facades): each detected vehicle casts a
    # ghost at its mirror image behind each wall within range with this probability (Kraus et al.,
    # ITSC 2020: ghost targets mirrored behind reflective surfaces), so ghosts depend on where an
    # agent is and what it sees
    wall_ghost_prob: float = 0.3
    # ghosts persist while their geometry does (sensing/persistence.py): whether a detected vehicle casts a
    # truck or wall ghost, and where, is drawn once per (episode, agent, vehicle[, wall]); off: every frame (v1)
    persistent_ghosts: bool = False
    # radome blockage (snow, ice or mud on the radome blinds a radar sector: the blockage detection
    # automotive radars carry for it); as sensors.lidar.blockage_*, 0: off (v1)
    blockage_prob: float = 0.0
    blockage_width_deg: float = 90.0
    blockage_transmission: float = 0.05


@dataclass
class CameraConfig:
    """Drone cameras (UAV3D-like rig: four oblique views and one nadir view). Each camera is
    a pinhole frustum from the drone's altitude; monocular depth error grows with range
    (a few per cent of the slant range), bearing is accurate; weather shortens range."""

    mounts: dict = field(
        default_factory=lambda: {  # camera -> (azimuth from the drone's heading, depression below horizontal), degrees
            "cam_front": (0.0, 45.0),
            "cam_rear": (180.0, 45.0),
            "cam_left": (90.0, 45.0),
            "cam_right": (-90.0, 45.0),
            "cam_bottom": (0.0, 90.0),
        }
    )
    hfov_deg: float = 90.0
    vfov_deg: float = 70.0
    range_m: float = 110.0  # slant range at which a car's detection probability reaches 0
    p_detect_max: float = 0.95
    min_visible_fraction: float = 0.2
    depth_noise_m: float = 0.15  # sigma along the viewing ray at 0 m ...
    depth_noise_per_m: float = 0.02  # ... growing with slant range (monocular depth)
    lateral_noise_m: float = 0.05  # sigma across the ray at 0 m ...
    lateral_noise_per_m: float = 0.002
    size_noise_m: float = 0.25
    yaw_noise_rad: float = 0.08
    score_max: float = 0.85
    false_positive_rate: float = 0.5  # per camera per frame, uniform on the road in view
    weather_range_factor: dict = field(default_factory=lambda: {"clear": 1.0, "rain": 0.8, "fog": 0.5, "snow": 0.6})
    weather_noise_factor: dict = field(default_factory=lambda: {"clear": 1.0, "rain": 1.3, "fog": 2.0, "snow": 1.6})


@dataclass
class SensorsConfig:
    lidar: LidarConfig = field(default_factory=LidarConfig)
    radar: RadarConfig = field(default_factory=RadarConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    car_height_m: float = 1.5
    truck_height_m: float = 3.5
    occlusion_samples: int = 16  # rays per target when measuring its visible fraction
    # fidelity III (sensing/persistence.py). AR(1) correlation from one frame to the next of each
    # (agent, sensor, target) detection's centre offset (in units of its sigma): the same object seen
    # from nearly the same viewpoint a frame later has nearly the same error. Derivation (10 Hz): on a
    # highway the bearing from a sensor to a target 20-60 m away turns by under 1 degree a frame, so
    # the points that land on it, and the box fitted to them, change little; a correlation time of
    # ~1 s gives rho = exp(-0.1 / 0.95) = 0.9. Studied over [0, 0.95]; 0: every frame fresh (v1)
    offset_correlation: float = 0.0
    # which independent draw of the per-frame noise (detections, misses, clutter, offsets' innovations,
    # pose jitter) the frames get; the scene, weather, covers, blockages and pose drift stay. 0: v1's
    noise_draw: int = 0

    def validate(self) -> None:
        for name in ("lidar", "radar"):
            s = getattr(self, name)
            _check(s.range_m > 0, f"sensors.{name}.range_m", "must be > 0")
            _check(0 < s.fov_deg <= 360, f"sensors.{name}.fov_deg", "expected (0, 360]")
            _check(0 <= s.p_detect_max <= 1, f"sensors.{name}.p_detect_max", "expected [0, 1]")
            _check(0 <= s.min_visible_fraction < 1, f"sensors.{name}.min_visible_fraction", "expected [0, 1)")
            _check(0 < s.score_max < 1, f"sensors.{name}.score_max", "expected (0, 1)")
        for name in ("lidar", "radar", "camera"):
            sec = getattr(self, name)
            for f in dataclasses.fields(sec):
                v = getattr(sec, f.name)
                if f.name in ("weather_range_factor", "weather_noise_factor"):
                    for w, x in v.items():
                        _check(w in WEATHERS, f"sensors.{name}.{f.name}.{w}", f"unknown weather, expected {WEATHERS}")
                        _check_number(x, f"sensors.{name}.{f.name}.{w}", 0.0, lo_open=True)
                elif f.name.endswith("_rate"):  # a Poisson count per frame: each one is drawn and splatted
                    _check_number(v, f"sensors.{name}.{f.name}", 0.0, MAX_RATE_PER_FRAME)
                elif f.type in (float, "float", int, "int"):
                    _check_number(v, f"sensors.{name}.{f.name}", 0.0)
        _check_number(self.car_height_m, "sensors.car_height_m", 0.0, lo_open=True)
        _check_number(self.truck_height_m, "sensors.truck_height_m", 0.0, lo_open=True)
        lo, hi = self.radar.clutter_score
        _check(
            _is_finite(lo) and _is_finite(hi) and 0 < lo <= hi < 1,
            "sensors.radar.clutter_score",
            "expected 0 < lo <= hi < 1",
        )
        li, ra = self.lidar, self.radar
        _check(li.snow_clutter_range_m > 0, "sensors.lidar.snow_clutter_range_m", "must be > 0")
        _check(0 <= li.degraded_prob <= 1, "sensors.lidar.degraded_prob", "expected [0, 1]")
        _check(0 < li.degraded_range_factor <= 1, "sensors.lidar.degraded_range_factor", "expected (0, 1]")
        _check(li.degraded_noise_factor >= 1, "sensors.lidar.degraded_noise_factor", "expected >= 1")
        _check(0 <= ra.wall_ghost_prob <= 1, "sensors.radar.wall_ghost_prob", "expected [0, 1]")
        _check(
            isinstance(ra.persistent_ghosts, bool),
            "sensors.radar.persistent_ghosts",
            f"expected a bool, got {ra.persistent_ghosts!r}",
        )
        for name, s in (("lidar", li), ("radar", ra)):
            _check_number(s.blockage_prob, f"sensors.{name}.blockage_prob", 0.0, 1.0)
            _check_number(s.blockage_width_deg, f"sensors.{name}.blockage_width_deg", 0.0, 360.0, lo_open=True)
            _check_number(s.blockage_transmission, f"sensors.{name}.blockage_transmission", 0.0, 1.0)
        _check_number(self.offset_correlation, "sensors.offset_correlation", 0.0, 0.99)
        _check(
            is_int(self.noise_draw) and 0 <= self.noise_draw < 2**31,
            "sensors.noise_draw",
            f"expected an integer in [0, 2**31), got {self.noise_draw!r}",
        )
        cam = self.camera
        for w in WEATHERS:
            for name, s in (("lidar", self.lidar), ("camera", cam)):
                _check(w in s.weather_range_factor, f"sensors.{name}.weather_range_factor.{w}", "missing")
                _check(w in s.weather_noise_factor, f"sensors.{name}.weather_noise_factor.{w}", "missing")
        for c in CAMERAS:
            _check(
                c in cam.mounts and len(cam.mounts[c]) == 2,
                f"sensors.camera.mounts.{c}",
                "expected (azimuth_deg, depression_deg)",
            )
            _check(0 < cam.mounts[c][1] <= 90, f"sensors.camera.mounts.{c}", "depression must lie in (0, 90] degrees")
        _check(
            0 < cam.hfov_deg < 180 and 0 < cam.vfov_deg < 180,
            "sensors.camera.hfov_deg",
            "fields of view must lie in (0, 180)",
        )
        _check(
            cam.range_m > 0 and 0 <= cam.p_detect_max <= 1,
            "sensors.camera.range_m",
            "range > 0, p_detect_max in [0, 1]",
        )
        _check(0 < cam.score_max < 1, "sensors.camera.score_max", "expected (0, 1)")
        _check(4 <= self.occlusion_samples <= 128, "sensors.occlusion_samples", "expected 4..128")


@dataclass
class BevConfig:
    """Per-agent bird's-eye-view grid, world-axis aligned, origin snapped to a global lattice."""

    x_range_m: float = 51.2  # grid spans [-x_range, x_range) around its centre
    y_range_m: float = 12.8
    cell_m: float = 0.8
    det_threshold: float = 0.25  # confidence a peak needs to become a box
    nms_iou: float = 0.1
    # box geometry of summed views: "precision" weights each view by the inverse variance of its
    # sensor's noise model (position, size, yaw apart); "evidence" by its evidence times the
    # sensor's geometry_weight (radar 0.25, the first version's operator)
    geometry: str = "precision"
    # the precisions "precision" weights by: what the fusion knows of each view's error.
    # "trained" (default): a deployed detector's, fixed by its training: the sensor's noise model at
    # the detection's range, averaged (variances, weighted by calibration_weather's shares among the
    # weathers whose reach covers that range) over the training split's conditions, for a healthy
    # sensor; it never reads the episode's weather or an agent's lidar condition, so a view noisier
    # than trained is over-weighted and fusing it can hurt: fixed fusion fails under asymmetric
    # sensor degradation (Bijelic et al., "Seeing Through Fog Without Seeing Fog", CVPR 2020; the
    # paper's Fig. 1), which context-aware gating addresses (Malawade et al., HydraFusion, ICCPS 2022).
    # "matched": an oracle fusion that knows today's weather and each agent's sensor condition.
    calibration: str = "trained"
    # weather shares of the detector's training data (the presets set their train split's: v2xr
    # V2X-R's clear / fog / snow thirds; the others clear); forcing scene.weather does not change it
    calibration_weather: dict = field(default_factory=lambda: {"clear": 1.0, "rain": 0.0, "fog": 0.0, "snow": 0.0})

    @property
    def width(self) -> int:  # W: cells along x
        return int(round(2 * self.x_range_m / self.cell_m))

    @property
    def height(self) -> int:  # H: cells along y
        return int(round(2 * self.y_range_m / self.cell_m))

    def validate(self) -> None:
        for k in ("x_range_m", "y_range_m", "cell_m"):  # finite first: the cell count below rounds them
            _check_number(getattr(self, k), f"bev.{k}", 0.0, MAX_DISTANCE_M, lo_open=True)
        _check(
            2 * max(self.x_range_m, self.y_range_m) / self.cell_m <= MAX_GRID_CELLS,
            "bev.cell_m",
            f"{self.cell_m!r} m cells give more than {MAX_GRID_CELLS} cells along an axis (every agent's maps)",
        )
        for k in ("x_range_m", "y_range_m"):
            n = 2 * getattr(self, k) / self.cell_m
            _check(abs(n - round(n)) < 1e-6 and n >= 4, f"bev.{k}", "2*range must be a multiple (>= 4) of cell_m")
        _check(0 < self.det_threshold < 1, "bev.det_threshold", "expected (0, 1)")
        _check(0 < self.nms_iou < 1, "bev.nms_iou", "expected (0, 1)")
        _check(
            self.geometry in GEOMETRY_WEIGHTINGS,
            "bev.geometry",
            f"expected one of {GEOMETRY_WEIGHTINGS}, got {self.geometry!r}",
        )
        _check(
            self.calibration in CALIBRATIONS,
            "bev.calibration",
            f"expected one of {CALIBRATIONS}, got {self.calibration!r}",
        )
        _check_weather_shares(self.calibration_weather, "bev.calibration_weather")


@dataclass
class CommConfig:
    """Messages and their bytes (the paper's formulas, float32 = 4 bytes)."""

    feature_channels: dict = field(default_factory=lambda: {"lidar": 64, "radar": 64, "lidar+radar": 64})
    box_dim: int = 8  # D_b: x, y, z, l, w, h, yaw, score
    budget_bytes: float | None = None  # per receiver per frame; None = unlimited
    range_m: float = 150.0  # peers farther than this are not in comm range
    fusion: str = "sum"  # "sum" accumulates evidence; "max" is F-Cooper's max-out; "module:Class": a user's
    # each peer's pre-round message also carries its own sensors' self-report (sensing/self_report.py:
    # ETSI TS 103 324's Sensor Information Container); off: the paper's observation
    sensor_info: bool = False
    # with sensor_info, the report also counts each sensor's returns in this many equal azimuth sectors
    # around the sender's heading (a blocked window shows as a sector without returns where its
    # neighbours have them: fidelity III); 0: the three numbers only (v1)
    sensor_sectors: int = 0
    # each agent also observes where its own sensors see the ground (sensing/free_space.py: seen / unknown
    # per cell and sensor; occlusion, reach, field of view and a blocked sector leave it unknown)
    free_space: bool = False
    # K peer slots per receiver, filled each frame with its K nearest agents within range_m (nearest
    # first; a slot with no such agent is empty); None: every other agent has a slot (P = A - 1)
    max_peers: int | None = None

    def validate(self) -> None:
        _check(isinstance(self.sensor_info, bool), "comm.sensor_info", f"expected a bool, got {self.sensor_info!r}")
        _check(isinstance(self.free_space, bool), "comm.free_space", f"expected a bool, got {self.free_space!r}")
        _check(
            is_int(self.sensor_sectors) and 0 <= self.sensor_sectors <= 36,
            "comm.sensor_sectors",
            f"expected an integer in [0, 36], got {self.sensor_sectors!r}",
        )
        _check(
            self.max_peers is None or (is_int(self.max_peers) and 1 <= self.max_peers <= MAX_PEER_SLOTS),
            "comm.max_peers",
            f"expected None or an int 1..{MAX_PEER_SLOTS}, got {self.max_peers!r}",
        )
        for t, d in self.feature_channels.items():
            _check(
                isinstance(t, str) and all(s in SENSOR_KINDS for s in t.split("+")),
                f"comm.feature_channels.{t}",
                f"unknown feature type: expected sensors of {SENSOR_KINDS} joined by '+'",
            )
            _check(
                is_int(d) and 1 <= d <= MAX_FEATURE_DIM,
                f"comm.feature_channels.{t}",
                f"expected an int in 1..{MAX_FEATURE_DIM}, got {d!r}",
            )
        _check(
            is_int(self.box_dim) and 1 <= self.box_dim <= MAX_FEATURE_DIM,
            "comm.box_dim",
            f"expected an int in 1..{MAX_FEATURE_DIM}, got {self.box_dim!r}",
        )
        _check(
            self.budget_bytes is None or (_is_finite(self.budget_bytes) and self.budget_bytes >= 0),
            "comm.budget_bytes",
            f"expected None or a finite number of bytes >= 0, got {self.budget_bytes!r}",
        )
        _check_number(self.range_m, "comm.range_m", 0.0, MAX_DISTANCE_M, lo_open=True)
        _check(
            self.fusion in ("sum", "max") or is_entry_point(self.fusion),
            "comm.fusion",
            f"expected 'sum', 'max' or a user's 'module:Class', got {self.fusion!r}",
        )


@dataclass
class ChannelConfig:
    """The radio medium. ``independent``: each receiver's bytes are its own (no shared limit).
    ``shared``: all senders share one channel of ``rate_mbps`` (802.11p / DSRC on 10 MHz: 6-27
    Mbps, IEEE 802.11-2016 clause 17): ``rate_mbps * 1e6 * frame_s / 8`` bytes per frame for
    everyone together; a sender broadcasts, so with ``multicast`` each (world cell, feature type)
    and each late box goes on the air once per frame, whoever asked. When the requests exceed
    the capacity the ``scheduler`` decides: ``confidence`` drops the lowest sender-confidence
    items across all senders first, ``fair`` gives each sender an equal share (what one leaves
    unused goes to the others), most confident items first within it.

    Link effects, in either mode (each off at 0, the default; see :mod:`link`):

    - ``loss``: the packet loss probability at ``loss_ref_m`` (100 m) sender-receiver distance;
      at distance d a packet is lost with ``1 - (1 - loss) ** ((d / loss_ref_m) ** loss_exponent)``:
      the outage of a Rayleigh-faded link under the simplified (log-distance) path-loss model
      (Goldsmith, *Wireless Communications*, 2005: ch. 2's path loss, ch. 6's outage probability),
      ``loss_exponent`` the path-loss exponent (default 2.1: the near slope Cheng et al., IEEE JSAC
      25(8), 2007, measure for 5.9 GHz V2V links, 3.8 beyond ~100 m; Karedal et al., IEEE TVT
      60(1), 2011, measure 1.6-1.8 on line of sight; validated in [1.5, 4]). A packet holds a
      run of up to ``cells_per_packet`` cells of one feature type along one row of the world
      lattice (late boxes: by the cell of their centre); each receiver gets a broadcast packet or
      not on its own.
    - ``latency_frames``: the messages a receiver gets were made ``latency_frames`` frames ago
      (the senders' features and O_j then; objects have moved since; V2X-ViT's time delay).
    - ``pose_noise_m`` / ``pose_noise_deg``: each sender's pose error per frame, Gaussian in x, y
      and yaw (CoAlign: 0.2 m / 0.2 deg), moves its features and boxes as the receivers place them.
    """

    mode: str = "independent"  # "independent" | "shared"
    rate_mbps: float = 6.0  # shared channel rate (802.11p's lowest robust rate)
    frame_s: float = 0.1  # frame period: 10 Hz
    multicast: bool = True
    scheduler: str = "confidence"  # "confidence" | "fair"
    loss: float = 0.0  # packet loss probability at loss_ref_m
    loss_ref_m: float = 100.0
    loss_exponent: float = 2.1  # path-loss exponent (Cheng et al.'s near slope)
    cells_per_packet: int = 4  # a 64-channel float32 cell is 256 B: 4 cells ~ one 1 kB 802.11p frame
    latency_frames: int = 0
    pose_noise_m: float = 0.0  # std of each sender's x and y error, m
    pose_noise_deg: float = 0.0  # std of its yaw error, degrees
    # fidelity III: the slowly varying part of a sender's pose error (comm/link.py). A constant bias per
    # (episode, sender), and a first-order Gauss-Markov drift (stationary std, correlation time tau):
    # GNSS / V2X localisation error is a slowly varying process with correlation times of tens to
    # hundreds of seconds (Brown & Hwang, Introduction to Random Signals and Applied Kalman Filtering,
    # 4th ed., 2012, ch. 9's Gauss-Markov GPS error models), so a sender's map is offset consistently;
    # its size is the localisation error CoAlign (Lu et al., ICRA 2023) and V2X-ViT (Xu et al., ECCV
    # 2022) evaluate, 0.2 m / 0.2 deg (studied over [0, 0.6]). 0: off (v1); pose_noise_* is the jitter on top
    pose_bias_m: float = 0.0  # std of each sender's constant x and y offset, m
    pose_bias_deg: float = 0.0  # std of its constant yaw offset, degrees
    pose_drift_m: float = 0.0  # stationary std of the Gauss-Markov x and y drift, m
    pose_drift_deg: float = 0.0  # stationary std of its yaw drift, degrees
    pose_drift_tau_s: float = 60.0  # its correlation time, s ([10, 300])

    @property
    def pose_error_on(self) -> bool:
        """Any part of the senders' pose error on (jitter, bias or drift)."""
        parts = (self.pose_noise_m, self.pose_noise_deg, self.pose_bias_m, self.pose_bias_deg)
        return any(x > 0 for x in parts + (self.pose_drift_m, self.pose_drift_deg))

    @property
    def impaired(self) -> bool:
        """Any link effect on (loss, latency or pose error)."""
        return self.loss > 0 or self.latency_frames > 0 or self.pose_error_on

    @property
    def capacity_bytes(self) -> float:
        """Air bytes per frame for all senders together (shared mode)."""
        return self.rate_mbps * 1e6 * self.frame_s / 8

    def validate(self) -> None:
        _check(
            self.mode in ("independent", "shared"),
            "channel.mode",
            f"expected 'independent' or 'shared', got {self.mode!r}",
        )
        _check_number(self.rate_mbps, "channel.rate_mbps", 0.0, 10_000.0, lo_open=True)
        _check_number(self.frame_s, "channel.frame_s", 0.0, 10.0, lo_open=True)
        _check(isinstance(self.multicast, bool), "channel.multicast", f"expected a bool, got {self.multicast!r}")
        _check(
            self.scheduler in ("confidence", "fair"),
            "channel.scheduler",
            f"expected 'confidence' or 'fair', got {self.scheduler!r}",
        )
        _check_number(self.loss, "channel.loss", 0.0, 1.0)
        _check(self.loss < 1.0, "channel.loss", f"expected a probability below 1, got {self.loss!r}")
        _check_number(self.loss_ref_m, "channel.loss_ref_m", 0.0, 10_000.0, lo_open=True)
        _check_number(self.loss_exponent, "channel.loss_exponent", 1.5, 4.0)
        _check(
            is_int(self.cells_per_packet) and 1 <= self.cells_per_packet <= 4096,
            "channel.cells_per_packet",
            f"expected an integer in [1, 4096], got {self.cells_per_packet!r}",
        )
        _check(
            is_int(self.latency_frames) and 0 <= self.latency_frames <= 100,
            "channel.latency_frames",
            f"expected an integer in [0, 100], got {self.latency_frames!r}",
        )
        _check_number(self.pose_noise_m, "channel.pose_noise_m", 0.0, 100.0)
        _check_number(self.pose_noise_deg, "channel.pose_noise_deg", 0.0, 180.0)
        for key in ("pose_bias_m", "pose_drift_m"):
            _check_number(getattr(self, key), f"channel.{key}", 0.0, 100.0)
        for key in ("pose_bias_deg", "pose_drift_deg"):
            _check_number(getattr(self, key), f"channel.{key}", 0.0, 180.0)
        _check_number(self.pose_drift_tau_s, "channel.pose_drift_tau_s", 0.0, 1e6, lo_open=True)


@dataclass
class FusionConfig:
    """How a receiver treats a message's age (``channel.latency_frames``; see :mod:`comm.link`).

    Every message carries its capture frame; a receiver places it with its sender's pose (and
    pose error) of that frame, whatever these settings.

    - ``compensation``: ``"velocity"`` (default) moves a message's late boxes and the geometry
      of its feature entries by velocity x age, the velocities estimated by the sender from its
      own last two frames (greedy closest-centre association of its detections, as CenterPoint's
      tracker, Yin et al. CVPR 2021; not from ground truth): the time-compensated late fusion
      (TCLF) of DAIR-V2X (Yu et al., CVPR 2022) for boxes, a constant-velocity flow in the spirit
      of CoBEVFlow (Wei et al., NeurIPS 2023) for features. ``"none"`` fuses stale evidence where
      it was captured (V2X-ViT's uncompensated time delay). At zero age both are the exact path.
    - ``age_weight``: tau (seconds); a message aged a seconds weighs ``1 / (1 + (a / tau) ** 2)``
      in the receiver's fusion: its feature entries' evidence and geometry weights, and its late
      boxes' evidence (score s -> 1 - (1 - s) ** w). Rationale: inverse-variance weighting under a
      constant-velocity prediction, whose position variance grows from sigma_p ** 2 by
      (sigma_v a) ** 2, so the weight relative to a fresh view is 1 / (1 + (a sigma_v / sigma_p) ** 2)
      with tau = sigma_p / sigma_v. A velocity from two frames dt apart has sigma_v = sqrt(2)
      sigma_p / dt, hence tau = dt / sqrt(2) (~0.071 s at 10 Hz) with ``"velocity"``; without
      compensation sigma_v is the object's speed (tau ~ 0.01 s on a highway). 0 (default): off,
      every message weighs 1 (V2X-ViT learns this weighting instead: its delay-aware encoding).
    """

    compensation: str = "velocity"  # "velocity" | "none"
    age_weight: float = 0.0  # tau, s; 0: off

    def validate(self) -> None:
        _check(
            self.compensation in ("velocity", "none"),
            "fusion.compensation",
            f"expected 'velocity' or 'none', got {self.compensation!r}",
        )
        _check_number(self.age_weight, "fusion.age_weight", 0.0, 100.0)


@dataclass
class RewardConfig:
    """reward_i = ap_i [- ap_local_i] - gamma * bytes_i / byte_scale."""

    gamma: float = 0.1
    byte_scale: float = 1e6
    iou: float = 0.5  # IoU threshold of the reward's per-frame AP
    baseline: str = "none"  # "none" | "local": subtract the agent's own-sensor AP
    peer_credit: bool = False  # info gains peer_gain / peer_bytes (P,): leave-one-out AP gain per peer
    option_credit: bool = False  # info gains option_gain / option_bytes (P, O): every option's counterfactual
    option_threshold: float = 0.3  # lambda of the adaptive-mask cells of the options' counterfactuals
    option_set: str = "types"  # the options judged (decision/options.py): "types" (T + 1) | "modes" (2 T + 2) | "span"
    team: bool = False  # cooperative: every agent gets the scene's mean AP minus gamma * its total (air) bytes
    # what the AP term (and the peer and option credit) scores a frame by: "frame", its per-frame AP (v1);
    # "dataset", its first-order contribution to the dataset-level AP of the train split's reference pool
    # (reward/dataset_value.py, envs/dataset_pool.py): the AP the tables score, in per-frame units
    ap_value: str = "frame"
    # a user's reward terms, name -> "module:function" of per-agent quantities (reward/terms.py): each adds
    # reward_<name> to the reward and the info, after the built-in terms
    terms: dict = field(default_factory=dict)

    def validate(self) -> None:
        _check(_is_finite(self.gamma) and self.gamma >= 0, "reward.gamma", f"expected finite >= 0, got {self.gamma!r}")
        for name, entry in self.terms.items():
            _check(
                isinstance(name, str) and name.isidentifier() and name not in ("ap", "baseline", "bytes"),
                "reward.terms",
                f"a term's name must be an identifier other than ap, baseline, bytes; got {name!r}",
            )
            _check(isinstance(entry, str), f"reward.terms.{name}", f"expected 'module:function', got {entry!r}")
        _check(
            self.ap_value in ("frame", "dataset"),
            "reward.ap_value",
            f"expected 'frame' or 'dataset', got {self.ap_value!r}",
        )
        _check(
            _is_finite(self.byte_scale) and self.byte_scale > 0,
            "reward.byte_scale",
            f"expected finite > 0, got {self.byte_scale!r}",
        )
        per_byte = self.gamma / self.byte_scale  # the reward's price of one byte
        # the torchrl env's rewards are float32 (max 3.4e38): a frame's price must stay far inside it,
        # team rewards (x agents) included
        _check(
            bool(np.isfinite(per_byte)) and per_byte * MAX_FRAME_BYTES < MAX_REWARD,
            "reward.gamma",
            f"gamma / byte_scale = {self.gamma!r} / {self.byte_scale!r} prices a frame's bytes beyond a float32 "
            f"reward (up to {MAX_FRAME_BYTES:.0e} bytes a frame); expected gamma / byte_scale < "
            f"{MAX_REWARD / MAX_FRAME_BYTES:.0e}",
        )
        _check(_is_finite(self.iou) and 0 < self.iou < 1, "reward.iou", f"expected (0, 1), got {self.iou!r}")
        _check(
            self.baseline in ("none", "local"), "reward.baseline", f"expected 'none' or 'local', got {self.baseline!r}"
        )
        _check(isinstance(self.peer_credit, bool), "reward.peer_credit", f"expected a bool, got {self.peer_credit!r}")
        _check(
            self.option_set in ("types", "modes", "span"),
            "reward.option_set",
            f"expected 'types', 'modes' or 'span', got {self.option_set!r}",
        )
        _check(
            isinstance(self.option_credit, bool), "reward.option_credit", f"expected a bool, got {self.option_credit!r}"
        )
        _check_number(self.option_threshold, "reward.option_threshold", 0.0, 1.0)
        _check(isinstance(self.team, bool), "reward.team", f"expected a bool, got {self.team!r}")


@dataclass
class EpisodeConfig:
    max_cycles: int = 50  # steps per episode (truncation)

    def validate(self) -> None:
        _check(
            is_int(self.max_cycles) and 1 <= self.max_cycles <= 10_000,
            "episode.max_cycles",
            "expected 1..10000",
        )


@dataclass
class Config:
    scenario: str
    feature_types: tuple  # T feature types, fixed order
    type_sensors: dict  # feature type -> sensors it is built from
    gate_top_k: int
    metric: str = (
        "iou"  # "iou": rotated-BEV-IoU AP (0.3 / 0.5 / 0.7); "distance": centre-distance mAP (0.5 / 1 / 2 / 4 m)
    )
    version: int = 1  # the world's version (WORLD_VERSIONS): the -vN Gymnasium ids and hydracollab_vN
    scene: SceneConfig = field(default_factory=SceneConfig)
    agents: AgentsConfig = field(default_factory=AgentsConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    bev: BevConfig = field(default_factory=BevConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    SECTIONS = ("scene", "agents", "sensors", "bev", "comm", "channel", "fusion", "reward", "episode")

    def validate(self) -> "Config":
        _check(
            is_int(self.version) and self.version in WORLD_VERSIONS,
            "version",
            f"expected one of {sorted(WORLD_VERSIONS)}, got {self.version!r}",
        )
        for name in self.SECTIONS:
            getattr(self, name).validate()
        for t in self.feature_types:
            _check(t in self.type_sensors, f"type_sensors.{t}", "feature type has no sensor list")
            _check(t in self.comm.feature_channels, f"comm.feature_channels.{t}", "missing channel width")
        _check(1 <= self.gate_top_k <= len(self.feature_types), "gate_top_k", "expected 1..T")
        _check(
            self.channel.mode == "independent" or not self.reward.peer_credit,
            "channel.mode",
            "the peer credit counterfactuals need channel.mode = 'independent' (a shared channel couples "
            "every receiver's deliveries; the option credit counts each option's multicast air bytes)",
        )
        _check(
            self.channel.loss == 0 or not (self.reward.peer_credit or self.reward.option_credit),
            "channel.loss",
            "the peer and option credit counterfactuals need channel.loss = 0 (they do not draw packet losses)",
        )
        _check(self.metric in METRICS, "metric", f"expected one of {METRICS}, got {self.metric!r}")
        for t in self.feature_types:
            for s in self.type_sensors[t]:
                _check(s in SENSOR_KINDS, f"type_sensors.{t}", f"unknown sensor {s!r}, expected {SENSOR_KINDS}")
        carried = {s for n in self.agents.names for s in self.agents.suite(n)}
        _check(
            any(set(self.type_sensors[t]) <= carried for t in self.feature_types),
            "agents.suites",
            f"no agent carries the sensors of any feature type {self.feature_types}",
        )
        _check(
            is_int(self.scene.vehicles_count) and self.scene.vehicles_count + 1 >= self.agents.n_cav,
            "scene.vehicles_count",
            f"{self.scene.vehicles_count!r} traffic vehicles (plus highway-env's own) cannot carry "
            f"agents.n_cav = {self.agents.n_cav} connected vehicles: expected at least {self.agents.n_cav - 1}",
        )
        self._check_sizes()
        return self

    def _check_sizes(self) -> None:
        """A scene's observation within MAX_OBSERVATION_BYTES, and the most bytes a receiver could get in a
        frame (every peer's every type in every cell, and a box a cell) within MAX_FRAME_BYTES."""
        n_a = len(self.agents.names)
        p = n_a - 1 if self.comm.max_peers is None else int(self.comm.max_peers)
        cells = self.bev.height * self.bev.width
        obs = n_a * p * len(self.feature_types) * cells * 4
        _check(
            obs <= MAX_OBSERVATION_BYTES,
            "agents",
            f"{n_a} agents with {p} peer slots each observe {obs / 2**20:.0f} MB of peer maps a frame (A x P x T x H "
            f"x W float32), more than {MAX_OBSERVATION_BYTES / 2**20:.0f} MB: set comm.max_peers (K nearest "
            "peers) or fewer agents",
        )
        dims_ = sum(self.comm.feature_channels[t] for t in self.feature_types) + self.comm.box_dim
        most = p * cells * dims_ * 4
        _check(
            most <= MAX_FRAME_BYTES,
            "comm.feature_channels / comm.box_dim",
            f"a receiver could get {most:.3g} bytes a frame, more than {MAX_FRAME_BYTES:.0e} (the reward's range)",
        )

    @property
    def headline_metric(self) -> str:
        """The metric tables and plots lead with: "ap@0.7" (IoU) or "map" (distance)."""
        return HEADLINE_METRICS[self.metric]

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def scene_key(self) -> str:
        """Hash of everything that determines the traffic frames of a bank."""
        keep = {k: v for k, v in dataclasses.asdict(self.scene).items() if k not in SENSING_ONLY_SCENE_FIELDS}
        keep["agents"] = {
            k: v
            for k, v in dataclasses.asdict(self.agents).items()
            if k in ("n_cav", "n_rsu", "n_uav", "rsu_offset_m", "uav_spacing_m")
        }
        keep["max_cycles"] = self.episode.max_cycles
        return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


#: Each world version's overrides, laid over a preset before the caller's (``make_config(..., version=N)``).
#: v1: 0.2.0's world, every sensor error drawn fresh each frame. v2 (fidelity III): the errors that
#: persist at their sourced values (the comments at each knob give the source and the studied range):
#: senders' pose drift (Gauss-Markov, 0.2 m / 0.2 deg, tau 60 s), AR(1) detection offsets (rho 0.9),
#: blocked lidar windows and radomes (prevalence 0.1, 90 degrees), and the peers' sensor reports with
#: their return counts in 8 azimuth sectors, where a blocked sector shows, and each agent's own free-space map;
#: the reward and its credit score each frame by its value to the dataset AP (reward.ap_value = "dataset").
WORLD_VERSIONS: dict = {
    1: {},
    2: {
        "channel": {"pose_drift_m": 0.2, "pose_drift_deg": 0.2, "pose_drift_tau_s": 60.0},
        "sensors": {"offset_correlation": 0.9, "lidar": {"blockage_prob": 0.1}, "radar": {"blockage_prob": 0.1}},
        "comm": {"sensor_info": True, "sensor_sectors": 8, "free_space": True},
        "reward": {"ap_value": "dataset"},
    },
}
#: what each world version changed (the spec page's version history)
WORLD_VERSION_NOTES: dict = {
    1: "0.2.0's world (fidelity II: the paper's masks, a deployed detector's fusion); every sensor error is "
    "drawn fresh each frame.",
    2: "fidelity III: errors that persist and show. A sender's pose drifts (Gauss-Markov), a detection's "
    "centre offset correlates from frame to frame (AR(1)), a lidar window or radome may be blocked over a "
    "sector for the episode, and each peer's pre-round report carries its sensors' return counts in 8 azimuth "
    "sectors; each agent observes where its own sensors see the ground (`free_space`). The reward, the option and "
    "peer credit and `type_oracle` score a frame by its value to the dataset AP (`reward.ap_value`); `type_oracle` "
    "scores its candidates through the frame's link.",
}


def as_overrides(value: Any) -> Any:
    """A config section as nested overrides (its dataclass fields, recursively); any other value as is."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: as_overrides(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return value


def apply_overrides(obj: Any, overrides: dict, path: str) -> None:
    """Lay nested `overrides` onto the config section `obj` in place, each value checked against its
    key's type (`path`: the section's dotted name in errors); a dict-valued key merges."""
    names = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in overrides.items():
        where = f"{path}.{key}" if path else key
        if key not in names:
            raise ConfigError(f"config {where}: unknown key, expected one of {sorted(names)}")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"config {where}: expected a dict of overrides, got {type(value).__name__}")
            apply_overrides(current, value, where)
        elif isinstance(current, dict) and key not in ("per_agent_suites",) and isinstance(value, dict):
            merged = dict(current)
            merged.update(value)
            setattr(obj, key, merged)
        elif isinstance(current, dict) and not isinstance(value, dict):
            raise ConfigError(f"config {where}: expected a dict, got {value!r}")
        elif isinstance(current, (tuple, list)) and not isinstance(value, (tuple, list)):
            raise ConfigError(f"config {where}: expected a list, got {value!r}")
        elif value is None and current is not None and "None" not in str(names[key].type):
            raise ConfigError(f"config {where}: expected {type(current).__name__}, got null (the key is not optional)")
        else:
            if isinstance(value, (np.integer, np.floating, np.bool_)):
                value = value.item()  # a numpy scalar counts as the Python number it holds
            if isinstance(current, bool) != isinstance(value, bool) and current is not None:
                raise ConfigError(f"config {where}: expected {type(current).__name__}, got {value!r}")
            if isinstance(current, (int, float)) and not isinstance(current, bool) and value is not None:
                if not isinstance(value, (int, float)):
                    raise ConfigError(f"config {where}: expected a number, got {value!r}")
                if isinstance(current, int) and isinstance(value, float):
                    if not value.is_integer():
                        raise ConfigError(f"config {where}: expected an integer, got {value!r}")
                    value = int(value)
            if isinstance(current, tuple) and isinstance(value, list):
                value = tuple(value)
            setattr(obj, key, value)


def override_keys(overrides: dict, path: str = "") -> list:
    """The dotted keys of nested overrides."""
    out = []
    for k, v in overrides.items():
        where = f"{path}.{k}" if path else str(k)
        out += override_keys(v, where) if isinstance(v, dict) and v else [where]
    return out
