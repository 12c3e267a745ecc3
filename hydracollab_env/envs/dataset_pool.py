"""The reference pool that ``reward.ap_value = "dataset"`` values a frame against.

The pool is the train split's receiver-frames under one fixed reference exchange: every agent
asks every live peer for every feature type in every cell (``upper_bound``'s request), through the
config's own budget, channel and pose error (latency and loss aside). It depends on the
configuration alone, never on a policy, and always comes from the train split (a test-split run
is valued against the training data, as a detector is calibrated on it). Built once per
configuration and saved beside the train bank (``.npz``: the pool's scores, true-positive flags,
ground-truth and frame counts; no pickles); a file that does not match is rebuilt.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

from ..atomic import atomic_write
from ..comm.exchange import exchange, make_round
from ..comm.fusion import BUILT_IN_FUSIONS, Fusion, fusion_of
from ..comm.geometry import comm_geometry
from ..comm.link import frame_link, in_flight
from ..config import Config
from ..plugins import code_fingerprint
from ..progress import progress_bar
from ..reward.dataset_value import MarginalTable, marginal_table
from ..reward.metrics import APAccumulator
from ..reward.scoring import ground_truths, in_rois, reward_thresholds
from ..sensing.perception_store import SERVING_SCENE_FIELDS, PerceptionStore, code_key
from ..world.scene import SceneBank
from .frame_state import FrameState

POOL_FORMAT_VERSION = 1


def train_config(config: Config) -> Config:
    """`config` on its train split, replayed (the reference pool's frames)."""
    return dataclasses.replace(config, scene=dataclasses.replace(config.scene, mode="replay", split="train"))


def pool_thresholds(config: Config) -> tuple:
    """The reward's threshold(s) as a tuple: the pool's true-positive columns."""
    return tuple(np.atleast_1d(reward_thresholds(config)).tolist())


def pool_key(config: Config) -> str:
    """Hash of what the pool reads: the configuration but how frames are served and the reward's
    weights (its thresholds stay; the episode length stays: it sizes the bank), and the sensing code."""
    d = config.to_dict()
    d["scene"] = {k: v for k, v in d["scene"].items() if k not in SERVING_SCENE_FIELDS}
    d["reward"] = {"thresholds": list(pool_thresholds(config))}
    d["code"] = code_key(config)
    if config.comm.fusion not in BUILT_IN_FUSIONS:  # a user's fusion: the pool's fused boxes follow its code
        d["fusion_code"] = code_fingerprint(fusion_of(config), Fusion)
    d["format"] = POOL_FORMAT_VERSION
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def reference_request(state, n_types: int) -> tuple[np.ndarray, np.ndarray]:
    """Every receiver's request (A, P, T) and regions (A, P, H, W): everything from every live peer."""
    live = state.geometry.live
    n_a, n_p = live.shape
    h, w = state.perception.type_confidence.shape[-2:]
    request = (
        np.repeat(live[:, :, None], n_types, axis=2)
        & state.perception.type_available[np.array(state.geometry.slots, dtype=np.int64).reshape(n_a, n_p)]
    )
    regions = np.where(live[:, :, None, None], 2, 0) * np.ones((1, 1, h, w), dtype=np.int64)
    return request, regions


def build_pool(config: Config, progress: bool = True) -> tuple:
    """(scores (N,), tp (N, Q), n_gt, n_frames) of the train split under the reference exchange."""
    cfg = train_config(config)
    bank = SceneBank.get(cfg, "train", progress=progress)
    store = PerceptionStore.get(cfg, "train", bank, progress=progress)
    thresholds = pool_thresholds(cfg)
    acc = APAccumulator(thresholds, cfg.metric)
    n_t = len(cfg.feature_types)
    total = sum(ep.n_frames - 1 for ep in bank.episodes)
    bar = progress_bar(total=total, desc=f"dataset pool {cfg.scenario}", progress=progress, leave=False)
    for k, ep in enumerate(bank.episodes):
        for f in range(ep.n_frames - 1):  # the frames an episode acts on
            frame = ep.frame(f)
            perc = store.perception(k, frame, cfg)
            geo = comm_geometry(perc, cfg)  # dense peer maps: a shared channel's scheduler reads their confidence
            state = FrameState(k, frame, perc, geo, tuple(ground_truths(frame, perc)), np.zeros(len(perc.grids)))
            request, regions = reference_request(state, n_t)
            link, _ = frame_link(perc, cfg, in_flight(cfg), None)
            x = exchange(make_round(perc, geo, cfg, link=link), request, regions)
            for boxes, gt in zip(in_rois(x.fused, perc), state.ground_truth):
                acc.add(boxes, gt)
            bar.update()
    bar.close()
    scores, tp, _, frame_gt = acc.pooled()
    return scores, tp, int(frame_gt.sum()), int(len(frame_gt))


def dataset_table(config: Config, progress: bool = True) -> MarginalTable:
    """The :class:`MarginalTable` of `config`'s reference pool (loaded, or built and saved)."""
    key = pool_key(config)
    thresholds = pool_thresholds(config)
    if key in _TABLES:
        return _TABLES[key]
    path = SceneBank.path_for(train_config(config), "train")
    path = path.with_name(f"{path.stem}_pool_{key}.npz")
    table = None
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    table = marginal_table(z["scores"], z["tp"], int(z["n_gt"]), int(z["n_frames"]), thresholds,
                                           config.metric)  # fmt: skip
        except (OSError, KeyError, ValueError):
            table = None
    if table is None:
        scores, tp, n_gt, n_frames = build_pool(config, progress)
        try:
            with atomic_write(path, suffix=".npz") as tmp:
                np.savez(tmp, key=np.array(key), scores=scores, tp=tp, n_gt=n_gt, n_frames=n_frames)
        except OSError:
            pass  # an unwritable cache: this process keeps the table in memory
        table = marginal_table(scores, tp, n_gt, n_frames, thresholds, config.metric)
    _TABLES[key] = table
    return table


_TABLES: dict = {}  # pool key -> MarginalTable (this process)
