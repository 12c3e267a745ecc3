"""Traffic scenes: live highway-env traffic and replayed scene banks.

A scene yields :class:`Frame` objects: ground-truth boxes of every vehicle and the
poses of the connected agents, world frame (highway: x along the road; metres; yaw
in radians, counter-clockwise from +x). Communication never changes traffic, so an
episode is fully described by its frames and a bank of frames replays exactly.

Roads (``scene.road``) are objects (``scenarios/roads.py``: ``highway``, ``intersection``, or a
user's): each gives the traffic the scene steps, where the agents stand, and the static geometry
sensors and rendering share (``roads.road_layout``).

Live mode steps highway-env's road directly (``road.act(); road.step(dt)``): all
vehicles, connected ones included, drive under highway-env's IDM/MOBIL models,
no vehicle spawns or leaves during an episode, and highway-env's observation is
never computed.
"""

from __future__ import annotations

import json
import os
import re
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..config import Config
from ..scenarios.code_key import with_user_code
from ..scenarios.roads import road_of

BANK_FORMAT_VERSION = 2


@dataclass(frozen=True)
class Frame:
    """One frame of one episode."""

    index: int  # frame number within the episode, 0-based
    episode_seed: int  # scene seed; with `index` it seeds the sensor noise
    boxes: np.ndarray  # (N, 5) float64 GT boxes [x, y, length, width, yaw], m / rad
    heights: np.ndarray  # (N,) float64 vehicle heights, m
    is_truck: np.ndarray  # (N,) bool large vehicle (radar multipath source)
    agent_pose: np.ndarray  # (A, 3) float64 [x, y, yaw] of each agent
    agent_vehicle: np.ndarray  # (A,) int index of the agent's own box in `boxes`, -1 if none (RSU)


@dataclass
class Episode:
    """All frames of one episode as arrays (what a bank stores)."""

    seed: int
    boxes: np.ndarray  # (F, N, 5)
    heights: np.ndarray  # (N,)
    is_truck: np.ndarray  # (N,)
    agent_pose: np.ndarray  # (F, A, 3)
    agent_vehicle: np.ndarray  # (A,)

    def frame(self, k: int) -> Frame:
        return Frame(k, self.seed, self.boxes[k], self.heights, self.is_truck, self.agent_pose[k], self.agent_vehicle)

    @property
    def n_frames(self) -> int:
        return self.boxes.shape[0]


class LiveScene:
    """highway-env traffic, stepped one road step per frame."""

    def __init__(self, config: Config):
        self.config = config
        self.road_kind = road_of(config.scene.road)
        sc = config.scene
        hz = int(round(1.0 / sc.frame_dt_s))
        common = {
            "controlled_vehicles": 1,
            "simulation_frequency": hz,
            "policy_frequency": hz,
            "duration": 10_000,
            "offscreen_rendering": True,
        }
        self._env = self.road_kind.traffic(config, common)
        self.road = None
        self._vehicles: list = []
        self._cav_idx = np.zeros(0, dtype=int)
        self._rsu_pose = np.zeros((0, 3))
        self._uav_start = np.zeros((0, 3))
        self._uav_velocity = np.zeros(2)
        self.seed = 0
        self.index = 0

    def reset(self, seed: int) -> Frame:
        """Build the traffic of scene `seed`: trucks, connected vehicles, roadside units, drones."""
        from highway_env.vehicle.behavior import IDMVehicle

        sc, ag = self.config.scene, self.config.agents
        with self.road_kind.constants():
            self._env.reset(seed=int(seed))
        road = self._env.road
        ego = self._env.controlled_vehicles[0]
        # The controlled vehicle becomes ordinary IDM/MOBIL traffic: nobody drives it.
        idm = IDMVehicle.create_from(ego)
        ego_idx = road.vehicles.index(ego)
        road.vehicles[ego_idx] = idm
        self.road = road
        self._vehicles = list(road.vehicles)
        rng = np.random.default_rng([int(seed), 7])
        xy = np.array([v.position for v in self._vehicles], dtype=np.float64).reshape(-1, 2)
        centre = float(np.median(xy[:, 0]))
        self._cav_idx = self.road_kind.connected(xy, ego_idx, centre, ag.n_cav)
        others = np.setdiff1d(np.arange(len(self._vehicles)), self._cav_idx)
        n_truck = int(round(sc.truck_fraction * len(others)))
        trucks = rng.choice(others, size=n_truck, replace=False) if n_truck else np.zeros(0, int)
        self._truck = np.zeros(len(self._vehicles), dtype=bool)
        self._truck[trucks] = True
        for k in trucks:  # instance attributes: highway-env's IDM and collisions use them
            self._vehicles[k].LENGTH = sc.truck_length_m
            self._vehicles[k].WIDTH = sc.truck_width_m
        h = self.config.sensors
        self._heights = np.where(self._truck, h.truck_height_m, h.car_height_m).astype(np.float64)
        self._rsu_pose = self.road_kind.rsu_poses(self.config, centre)
        d = ag.uav_spacing_m
        cx, cy, speed = self.road_kind.formation(self.config, centre, np.array([v.speed for v in self._vehicles]))
        cross = np.array([[0.0, 0.0], [d, 0.0], [-d, 0.0], [0.0, d], [0.0, -d]])[: ag.n_uav]
        self._uav_start = np.concatenate([cross + [cx, cy], np.zeros((ag.n_uav, 1))], axis=1)
        self._uav_velocity = np.array([speed, 0.0])
        self.seed = int(seed)
        self.index = 0
        return self.frame()

    def advance(self) -> Frame:
        dt = self.config.scene.frame_dt_s
        with self.road_kind.constants():
            self.road.act()
            self.road.step(dt)
        self.index += 1
        return self.frame()

    def frame(self) -> Frame:
        vs = self._vehicles
        boxes = np.empty((len(vs), 5), dtype=np.float64)
        for k, v in enumerate(vs):
            boxes[k, 0] = v.position[0]
            boxes[k, 1] = v.position[1]
            boxes[k, 2] = v.LENGTH
            boxes[k, 3] = v.WIDTH
            boxes[k, 4] = v.heading
        uav = self._uav_start.copy()
        uav[:, :2] += self._uav_velocity * (self.index * self.config.scene.frame_dt_s)
        pose = np.concatenate([boxes[self._cav_idx][:, [0, 1, 4]], self._rsu_pose, uav], axis=0)
        agent_vehicle = np.concatenate([self._cav_idx, -np.ones(len(self._rsu_pose) + len(uav), dtype=int)])
        return Frame(self.index, self.seed, boxes, self._heights, self._truck, pose, agent_vehicle)


def simulate_episode(scene: LiveScene, seed: int, n_frames: int) -> Episode:
    frames = [scene.reset(seed)]
    for _ in range(n_frames - 1):
        frames.append(scene.advance())
    return Episode(
        seed=int(seed),
        boxes=np.stack([f.boxes for f in frames]),
        heights=frames[0].heights.copy(),
        is_truck=frames[0].is_truck.copy(),
        agent_pose=np.stack([f.agent_pose for f in frames]),
        agent_vehicle=frames[0].agent_vehicle.copy(),
    )


def bank_key(config: Config) -> str:
    """The key of a bank's traffic: ``config.scene_key()``, with the user's scenario and road code
    (``scenarios.code_key``) when they are not built in."""
    return with_user_code(config.scene_key(), config)


def cache_dir(config: Config) -> Path:
    if config.scene.cache_dir:
        return Path(config.scene.cache_dir)
    env = os.environ.get("HYDRACOLLAB_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "hydracollab"


class BankError(RuntimeError):
    """A scene bank file is truncated, stale or made with another configuration."""


class CacheError(RuntimeError):
    """The scene-bank cache cannot be used at all: a file where a folder must be, or a folder in a bank's place."""


_IN_MEMORY: dict = {}  # bank path -> SceneBank built but not writable to the cache (this process only)


def check_cache_path(path: Path) -> None:
    """A CacheError naming the setting to change if `path` (a bank file) can never be one: a folder in
    its place, or a regular file where its cache folder or one of its parents must be."""
    hint = "set HYDRACOLLAB_CACHE (or scene.cache_dir) to a folder"
    if path.is_dir():
        raise CacheError(f"scene bank {path} is a folder, not a bank file: remove it, or {hint} elsewhere")
    for folder in (path.parent, *path.parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise CacheError(f"scene cache {path.parent}: {folder} is a file, not a folder; {hint}")
            return


def check_bank_arrays(arrays: dict, n_episodes: int, n_frames: int, n_agents: int, path) -> None:
    """The arrays of a bank file are those of `n_episodes` x `n_frames` x `n_agents`, with consistent
    vehicle counts and indices; else a BankError saying what is wrong (the bank is then rebuilt)."""
    shapes = {
        "seeds": (n_episodes,),
        "n_vehicles": (n_episodes,),
        "agent_vehicle": (n_episodes, n_agents),
        "agent_pose": (n_episodes, n_frames, n_agents, 3),
    }
    for k, shape in shapes.items():
        if arrays[k].shape != shape:
            raise BankError(f"scene bank {path}: {k} has shape {arrays[k].shape}, expected {shape}")
    boxes = arrays["boxes"]
    if boxes.ndim != 4 or boxes.shape[:2] != (n_episodes, n_frames) or boxes.shape[3] != 5:
        raise BankError(f"scene bank {path}: boxes has shape {boxes.shape}, expected ({n_episodes}, {n_frames}, N, 5)")
    n_max = boxes.shape[2]
    for k in ("heights", "is_truck"):
        if arrays[k].shape != (n_episodes, n_max):
            raise BankError(f"scene bank {path}: {k} has shape {arrays[k].shape}, expected {(n_episodes, n_max)}")
    for k in ("seeds", "n_vehicles", "agent_vehicle"):
        if arrays[k].dtype.kind not in "iu":
            raise BankError(f"scene bank {path}: {k} has dtype {arrays[k].dtype}, expected integers")
    n_veh = arrays["n_vehicles"]
    if (n_veh < 0).any() or (n_veh > n_max).any():
        raise BankError(f"scene bank {path}: n_vehicles outside 0..{n_max}: {n_veh.tolist()}")
    av = arrays["agent_vehicle"]
    if ((av < -1) | (av >= n_veh[:, None])).any():
        raise BankError(f"scene bank {path}: agent_vehicle indices outside -1..n_vehicles-1")
    for k in ("boxes", "heights", "agent_pose"):
        if arrays[k].dtype.kind != "f" or not np.isfinite(arrays[k]).all():
            raise BankError(f"scene bank {path}: {k} is not all finite floats")


class SceneBank:
    """Episodes of one split, simulated once and replayed (``.npz``, no pickles)."""

    def __init__(self, episodes: list[Episode], meta: dict):
        self.episodes = episodes
        self.meta = meta

    def __len__(self) -> int:
        return len(self.episodes)

    @staticmethod
    def path_for(config: Config, split: str) -> Path:
        n = config.scene.bank_episodes[split]
        name = re.sub(r"[^A-Za-z0-9_.-]", "-", config.scenario)  # a user's "module:Class" too
        return cache_dir(config) / f"{name}_{split}_{bank_key(config)}_e{n}.npz"

    @staticmethod
    def expected_meta(config: Config, split: str) -> dict:
        return {
            "format_version": BANK_FORMAT_VERSION,
            "scenario": config.scenario,
            "split": split,
            "scene_key": bank_key(config),
            "n_episodes": int(config.scene.bank_episodes[split]),
            "n_frames": config.episode.max_cycles + 1,
            "seed_start": config.scene.split_seed_start(split),
        }

    @classmethod
    def generate(cls, config: Config, split: str, progress: bool = True) -> "SceneBank":
        from ..progress import progress_bar

        meta = cls.expected_meta(config, split)
        scene = LiveScene(config)
        seeds = [meta["seed_start"] + k for k in range(meta["n_episodes"])]
        it = progress_bar(seeds, desc=f"scene bank {config.scenario}/{split}", progress=progress, leave=False)
        episodes = [simulate_episode(scene, s, meta["n_frames"]) for s in it]
        return cls(episodes, meta)

    def save(self, path: Path, config: Config) -> None:
        n_max = max(e.boxes.shape[1] for e in self.episodes)
        e_n = len(self.episodes)
        f_n = self.episodes[0].n_frames
        a_n = self.episodes[0].agent_pose.shape[1]
        boxes = np.zeros((e_n, f_n, n_max, 5))
        heights = np.zeros((e_n, n_max))
        truck = np.zeros((e_n, n_max), dtype=bool)
        n_veh = np.zeros(e_n, dtype=np.int64)
        pose = np.zeros((e_n, f_n, a_n, 3))
        agent_vehicle = np.zeros((e_n, a_n), dtype=np.int64)
        for k, e in enumerate(self.episodes):
            n = e.boxes.shape[1]
            boxes[k, :, :n] = e.boxes
            heights[k, :n] = e.heights
            truck[k, :n] = e.is_truck
            n_veh[k] = n
            pose[k] = e.agent_pose
            agent_vehicle[k] = e.agent_vehicle
        with atomic_write(path, suffix=".npz") as tmp:
            np.savez_compressed(
                tmp,
                meta=np.array(json.dumps(self.meta, sort_keys=True)),
                config=np.array(json.dumps(config.to_dict(), sort_keys=True)),
                seeds=np.array([e.seed for e in self.episodes], dtype=np.int64),
                boxes=boxes,
                heights=heights,
                is_truck=truck,
                n_vehicles=n_veh,
                agent_pose=pose,
                agent_vehicle=agent_vehicle,
            )

    @classmethod
    def load(cls, path: Path, config: Config, split: str) -> "SceneBank":
        """Load and check a bank; raises :class:`BankError` saying what is wrong."""
        want = cls.expected_meta(config, split)
        if not Path(path).is_file():  # a FIFO or a device would block np.load
            raise BankError(f"scene bank {path} is not a regular file")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {
                    k: z[k]
                    for k in ("seeds", "boxes", "heights", "is_truck", "n_vehicles", "agent_pose", "agent_vehicle")
                }
        except (
            OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError, zlib.error, RecursionError
        ) as exc:  # fmt: skip
            raise BankError(f"scene bank {path} is truncated or unreadable ({exc.__class__.__name__}: {exc})") from exc
        if not isinstance(meta, dict):
            raise BankError(f"scene bank {path}: its meta is a {type(meta).__name__}, expected a JSON object")
        if meta != want:
            diff = {k: (meta.get(k), v) for k, v in want.items() if meta.get(k) != v}
            raise BankError(f"scene bank {path} does not match this configuration: (found, expected) {diff}")
        check_bank_arrays(arrays, want["n_episodes"], want["n_frames"], len(config.agents.names), path)
        e_n = want["n_episodes"]
        episodes = []
        for k in range(e_n):
            n = int(arrays["n_vehicles"][k])
            episodes.append(
                Episode(
                    seed=int(arrays["seeds"][k]),
                    boxes=np.ascontiguousarray(arrays["boxes"][k, :, :n]),
                    heights=arrays["heights"][k, :n].copy(),
                    is_truck=arrays["is_truck"][k, :n].copy(),
                    agent_pose=arrays["agent_pose"][k].copy(),
                    agent_vehicle=arrays["agent_vehicle"][k].copy(),
                )
            )
        return cls(episodes, meta)

    @classmethod
    def get(cls, config: Config, split: str, progress: bool = True) -> "SceneBank":
        """Load the split's bank from the cache, (re)building it when absent or unusable; a cache that
        refuses the write keeps the built bank in memory for this process, with one warning."""
        path = cls.path_for(config, split)
        check_cache_path(path)
        if path in _IN_MEMORY:
            return _IN_MEMORY[path]
        if path.exists():
            try:
                return cls.load(path, config, split)
            except BankError as exc:
                warnings.warn(f"{exc}; rebuilding it", stacklevel=2)
        bank = cls.generate(config, split, progress=progress)
        try:
            bank.save(path, config)
        except OSError as exc:
            warnings.warn(
                f"scene cache {path.parent} refused the {split} bank ({exc.__class__.__name__}: {exc}); keeping it "
                "in memory for this process (set HYDRACOLLAB_CACHE or scene.cache_dir to a writable folder)",
                stacklevel=2,
            )
            _IN_MEMORY[path] = bank
        return bank
