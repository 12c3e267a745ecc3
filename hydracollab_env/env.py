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
  - ``channel``   Box[0, 1] (1,) float32, only with ``channel.mode = "shared"``: the previous
    frame's channel load (air bytes / capacity; 0 after a reset)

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
from collaborators this frame, per :mod:`comm`. With ``reward.team`` every agent gets the
scene's mean terms, the bytes term charging the scene's total sent bytes (see :mod:`scoring`).

``info[agent]`` (reset included, zeros there), all floats: ``ap``, ``ap_local``,
``bytes``, ``bytes_inter``, ``bytes_late``, ``bytes_requested``, ``bytes_premap``,
``comm_log2``, ``n_gt``, ``n_det``, ``reward_ap``, ``reward_baseline``,
``reward_bytes``, ``frame``; with ``reward.peer_credit`` also ``peer_gain`` and
``peer_bytes``, (P,) arrays per peer slot, and with ``reward.option_credit``
``option_gain`` and ``option_bytes``, (P, T + 1) arrays per slot and option (see
:mod:`scoring`); on a shared channel ``air_bytes`` (what the agent put on the air as a
sender) and ``channel_load`` (the frame's air bytes / capacity), with ``channel.loss > 0``
``bytes_lost`` (sent to the agent but lost on the way; ``bytes`` counts what arrived).

Link effects (``channel.loss``, ``channel.latency_frames``, ``channel.pose_noise_m`` /
``pose_noise_deg``; :mod:`link`), off by default: packet loss growing with the
sender-receiver distance, messages made ``latency_frames`` frames ago (the env keeps them in
flight; an episode's first frames get frame 0's), and each sender's pose error moving its
features and boxes; all drawn from the episode seed and frame, whatever the actions.

Termination never happens; every agent is truncated after ``episode.max_cycles``
steps. ``reset(seed, options={"episode": k})`` replays episode k of the split (in
live mode: simulates the scene seed of that episode); without it an episode is
drawn from the env's seeded generator. Ground truth and fused detections of the
last step are in ``last_gt`` / ``last_detections`` (for dataset-level AP).

``env.state`` (:class:`~state.FrameState`, read-only) is the current frame's
action-independent state: perception, comm geometry, ground truth, own-sensor AP.

Layout of one step (the template; see DESIGN.md): validate (:mod:`actions`) ->
the two-stage exchange (:mod:`exchange`: intermediate features, every agent's
fusion O_j, late boxes of the O_j, merge) -> score (:mod:`scoring`) -> advance
(:mod:`frames`: replay or live, with the replay memo).

Speed: in replay the action-independent work of a frame (sensing, features,
confidence maps, own boxes and their AP, grid geometry) is memoised per
(episode, frame), ``scene.replay_cache_frames`` frames at most; results are
identical with or without it. The per-frame kernels are compiled with numba
(cached next to the sources after the first run's ~10 s of compiling).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .actions import ActionError, ActionParser
from .comm import peer_slots
from .config import Config, checked_config, make_config
from .exchange import credit_options, exchange
from .frames import frame_source
from .link import completed, frame_link, in_flight
from .scene import Frame
from .scoring import INFO_KEYS, score, zero_infos
from .state import FrameState

__all__ = ["INFO_KEYS", "ActionError", "HydraCollabEnv"]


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
                overrides["episode"] = {**overrides.get("episode", {}), "max_cycles": max_cycles}  # checked there
            config = make_config(scenario, **overrides)
        elif overrides or max_cycles is not None:
            raise ValueError("pass either config= or overrides, not both")
        else:
            config = checked_config(config)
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
                **({"channel": spaces.Box(0.0, 1.0, (1,), np.float32)} if config.channel.mode == "shared" else {}),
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
        self._actions = ActionParser(p, n_t, self.grid_shape, self._act_spaces)
        d_max = sum(config.comm.feature_channels[t] for t in config.feature_types) * 4
        self.max_frame_bytes = float(p * h * w * d_max)
        b = config.comm.budget_bytes
        self._budget_obs = np.array([1.0 if b is None else min(1.0, b / self.max_frame_bytes)], dtype=np.float32)
        self._channel_obs = np.zeros(1, dtype=np.float32)  # the previous frame's channel load (shared mode)
        self._inflight = in_flight(config)  # the last latency_frames messages (link.py)
        self._rng = np.random.default_rng()
        self.source = frame_source(config)  # replay or live frames, and the replay memo
        self._state: FrameState | None = None
        self._t = 0
        self.last_detections: dict = {}
        self.last_gt: dict = {}
        self.last_deliveries: dict = {}

    # -- spaces -------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Dict:
        return self._act_spaces[agent]

    # -- state --------------------------------------------------------------
    @property
    def state(self) -> FrameState | None:
        """The current frame's action-independent state (read-only); None before reset.

        (PettingZoo's optional global-state method ``state()`` is not provided: the name is this.)"""
        return self._state

    @property
    def frame(self) -> Frame | None:
        """The current frame (ground truth and agent poses, world frame); None before reset."""
        return None if self._state is None else self._state.frame

    @property
    def n_episodes(self) -> int:
        """Episodes in the configured split (the bank's size, also live mode's seed pool for `options`)."""
        return self.source.n_episodes

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options: expected a dict or None, got {type(options).__name__} {options!r}")
        rng = self._rng if seed is None else np.random.default_rng(seed)
        # only "episode" is read (other keys are ignored); a bad one fails here, before anything changes
        self._state = self.source.start((options or {}).get("episode"), rng)
        self._rng = rng
        self.agents = list(self.possible_agents)
        self._t = 0
        self._channel_obs = np.zeros(1, dtype=np.float32)
        self._inflight = in_flight(self.config)
        self.last_detections, self.last_deliveries = {}, {}
        zeros = zero_infos(self.config, (), self.n_peers)
        infos = {a: {k: float(v) if v.ndim == 0 else v.copy() for k, v in zeros.items()} for a in self.agents}
        return self._observations(), infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        cfg, state = self.config, self._state
        request, regions = self._actions.parse(actions, self.agents)
        link, made = frame_link(state.perception, cfg, self._inflight)
        x = exchange(state.perception, state.geometry, request, regions, cfg, **credit_options(cfg), link=link)
        if made is not None and cfg.channel.latency_frames:
            self._inflight.append(completed(made, x.outputs))
        deliveries = x.deliveries
        channel = None if x.air_bytes is None else (x.air_bytes, x.channel_load)
        scores = score(state, x.fused, deliveries, self.agents, cfg, x.without, x.options, channel)
        if channel is not None:
            self._channel_obs = np.array([min(1.0, x.channel_load[0])], dtype=np.float32)
        for i, agent in enumerate(self.agents):
            self.last_detections[agent] = scores.detections[agent]
            self.last_gt[agent] = state.ground_truth[i]
            self.last_deliveries[agent] = deliveries[i]
        self._t += 1
        done = self._t >= cfg.episode.max_cycles
        self._state = self.source.advance()
        observations = self._observations()
        terminations = {a: False for a in self.agents}
        truncations = {a: done for a in self.agents}
        if done:
            self.agents = []
        return observations, scores.rewards, terminations, truncations, scores.infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        return render_frame(self)

    def close(self) -> None:
        pass

    # -- internals ----------------------------------------------------------
    def _observations(self) -> dict:
        perc, geo = self._state.perception, self._state.geometry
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
            if self.config.channel.mode == "shared":
                out[agent]["channel"] = self._channel_obs.copy()
        return out
