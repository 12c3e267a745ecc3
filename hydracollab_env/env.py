"""HydraCollab environment: adaptive collaborative perception as a PettingZoo ParallelEnv.

Agents ``cav_0..`` (connected vehicles driving in highway-env traffic), ``rsu_0..``
(roadside units beside the road) and ``uav_0..`` (drones above it) each decide,
every frame, which feature types and which BEV cells their peers send them.
Presets (``config.PRESETS``): ``v2xr`` (highway, 4 CAVs + 1 RSU, lidar / radar /
lidar+radar), ``v2x_radar`` (intersection with corner buildings, 1 CAV + 1 RSU,
same types, square grid), ``uav`` (5 drones in a cross formation over highway
traffic, 5 cameras each, one feature type per camera, distance-matched mAP).

Spaces (P = peer slots = agents - 1, T = feature types, H x W = BEV grid,
``config.feature_types`` gives the type order, ``possible_agents`` minus the
agent itself, in order, gives the peer slots):

observation ``Dict``:
  - ``own``       Box[0, 1] (T, H, W) float32: own confidence maps (zeros for a type the agent lacks)
  - ``peers``     Box[0, 1] (P, T, H, W) float32: each peer's maps in the agent's grid
                  (zeros outside the peer's grid or for a peer out of comm range)
  - ``peer_mask`` MultiBinary (P,): slot holds a peer in comm range
  - ``available`` MultiBinary ((P + 1) * T,): which types each agent has, own row first
  - ``budget``    Box[0, 1] (1,) float32: byte budget / most bytes a frame can cost (1 = unlimited)

action ``Dict`` (what the agent asks its peers to send it for the frame it observed):
  - ``request``   MultiBinary (P * T,): peer-major, index ``p * T + t``
  - ``regions``   MultiDiscrete (P, H, W) in {0 nothing, 1 late (peer's boxes), 2 intermediate}

Grids are world-axis aligned (x along the highway); cell (r, c) of agent i's grid is
world ``x = (ix0 + c + 0.5) * cell``, ``y = (iy0 + r + 0.5) * cell`` metres.

Reward of agent i for the frame it acted on (named terms, all in ``info``):
``reward_ap = ap`` (per-frame AP at ``reward.iou``, or with ``config.metric ==
"distance"`` the per-frame mean AP at 0.5 / 1 / 2 / 4 m centre distance; see
:mod:`metrics` for the no-ground-truth rule), ``reward_baseline = -ap_local`` when ``reward.baseline ==
"local"`` else 0, ``reward_bytes = -gamma * bytes / byte_scale``;
reward = their sum. ``bytes`` are delivered bytes (intermediate + late) received
from collaborators this frame, per :mod:`comm`.

``info[agent]`` (reset included, zeros there), all floats: ``ap``, ``ap_local``,
``bytes``, ``bytes_inter``, ``bytes_late``, ``bytes_requested``, ``bytes_premap``,
``comm_log2``, ``n_gt``, ``n_det``, ``reward_ap``, ``reward_baseline``,
``reward_bytes``, ``frame``.

Termination never happens; every agent is truncated after ``episode.max_cycles``
steps. ``reset(seed, options={"episode": k})`` replays episode k of the split (in
live mode: simulates the scene seed of that episode); without it an episode is
drawn from the env's seeded generator. Ground truth and fused detections of the
last step are in ``last_gt`` / ``last_detections`` (for dataset-level AP).

Speed: in replay the action-independent work of a frame (sensing, features,
confidence maps, own boxes and their AP, grid geometry) is memoised per
(episode, frame), ``scene.replay_cache_frames`` frames at most; results are
identical with or without it. The per-frame kernels are compiled with numba
(cached next to the sources after the first run's ~10 s of compiling).
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .comm import Delivery, comm_geometry, deliver_all, peer_slots
from .config import Config, make_config
from .fusion import fuse
from .metrics import DISTANCE_THRESHOLDS, comm_log2, frame_ap_batch
from .perception import FramePerception, perceive
from .scene import Frame, LiveScene, SceneBank

INFO_KEYS = (
    "ap",
    "ap_local",
    "bytes",
    "bytes_inter",
    "bytes_late",
    "bytes_requested",
    "bytes_premap",
    "comm_log2",
    "n_gt",
    "n_det",
    "reward_ap",
    "reward_baseline",
    "reward_bytes",
    "frame",
)


class ActionError(ValueError):
    """An action does not belong to the action space; the env state is unchanged."""


def reward_thresholds(config: Config) -> float | tuple:
    """Threshold(s) of the reward's per-frame AP: one IoU, or the four distances."""
    return config.reward.iou if config.metric == "iou" else DISTANCE_THRESHOLDS


def ground_truths(frame: Frame, perc: FramePerception) -> list:
    """Per agent, the GT boxes (M_a, 5) it is scored on: every other vehicle centred in its grid."""
    e = perc.extents
    x, y = frame.boxes[None, :, 0], frame.boxes[None, :, 1]
    scored = (x >= e[:, 0:1]) & (x < e[:, 1:2]) & (y >= e[:, 2:3]) & (y < e[:, 3:4])  # (A, N)
    own = frame.agent_vehicle
    scored[np.nonzero(own >= 0)[0], own[own >= 0]] = False
    return [frame.boxes[m] for m in scored]


def in_rois(boxes: list, perc: FramePerception, agents: list | None = None) -> list:
    """The boxes of each list entry (K_k, >=2) centred in the grid of agents[k] (default: agent k)."""
    agents = list(range(len(boxes))) if agents is None else agents
    n = [len(b) for b in boxes]
    if sum(n) == 0:
        return list(boxes)
    every = np.concatenate(boxes)
    e = perc.extents[np.repeat(agents, n)]
    keep = (every[:, 0] >= e[:, 0]) & (every[:, 0] < e[:, 1]) & (every[:, 1] >= e[:, 2]) & (every[:, 1] < e[:, 3])
    cuts = np.cumsum([0] + n)
    return [b[keep[cuts[k] : cuts[k + 1]]] for k, b in enumerate(boxes)]


def ground_truth(frame: Frame, perc: FramePerception, agent: int) -> np.ndarray:
    """GT boxes (M, 5) agent `agent` is scored on (see :func:`ground_truths`)."""
    return ground_truths(frame, perc)[agent]


def in_roi(boxes: np.ndarray, perc: FramePerception, agent: int) -> np.ndarray:
    """The boxes (K, >=2) centred in `agent`'s grid."""
    return in_rois([boxes], perc, [agent])[0]


class HydraCollabEnv(ParallelEnv):
    metadata = {"name": "hydracollab_v0", "render_modes": ["rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(
        self,
        scenario: str = "v2xr",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        config: Config | None = None,
        **overrides,
    ):
        if config is None:
            if max_cycles is not None:
                overrides = dict(overrides)
                overrides["episode"] = {**overrides.get("episode", {}), "max_cycles": int(max_cycles)}
            config = make_config(scenario, **overrides)
        elif overrides or max_cycles is not None:
            raise ValueError("pass either config= or overrides, not both")
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or one of {self.metadata['render_modes']}")
        self.config = config
        self.render_mode = render_mode
        self.possible_agents = list(config.agents.names)
        self.agents: list[str] = []
        self._slots = peer_slots(len(self.possible_agents))
        n_a, n_t = len(self.possible_agents), len(config.feature_types)
        self.n_peers, self.n_types = n_a - 1, n_t
        self.grid_shape = (config.bev.height, config.bev.width)
        h, w = self.grid_shape
        p = self.n_peers
        obs_space = spaces.Dict(
            {
                "own": spaces.Box(0.0, 1.0, (n_t, h, w), np.float32),
                "peers": spaces.Box(0.0, 1.0, (p, n_t, h, w), np.float32),
                "peer_mask": spaces.MultiBinary(p),
                "available": spaces.MultiBinary((p + 1) * n_t),
                "budget": spaces.Box(0.0, 1.0, (1,), np.float32),
            }
        )
        act_space = spaces.Dict(
            {
                "request": spaces.MultiBinary(p * n_t),
                "regions": spaces.MultiDiscrete(np.full((p, h, w), 3, dtype=np.int64)),
            }
        )
        self._obs_spaces = {a: copy.deepcopy(obs_space) for a in self.possible_agents}
        self._act_spaces = {a: copy.deepcopy(act_space) for a in self.possible_agents}
        d_max = sum(config.comm.feature_channels[t] for t in config.feature_types) * 4
        self.max_frame_bytes = float(p * h * w * d_max)
        b = config.comm.budget_bytes
        self._budget_obs = np.array([1.0 if b is None else min(1.0, b / self.max_frame_bytes)], dtype=np.float32)
        self._rng = np.random.default_rng()
        self._bank: SceneBank | None = None
        self._live: LiveScene | None = None
        self._episode = None
        self._frame: Frame | None = None
        self._perc: FramePerception | None = None
        self._t = 0
        self._ap_local = np.zeros(n_a)
        self._geo = None
        self._episode_index = -1
        self._cache: OrderedDict = OrderedDict()
        self._gt: list = []
        self.last_detections: dict = {}
        self.last_gt: dict = {}
        self.last_deliveries: dict = {}

    # -- spaces -------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Dict:
        return self._act_spaces[agent]

    # -- scene source -------------------------------------------------------
    @property
    def frame(self) -> Frame | None:
        """The current frame (ground truth and agent poses, world frame); None before reset."""
        return None if self._perc is None else self._perc.frame

    @property
    def n_episodes(self) -> int:
        """Episodes in the configured split (the bank's size, also live mode's seed pool for `options`)."""
        return int(self.config.scene.bank_episodes[self.config.scene.split])

    def _start_episode(self, k: int | None) -> Frame:
        sc = self.config.scene
        if k is not None and not (0 <= int(k) < self.n_episodes):
            raise ValueError(f"reset options['episode']: expected 0..{self.n_episodes - 1}, got {k}")
        if sc.mode == "replay":
            if self._bank is None:
                self._bank = SceneBank.get(self.config, sc.split)
            k = int(self._rng.integers(len(self._bank))) if k is None else int(k)
            self._episode = self._bank.episodes[k]
            self._episode_index = k
            return self._episode.frame(0)
        if self._live is None:
            self._live = LiveScene(self.config)
        span = self.n_episodes if k is not None else 100_000
        k = int(self._rng.integers(span)) if k is None else int(k)
        return self._live.reset(sc.split_seed_start() + k)

    def _next_frame(self) -> Frame:
        if self.config.scene.mode == "replay":
            return self._episode.frame(self._frame.index + 1)
        return self._live.advance()

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}  # only "episode" is read; other keys are ignored
        self._frame = self._start_episode(options.get("episode"))
        self.agents = list(self.possible_agents)
        self._t = 0
        self._observe_frame()
        self.last_detections, self.last_deliveries = {}, {}
        infos = {a: dict.fromkeys(INFO_KEYS, 0.0) for a in self.agents}
        return self._observations(), infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        request, regions = self._parse_actions(actions)
        cfg = self.config
        perc, geo = self._perc, self._geo
        deliveries = deliver_all(perc, geo, request, regions, cfg)
        fused = fuse(perc, geo, deliveries, cfg)
        fused = in_rois(fused, perc)
        aps = frame_ap_batch(fused, self._gt, reward_thresholds(cfg), cfg.metric)
        rewards, infos = {}, {}
        for i, agent in enumerate(self.agents):
            d: Delivery = deliveries[i]
            boxes, ap = fused[i], float(aps[i])
            terms = {
                "reward_ap": ap,
                "reward_baseline": -float(self._ap_local[i]) if cfg.reward.baseline == "local" else 0.0,
                "reward_bytes": -cfg.reward.gamma * d.bytes / cfg.reward.byte_scale,
            }
            rewards[agent] = float(sum(terms.values()))
            infos[agent] = {
                "ap": float(ap),
                "ap_local": float(self._ap_local[i]),
                "bytes": d.bytes,
                "bytes_inter": d.bytes_inter,
                "bytes_late": d.bytes_late,
                "bytes_requested": d.bytes_requested,
                "bytes_premap": float(d.bytes_premap),
                "comm_log2": comm_log2(d.bytes),
                "n_gt": float(len(self._gt[i])),
                "n_det": float(len(boxes)),
                **{k: float(v) for k, v in terms.items()},
                "frame": float(self._frame.index),
            }
            self.last_detections[agent] = boxes
            self.last_gt[agent] = self._gt[i]
            self.last_deliveries[agent] = d
        self._t += 1
        done = self._t >= cfg.episode.max_cycles
        self._frame = self._next_frame()
        self._observe_frame()
        observations = self._observations()
        terminations = {a: False for a in self.agents}
        truncations = {a: done for a in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        return render_frame(self)

    def close(self) -> None:
        pass

    # -- internals ----------------------------------------------------------
    def _observe_frame(self) -> None:
        """Perception of the current frame: maps, own-sensor boxes and their AP.

        In replay, this action-independent work is memoised per (episode, frame)
        (``scene.replay_cache_frames``, least recently used first out), so sweeps that
        replay the same frames pay it once; live frames are always computed.
        """
        key = (self._episode_index, self._frame.index) if self.config.scene.mode == "replay" else None
        hit = self._cache.get(key) if key is not None else None
        if hit is None:
            perc = perceive(self._frame, self.config)
            geo = comm_geometry(perc, self.config, maps=False)
            gt = ground_truths(self._frame, perc)
            local = in_rois(perc.local_boxes, perc)
            hit = (perc, geo, gt, frame_ap_batch(local, gt, reward_thresholds(self.config), self.config.metric))
            if key is not None and self.config.scene.replay_cache_frames > 0:
                self._cache[key] = hit
                if len(self._cache) > self.config.scene.replay_cache_frames:
                    self._cache.popitem(last=False)
        elif key is not None:
            self._cache.move_to_end(key)
        self._perc, geo, self._gt, self._ap_local = hit
        self._geo = geo.with_maps()  # fresh maps: observations never alias the cache

    def _observations(self) -> dict:
        perc, geo = self._perc, self._geo
        out = {}
        for i, agent in enumerate(self.possible_agents):
            avail = perc.type_available[[i] + self._slots[i]].ravel()
            out[agent] = {  # fresh arrays every frame: views into them are never written again
                "own": perc.type_confidence[i].copy(),
                "peers": geo.peer_conf[i],
                "peer_mask": geo.live[i].astype(np.int8),
                "available": avail.astype(np.int8),
                "budget": self._budget_obs.copy(),
            }
        return out

    def _parse_actions(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Validate every action before touching any state -> request (A, P, T) bool, regions (A, P, H, W) int8."""
        if not isinstance(actions, Mapping):
            raise ActionError(f"actions: expected a dict agent -> action, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if unknown:
            raise ActionError(f"actions: unknown agent(s) {unknown}; live agents are {self.agents}")
        if missing:
            raise ActionError(f"actions: missing action for agent(s) {missing}; every live agent acts every step")
        req_shape = (self.n_peers * self.n_types,)
        reg_shape = (self.n_peers,) + self.grid_shape
        requests = np.empty((len(self.agents),) + req_shape, dtype=np.int8)
        regions = np.empty((len(self.agents),) + reg_shape, dtype=np.int8)
        for k, agent in enumerate(self.agents):
            act = actions[agent]
            space = self._act_spaces[agent]
            if not isinstance(act, Mapping) or set(act) != {"request", "regions"}:
                got = sorted(act) if isinstance(act, Mapping) else type(act).__name__
                raise ActionError(
                    f"action[{agent!r}]: expected a dict with keys ['regions', 'request'], got {got}; space {space}"
                )
            requests[k] = _int_array(agent, "request", act["request"], req_shape, 1, space)
            regions[k] = _int_array(agent, "regions", act["regions"], reg_shape, 2, space)
        return requests.reshape(len(self.agents), self.n_peers, self.n_types).astype(bool), regions


def _int_array(agent: str, key: str, value, shape: tuple, high: int, space) -> np.ndarray:
    """`value` as an integer array of `shape` with values in [0, high], or an ActionError naming the agent and key."""
    a = np.asarray(value)
    if a.shape != shape:
        raise ActionError(f"action[{agent!r}][{key!r}]: expected shape {shape}, got {a.shape}; space {space[key]}")
    kind = a.dtype.kind
    if kind == "f" and np.isnan(a).any():
        raise ActionError(f"action[{agent!r}][{key!r}]: contains NaN; expected integers in [0, {high}]")
    if kind not in "biu":
        raise ActionError(
            f"action[{agent!r}][{key!r}]: expected an integer or bool array, got dtype {a.dtype}; space {space[key]}"
        )
    # one pass: seen as unsigned, a negative value is larger than any allowed one
    if kind != "b" and a.size and a.view(f"u{a.dtype.itemsize}").max() > high:
        raise ActionError(
            f"action[{agent!r}][{key!r}]: values must lie in [0, {high}], got range [{a.min()}, {a.max()}]"
        )
    return a
