"""A scene bank's perception, computed once and stored beside the bank (``.npz``, no pickles).

No action changes what an agent's own sensors see, so every frame's detections, confidence maps
and decoded own boxes depend on the frame and the sensing configuration alone. A
:class:`PerceptionStore` holds them for every frame of one split's bank; a replayed frame's
:class:`~perception.FramePerception` is rebuilt from it by :func:`perception.perception_of`
(the splat entries recomputed from the stored detections: exact, and a tenth of the sensing
cost), so a cold replay costs what a warm one does. Live mode still senses every frame.

The file sits beside its bank, named by the bank and :func:`perception_key` (the configuration
that perception reads: the scene but its mode, split, cache and memo, the agents, sensors, BEV
grid and feature types); its meta holds :data:`STORE_FORMAT_VERSION`, the bank's meta, that
key and :func:`code_key` (a hash of the sensing code), and a file that does not match, or is
truncated or inconsistent, is rebuilt with one warning, as banks are.
"""

from __future__ import annotations

import functools
import hashlib
import json
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..config import Config
from ..scenarios.code_key import with_user_code
from ..world.scene import Frame, SceneBank
from .perception import (
    FramePerception,
    SensingTables,
    geometry_weights,
    mount_heights,
    perceive,
    perception_of,
    sensing_tables,
)
from .sensors import Detections

STORE_FORMAT_VERSION = 2
#: scene fields that perception never reads (how frames are served, not what they hold)
SERVING_SCENE_FIELDS = ("mode", "split", "cache_dir", "replay_cache_frames")
#: the modules whose code decides a frame's perception (:func:`code_key`)
SENSING_MODULES = (
    "sensing/sensors.py",
    "sensing/calibration.py",
    "sensing/bev.py",
    "sensing/perception.py",
    "world/scene.py",
    "world/boxes.py",
    "scenarios/roads.py",
)
_ARRAYS = ("frame_cut", "det_boxes", "det_agent", "det_sensor", "det_weights", "det_cut", "conf_index", "conf_value")
_ARRAYS += ("conf_cut",)
_ARRAYS += ("box_cut", "boxes")


class PerceptionStoreError(RuntimeError):
    """A stored perception file is truncated, inconsistent or made for another configuration or code."""


def perception_key(config: Config) -> str:
    """Hash of every configuration field a frame's perception reads."""
    d = config.to_dict()
    keep = {k: d[k] for k in ("scenario", "feature_types", "type_sensors", "agents", "sensors", "bev")}
    keep["scene"] = {k: v for k, v in d["scene"].items() if k not in SERVING_SCENE_FIELDS}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def code_key(config: Config) -> str:
    """Hash of the code that shapes `config`'s perception: the package's sensing modules
    (:data:`SENSING_MODULES`) and a user's scenario and road (``scenarios.code_key``): an edit to
    either rebuilds the stores."""
    return with_user_code(package_code_key(), config)


@functools.cache
def package_code_key() -> str:
    """Hash of the package's sensing code (:data:`SENSING_MODULES`)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in SENSING_MODULES:
        h.update((root / name).read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class PerceptionStore:
    """The perception of every frame of one split's bank, flat over (episode, frame) in bank order.

    Frame f of the flat axis is frame ``f - frame_cut[e]`` of episode e; its detections are rows
    ``det_cut[f]:det_cut[f + 1]``, its confidence maps' nonzero cells ``conf_cut[f]:conf_cut[f + 1]``
    (flat indices into (A, T, H, W), float32 values), agent a's own boxes rows
    ``box_cut[f A + a]:box_cut[f A + a + 1]``."""

    meta: dict
    frame_cut: np.ndarray  # (E + 1,) int64 first flat frame of each episode
    det_boxes: np.ndarray  # (K, 6) float64 [x, y, l, w, yaw, score], world frame
    det_agent: np.ndarray  # (K,) int64
    det_sensor: np.ndarray  # (K,) int64 index into SENSOR_KINDS
    det_weights: np.ndarray  # (K, 3) float64 their geometry weights (perception.geometry_weights)
    det_cut: np.ndarray  # (F + 1,) int64
    conf_index: np.ndarray  # (N,) int64 flat (A, T, H, W) index of a nonzero confidence cell
    conf_value: np.ndarray  # (N,) float32 its confidence
    conf_cut: np.ndarray  # (F + 1,) int64
    box_cut: np.ndarray  # (F A + 1,) int64
    boxes: np.ndarray  # (L, 6) float64 own decoded boxes, world frame
    _tables: SensingTables | None = field(default=None, repr=False, compare=False)  # the config's, on first use

    @staticmethod
    def path_for(config: Config, split: str) -> Path:
        bank = SceneBank.path_for(config, split)
        return bank.with_name(f"{bank.stem}_perception_{perception_key(config)}.npz")

    @staticmethod
    def expected_meta(config: Config, split: str) -> dict:
        return {
            "format_version": STORE_FORMAT_VERSION,
            "bank": SceneBank.expected_meta(config, split),
            "perception_key": perception_key(config),
            "code_key": code_key(config),
        }

    @property
    def nbytes(self) -> int:
        """Bytes its arrays take in memory."""
        return sum(getattr(self, k).nbytes for k in _ARRAYS)

    def perception(self, episode: int, frame: Frame, config: Config) -> FramePerception:
        """Frame ``frame.index`` of `episode` as :func:`perception.perceive` gives it (equal arrays)."""
        f = int(self.frame_cut[episode]) + frame.index
        if not (0 <= frame.index and f < self.frame_cut[episode + 1]):
            raise IndexError(f"perception store: episode {episode} has no frame {frame.index}")
        d = slice(self.det_cut[f], self.det_cut[f + 1])
        det = Detections(self.det_boxes[d].copy(), self.det_agent[d].copy(), self.det_sensor[d].copy())
        if self._tables is None:
            object.__setattr__(self, "_tables", sensing_tables(config))
        n_a, n_t = len(config.agents.names), len(config.feature_types)
        conf = np.zeros((n_a, n_t, config.bev.height, config.bev.width), dtype=np.float32)
        c = slice(self.conf_cut[f], self.conf_cut[f + 1])
        conf.reshape(-1)[self.conf_index[c]] = self.conf_value[c]
        cut = self.box_cut[f * n_a : (f + 1) * n_a + 1]
        local = [self.boxes[cut[a] : cut[a + 1]].copy() for a in range(n_a)]
        return perception_of(frame, det, config, conf, local, self.det_weights[d], self._tables)

    @classmethod
    def build(cls, bank: SceneBank, config: Config, split: str, progress: bool = True) -> "PerceptionStore":
        """Perceive every frame of `bank` (the `split`'s)."""
        from ..progress import progress_bar

        frames = [(k, e.frame(i)) for k, e in enumerate(bank.episodes) for i in range(e.n_frames)]
        det_b, det_a, det_s, det_w, c_idx, c_val, boxes = [], [], [], [], [], [], []
        heights = mount_heights(config)
        n_det, n_conf, n_box = [], [], []
        bar = progress_bar(frames, desc=f"perception {config.scenario}/{split}", progress=progress, leave=False)
        for _, frame in bar:
            p = perceive(frame, config)
            det_b.append(p.detections.boxes)
            det_a.append(p.detections.agent)
            det_s.append(p.detections.sensor)
            det_w.append(geometry_weights(p.detections, frame, config, heights))
            flat = p.type_confidence.reshape(-1)
            nz = np.flatnonzero(flat)
            c_idx.append(nz)
            c_val.append(flat[nz])
            boxes += list(p.local_boxes)
            n_det.append(len(p.detections.boxes))
            n_conf.append(len(nz))
            n_box += [len(b) for b in p.local_boxes]

        def cuts(n: list) -> np.ndarray:
            return np.concatenate([[0], np.cumsum(n)]).astype(np.int64)

        return cls(
            meta=cls.expected_meta(config, split),
            frame_cut=cuts([e.n_frames for e in bank.episodes]),
            det_boxes=np.concatenate(det_b).reshape(-1, 6).astype(np.float64),
            det_agent=np.concatenate(det_a).astype(np.int64),
            det_sensor=np.concatenate(det_s).astype(np.int64),
            det_weights=np.concatenate(det_w).reshape(-1, 3).astype(np.float64),
            det_cut=cuts(n_det),
            conf_index=np.concatenate(c_idx).astype(np.int64),
            conf_value=np.concatenate(c_val).astype(np.float32),
            conf_cut=cuts(n_conf),
            box_cut=cuts(n_box),
            boxes=np.concatenate(boxes).reshape(-1, 6).astype(np.float64),
        )

    def save(self, path: Path) -> None:
        with atomic_write(path, suffix=".npz") as tmp:
            np.savez_compressed(
                tmp,
                meta=np.array(json.dumps(self.meta, sort_keys=True)),
                **{k: getattr(self, k) for k in _ARRAYS},
            )

    @classmethod
    def load(cls, path: Path, config: Config, split: str, bank: SceneBank) -> "PerceptionStore":
        """Load and check a store of `bank`; raises :class:`PerceptionStoreError` saying what is wrong."""
        want = cls.expected_meta(config, split)
        if not Path(path).is_file():  # a FIFO or a device would block np.load
            raise PerceptionStoreError(f"perception store {path} is not a regular file")
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in _ARRAYS}
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError, zlib.error) as exc:
            raise PerceptionStoreError(
                f"perception store {path} is truncated or unreadable ({exc.__class__.__name__}: {exc})"
            ) from exc
        if meta != want:
            diff = {k: (meta.get(k), v) for k, v in want.items() if meta.get(k) != v}
            raise PerceptionStoreError(f"perception store {path} does not match this configuration: {diff}")
        store = cls(meta=meta, **arrays)
        store.check(bank, config, path)
        return store

    def check(self, bank: SceneBank, config: Config, path) -> None:
        """A PerceptionStoreError unless the arrays are those of `bank`'s frames: dtypes, shapes,
        monotone cuts that end at their arrays' lengths, indices in range, finite values."""
        dtypes = {"det_boxes": "f", "det_weights": "f", "conf_value": "f", "boxes": "f"}
        for k in _ARRAYS:
            a = getattr(self, k)
            if a.dtype.kind != dtypes.get(k, "i"):
                raise PerceptionStoreError(f"perception store {path}: {k} has dtype {a.dtype}")
        n_a, n_t = len(config.agents.names), len(config.feature_types)
        n_f = sum(e.n_frames for e in bank.episodes)
        lengths = {"frame_cut": (len(bank.episodes), n_f), "det_cut": (n_f, len(self.det_boxes))}
        lengths.update(conf_cut=(n_f, len(self.conf_index)), box_cut=(n_f * n_a, len(self.boxes)))
        for k, (n, end) in lengths.items():
            cut = getattr(self, k)
            if cut.shape != (n + 1,) or cut[0] != 0 or cut[-1] != end or (np.diff(cut) < 0).any():
                raise PerceptionStoreError(f"perception store {path}: {k} is not {n} + 1 monotone cuts ending at {end}")
        if not np.array_equal(self.frame_cut, np.cumsum([0] + [e.n_frames for e in bank.episodes])):
            raise PerceptionStoreError(f"perception store {path}: frame_cut does not match the bank's episodes")
        shapes = {"det_boxes": 6, "det_weights": 3, "boxes": 6}
        for k, width in shapes.items():
            a = getattr(self, k)
            if a.ndim != 2 or a.shape[1] != width or not np.isfinite(a).all():
                raise PerceptionStoreError(f"perception store {path}: {k} is not (K, {width}) finite floats")
        if not all(len(getattr(self, k)) == len(self.det_boxes) for k in ("det_agent", "det_sensor", "det_weights")):
            raise PerceptionStoreError(
                f"perception store {path}: det_agent / det_sensor / det_weights do not match det_boxes"
            )
        if ((self.det_agent < 0) | (self.det_agent >= n_a)).any():
            raise PerceptionStoreError(f"perception store {path}: det_agent outside 0..{n_a - 1}")
        n_cells = n_a * n_t * config.bev.height * config.bev.width
        if ((self.conf_index < 0) | (self.conf_index >= n_cells)).any() or len(self.conf_value) != len(self.conf_index):
            raise PerceptionStoreError(
                f"perception store {path}: conf_index / conf_value: cells outside 0..{n_cells - 1}"
            )
        if not ((self.conf_value > 0) & (self.conf_value <= 1)).all():
            raise PerceptionStoreError(f"perception store {path}: conf_value outside (0, 1]")

    @classmethod
    def get(cls, config: Config, split: str, bank: SceneBank, progress: bool = True) -> "PerceptionStore":
        """The split's stored perception, loaded, or built (and saved) when absent or unusable; a cache
        that refuses the write keeps it in memory for this process, with one warning."""
        path = cls.path_for(config, split)
        key = (path, cls.expected_meta(config, split)["code_key"])
        if key in _IN_MEMORY:
            return _IN_MEMORY[key]
        if path.exists():
            try:
                return cls.load(path, config, split, bank)
            except PerceptionStoreError as exc:
                warnings.warn(f"{exc}; rebuilding it", stacklevel=2)
        store = cls.build(bank, config, split, progress=progress)
        try:
            store.save(path)
        except OSError as exc:
            warnings.warn(
                f"scene cache {path.parent} refused the {split} perception store ({exc.__class__.__name__}: "
                f"{exc}); keeping it in memory for this process",
                stacklevel=2,
            )
            _IN_MEMORY[key] = store
        return store


_IN_MEMORY: dict = {}  # (store path, code key) -> PerceptionStore built but not writable (this process only)
