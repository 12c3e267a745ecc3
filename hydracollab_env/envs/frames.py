"""Frame sources: where the env's frames come from, and their action-independent state.

:class:`ReplaySource` replays episodes of the split's scene bank; :class:`LiveSource`
steps highway-env itself. Both turn each frame into a :class:`~hydracollab_env.envs.frame_state.FrameState`
(perception, comm geometry, ground truth, own-sensor AP). Communication never changes
traffic, so this work depends on the frame alone: in replay the perception comes from the
bank's stored perception (:mod:`~hydracollab_env.sensing.perception_store`, built once beside
the bank), and the whole state is memoised per (episode, frame), ``scene.replay_cache_frames``
frames at most, least recently used first out; results are identical with or without either.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np

from ..comm.geometry import comm_geometry
from ..config import Config, is_int
from ..reward.scoring import frame_aps, ground_truths, in_rois
from ..sensing.free_space import seen_maps
from ..sensing.perception import FramePerception, perceive
from ..sensing.perception_store import PerceptionStore
from ..sensing.self_report import sensor_reports
from ..world.scene import Episode, Frame, LiveScene, SceneBank
from .frame_state import FrameState


def frame_source(config: Config, store: ReplayStore | None = None) -> FrameSource:
    """The source of ``config.scene.mode``: replay (reading `store`, shared by sources that pass
    the same one) or live."""
    return ReplaySource(config, store) if config.scene.mode == "replay" else LiveSource(config)


def check_episode(episode, n_episodes: int) -> int | None:
    """`episode` as an index 0..n_episodes-1 (an int, not a bool, float or string) or None; else a
    ValueError naming ``options['episode']``. Nothing is coerced."""
    if episode is None:
        return None
    if not is_int(episode):
        raise ValueError(f"reset options['episode']: expected an integer 0..{n_episodes - 1} or None, got {episode!r}")
    if not 0 <= int(episode) < n_episodes:
        raise ValueError(f"reset options['episode']: expected 0..{n_episodes - 1}, got {episode}")
    return int(episode)


def check_seed(seed, where: str = "reset seed") -> int | None:
    """`seed` as a non-negative int (not a bool, float or string) or None; else a ValueError naming
    `where`. Nothing is coerced."""
    if seed is None:
        return None
    if not is_int(seed) or int(seed) < 0:
        raise ValueError(f"{where}: expected a non-negative integer or None, got {seed!r}")
    return int(seed)


def check_count(n, where: str) -> int:
    """`n` as an int >= 1 (not a bool, float or string); else a ValueError naming `where`."""
    if not is_int(n) or int(n) < 1:
        raise ValueError(f"{where}: expected an integer >= 1, got {n!r}")
    return int(n)


class ReplayStore:
    """The split's scene bank and its stored perception (loaded on first use) and the memo of frame
    states, shared by every source replaying it (the sub-envs of a vector env): one of each in memory."""

    def __init__(self, config: Config):
        self.config = config
        self.memo: OrderedDict = OrderedDict()  # (episode, frame) -> FrameState without peer maps
        self._bank: SceneBank | None = None
        self._perceptions: PerceptionStore | None = None

    @property
    def bank(self) -> SceneBank:
        if self._bank is None:
            self._bank = SceneBank.get(self.config, self.config.scene.split)
        return self._bank

    @property
    def perceptions(self) -> PerceptionStore:
        if self._perceptions is None:
            self._perceptions = PerceptionStore.get(self.config, self.config.scene.split, self.bank)
        return self._perceptions


class FrameSource:
    """Frames of one episode at a time; `start` begins one, `advance` moves one frame on."""

    def __init__(self, config: Config):
        self.config = config
        self.n_episodes = int(config.scene.bank_episodes[config.scene.split])  # the split's size
        self.maps_out: np.ndarray | None = None  # an (A, P, T, H, W) buffer the next state's peer maps go into

    def start(self, episode: int | None, rng: np.random.Generator) -> FrameState:
        """Frame 0 of `episode` (None: one drawn from `rng`); a bad index is an error before any change."""
        return self._start(check_episode(episode, self.n_episodes), rng)

    def advance(self) -> FrameState:
        raise NotImplementedError

    def resume(self, episode: int, frame: int) -> FrameState:
        """Frame `frame` of `episode` (an index as ``state.episode`` holds it), as if reached by advancing."""
        raise NotImplementedError

    def _start(self, episode: int | None, rng: np.random.Generator) -> FrameState:
        raise NotImplementedError

    def _perceive(self, episode: int, frame: Frame) -> FramePerception:
        """Every agent's perception of `frame` (sensed; replay reads the bank's stored perception)."""
        return perceive(frame, self.config)

    def _compute(self, episode: int, frame: Frame) -> FrameState:
        """The state of `frame`, computed (no memo); its maps are fresh (see :meth:`_fresh`)."""
        perc = self._perceive(episode, frame)
        geo = comm_geometry(perc, self.config, maps=False)
        gt = tuple(ground_truths(frame, perc))
        ap_local = frame_aps(in_rois(perc.local_boxes, perc), list(gt), self.config)
        reports = sensor_reports(perc, self.config) if self.config.comm.sensor_info else None
        seen = seen_maps(perc, self.config) if self.config.comm.free_space else None
        for a in gt + (ap_local,) + tuple(x for x in (reports, seen) if x is not None):
            a.flags.writeable = False
        return FrameState(episode, frame, perc, geo, gt, ap_local, reports, seen)

    def _fresh(self, state: FrameState) -> FrameState:
        """`state` with freshly built peer maps (into ``maps_out`` when set): observations never alias the memo."""
        return dataclasses.replace(state, geometry=state.geometry.with_maps(self.maps_out))


class ReplaySource(FrameSource):
    """Episodes of the split's scene bank (built or loaded on first use), memoised per frame."""

    def __init__(self, config: Config, store: ReplayStore | None = None):
        super().__init__(config)
        self.store = ReplayStore(config) if store is None else store
        self._memo = self.store.memo
        self._episode: Episode | None = None
        self._index = -1
        self._frame = -1

    def _start(self, episode: int | None, rng: np.random.Generator) -> FrameState:
        bank = self.store.bank
        k = int(rng.integers(len(bank))) if episode is None else int(episode)
        self._episode, self._index = bank.episodes[k], k
        return self._observe(self._episode.frame(0))

    def advance(self) -> FrameState:
        return self._observe(self._episode.frame(self._frame + 1))

    def resume(self, episode: int, frame: int) -> FrameState:
        k = check_episode(episode, self.n_episodes)
        self._episode, self._index = self.store.bank.episodes[k], k
        return self._observe(self._episode.frame(int(frame)))

    def _perceive(self, episode: int, frame: Frame) -> FramePerception:
        return self.store.perceptions.perception(episode, frame, self.config)

    @property
    def memo_frames(self) -> int:
        """Frames whose state is memoised now."""
        return len(self._memo)

    def _observe(self, frame: Frame) -> FrameState:
        self._frame = frame.index
        key = (self._index, frame.index)
        state = self._memo.get(key)
        if state is None:
            state = self._compute(self._index, frame)
            if self.config.scene.replay_cache_frames > 0:
                self._memo[key] = state
                if len(self._memo) > self.config.scene.replay_cache_frames:
                    self._memo.popitem(last=False)
        else:
            self._memo.move_to_end(key)
        return self._fresh(state)


class LiveSource(FrameSource):
    """highway-env stepped live; episode k of the split is scene seed ``split_seed_start + k``."""

    def __init__(self, config: Config):
        super().__init__(config)
        self._live: LiveScene | None = None
        self._index = -1

    def _start(self, episode: int | None, rng: np.random.Generator) -> FrameState:
        if self._live is None:
            self._live = LiveScene(self.config)
        self._index = int(rng.integers(100_000)) if episode is None else int(episode)
        return self._fresh(
            self._compute(self._index, self._live.reset(self.config.scene.split_seed_start() + self._index))
        )

    def advance(self) -> FrameState:
        return self._fresh(self._compute(self._index, self._live.advance()))

    def resume(self, episode: int, frame: int) -> FrameState:
        if self._live is None:
            self._live = LiveScene(self.config)
        self._index = int(episode)
        f = self._live.reset(self.config.scene.split_seed_start() + self._index)
        for _ in range(int(frame)):  # traffic is simulated: replay it to the frame
            f = self._live.advance()
        return self._fresh(self._compute(self._index, f))
