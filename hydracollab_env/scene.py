"""Traffic scenes: live highway-env traffic and replayed scene banks.

A scene yields :class:`Frame` objects: ground-truth boxes of every vehicle and the
poses of the connected agents, world frame (x along the road, metres; yaw in
radians, counter-clockwise from +x). Communication never changes traffic, so an
episode is fully described by its frames and a bank of frames replays exactly.

Live mode steps highway-env's road directly (``road.act(); road.step(dt)``): all
vehicles, connected ones included, drive under highway-env's IDM/MOBIL models and
highway-env's observation is never computed.
"""

from __future__ import annotations

import json
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config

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
        import gymnasium as gym
        import highway_env  # noqa: F401  (registers the envs)

        self.config = config
        sc = config.scene
        self._env = gym.make(
            "highway-v0",
            config={
                "lanes_count": sc.lanes_count,
                "vehicles_count": sc.vehicles_count,
                "vehicles_density": sc.vehicles_density,
                "controlled_vehicles": 1,
                "simulation_frequency": int(round(1.0 / sc.frame_dt_s)),
                "policy_frequency": int(round(1.0 / sc.frame_dt_s)),
                "duration": 10_000,
                "observation": {"type": "TimeToCollision", "horizon": 1},
                "offscreen_rendering": True,
            },
        ).unwrapped
        self.road = None
        self._vehicles: list = []
        self._cav_idx = np.zeros(0, dtype=int)
        self._rsu_pose = np.zeros((0, 3))
        self.seed = 0
        self.index = 0

    def reset(self, seed: int) -> Frame:
        """Build the traffic of scene `seed`: trucks, connected vehicles, roadside units."""
        from highway_env.vehicle.behavior import IDMVehicle

        sc, ag = self.config.scene, self.config.agents
        self._env.reset(seed=int(seed))
        road = self._env.road
        ego = self._env.controlled_vehicles[0]
        # The controlled vehicle becomes ordinary IDM/MOBIL traffic: nobody drives it.
        idm = IDMVehicle.create_from(ego)
        road.vehicles[road.vehicles.index(ego)] = idm
        self.road = road
        self._vehicles = list(road.vehicles)
        rng = np.random.default_rng([int(seed), 7])
        xs = np.array([v.position[0] for v in self._vehicles])
        centre = float(np.median(xs))
        order = np.argsort(np.abs(xs - centre), kind="stable")
        self._cav_idx = np.sort(order[: ag.n_cav])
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
        dx, dy = ag.rsu_offset_m
        self._rsu_pose = np.array([[centre + dx + 80.0 * k, dy, 0.0] for k in range(ag.n_rsu)], dtype=np.float64)
        self.seed = int(seed)
        self.index = 0
        return self.frame()

    def advance(self) -> Frame:
        dt = self.config.scene.frame_dt_s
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
        pose = np.concatenate([boxes[self._cav_idx][:, [0, 1, 4]], self._rsu_pose], axis=0)
        agent_vehicle = np.concatenate([self._cav_idx, -np.ones(len(self._rsu_pose), dtype=int)])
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


def cache_dir(config: Config) -> Path:
    if config.scene.cache_dir:
        return Path(config.scene.cache_dir)
    env = os.environ.get("HYDRACOLLAB_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "hydracollab"


class BankError(RuntimeError):
    """A scene bank file is truncated, stale or made with another configuration."""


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
        return cache_dir(config) / f"{config.scenario}_{split}_{config.scene_key()}_e{n}.npz"

    @staticmethod
    def expected_meta(config: Config, split: str) -> dict:
        return {
            "format_version": BANK_FORMAT_VERSION,
            "scenario": config.scenario,
            "split": split,
            "scene_key": config.scene_key(),
            "n_episodes": int(config.scene.bank_episodes[split]),
            "n_frames": config.episode.max_cycles + 1,
            "seed_start": config.scene.split_seed_start(split),
        }

    @classmethod
    def generate(cls, config: Config, split: str, progress: bool = True) -> "SceneBank":
        from tqdm.auto import tqdm

        meta = cls.expected_meta(config, split)
        scene = LiveScene(config)
        seeds = [meta["seed_start"] + k for k in range(meta["n_episodes"])]
        it = tqdm(seeds, desc=f"scene bank {config.scenario}/{split}", disable=not progress, leave=False)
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
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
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
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, config: Config, split: str) -> "SceneBank":
        """Load and check a bank; raises :class:`BankError` saying what is wrong."""
        want = cls.expected_meta(config, split)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ("seeds", "boxes", "heights", "is_truck", "n_vehicles", "agent_pose", "agent_vehicle")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise BankError(f"scene bank {path} is truncated or unreadable ({exc.__class__.__name__}: {exc})") from exc
        if meta != want:
            diff = {k: (meta.get(k), v) for k, v in want.items() if meta.get(k) != v}
            raise BankError(f"scene bank {path} does not match this configuration: (found, expected) {diff}")
        e_n, f_n = arrays["boxes"].shape[:2]
        a_n = len(config.agents.names)
        if e_n != want["n_episodes"] or f_n != want["n_frames"] or arrays["agent_pose"].shape[2] != a_n:
            raise BankError(f"scene bank {path} has shape {arrays['boxes'].shape}, expected {want['n_episodes']} episodes of {want['n_frames']} frames")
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
        """Load the split's bank from the cache, (re)building it when absent or unusable."""
        path = cls.path_for(config, split)
        if path.exists():
            try:
                return cls.load(path, config, split)
            except BankError as exc:
                warnings.warn(f"{exc}; rebuilding it", stacklevel=2)
        bank = cls.generate(config, split, progress=progress)
        bank.save(path, config)
        return bank
