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

``actions="options"``: the compact action instead, MultiDiscrete (P,) with one option per peer
slot (:mod:`~hydracollab_env.decision.options`: with ``reward.option_set = "types"`` a type on
the adaptive masks at ``reward.option_threshold``, or nothing; ``"modes"`` also dense Where2comm
cells and late boxes only), turned into the request and cells above by ``slot_actions``.
``flat=True``: a Box observation and a MultiDiscrete action
(:func:`~hydracollab_env.decision.layout.flat_observation_space`, ``flat_action_space``);
``flat="action"``: the Dict observation with the flat action (SB3's ``MultiInputPolicy``). The
options action is flat already.

Grids are world-axis aligned (x along the highway); cell (r, c) of agent i's grid is
world ``x = (ix0 + c + 0.5) * cell``, ``y = (iy0 + r + 0.5) * cell`` metres.

Reward of agent i for the frame it acted on (named terms, all in ``info``):
``reward_ap = ap`` (per-frame AP at ``reward.iou``, or with ``config.metric ==
"distance"`` the per-frame mean AP at 0.5 / 1 / 2 / 4 m centre distance; see
:mod:`metrics` for the no-ground-truth rule), ``reward_baseline = -ap_local`` when ``reward.baseline ==
"local"`` else 0, ``reward_bytes = -gamma * bytes / byte_scale``;
reward = their sum. ``bytes`` are delivered bytes (intermediate + late) received
from collaborators this frame, per :mod:`~hydracollab_env.comm.delivery`. With ``reward.team`` every agent gets the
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

This env is the B = 1 view of the batched core (:class:`~hydracollab_env.envs.core.VectorEnv`,
``env.core``): per-agent dicts in, the core's arrays split per agent out. The core owns the
scene's state, reset and the step order: validate (:mod:`~hydracollab_env.decision.actions`) ->
the two-stage exchange (:mod:`~hydracollab_env.comm.exchange`: intermediate features, every
agent's fusion O_j, late boxes of the O_j, merge; the reward credit's counterfactual rows in
the same order) -> score (:mod:`~hydracollab_env.reward.scoring`) -> advance (:mod:`frames`:
replay or live, with the replay memo). The spaces and the observation builders are
:mod:`~hydracollab_env.decision.layout`'s.

Speed: in replay a frame's perception (sensing, detections, confidence maps, own boxes) is
computed once per scene bank and stored beside it (:mod:`~hydracollab_env.sensing.perception_store`),
and the rest of its action-independent state (own boxes' AP, grid geometry) is memoised per
(episode, frame), ``scene.replay_cache_frames`` frames at most; results are identical with or
without either. The per-frame kernels are compiled with numba
(cached next to the sources after the first run's ~10 s of compiling).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..config import Config, checked_config, make_config
from ..decision import layout
from ..decision.actions import ActionError, ActionParser, action_array
from ..reward.frame_state import FrameState
from ..reward.scoring import INFO_KEYS, one_info, zero_infos
from ..world.scene import Frame
from .core import VectorEnv
from .frames import FrameSource, check_episode

__all__ = ["INFO_KEYS", "ActionError", "HydraCollabEnv"]


class HydraCollabEnv(ParallelEnv):
    metadata = {"name": "hydracollab_v0", "render_modes": ["rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(
        self,
        scenario: str = "v2xr",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        config: Config | None = None,
        actions: str = "cells",
        flat: bool | str = False,
        **overrides,
    ):
        if flat not in (False, True, "action"):
            raise ValueError(f"flat: expected False, True or 'action', got {flat!r}")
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
        self.core = VectorEnv(config=config, num_envs=1, autoreset=False, actions=actions)  # the one implementation
        self.config = config
        self.actions, self.flat = self.core.actions, flat
        self.render_mode = render_mode
        self.possible_agents = list(self.core.possible_agents)
        self.agents: list[str] = []
        self.last_request: np.ndarray | None = None  # the last step's checked requests (A, P, T) bool
        self.n_peers, self.n_types = self.core.n_peers, self.core.n_types
        self.grid_shape = self.core.grid_shape
        self.max_frame_bytes = layout.max_frame_bytes(config)
        obs_space = layout.flat_observation_space(config) if flat is True else self.core.single_observation_space
        flat_cells = flat and self.actions == "cells"
        act_space = layout.flat_action_space(config) if flat_cells else self.core.single_action_space
        self._obs_spaces = {a: copy.deepcopy(obs_space) for a in self.possible_agents}
        self._act_spaces = {a: copy.deepcopy(act_space) for a in self.possible_agents}
        cell_spaces = (
            {a: self.core.single_action_space for a in self.possible_agents} if flat_cells else self._act_spaces
        )
        self._actions = ActionParser(self.n_peers, self.n_types, self.grid_shape, cell_spaces)

    # -- spaces -------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[agent]

    # -- state --------------------------------------------------------------
    @property
    def state(self) -> FrameState | None:
        """The current frame's action-independent state (read-only); None before reset.

        (PettingZoo's optional global-state method ``state()`` is not provided: the name is this.)"""
        return self.core.states[0]

    @property
    def frame(self) -> Frame | None:
        """The current frame (ground truth and agent poses, world frame); None before reset."""
        return None if self.state is None else self.state.frame

    @property
    def n_episodes(self) -> int:
        """Episodes in the configured split (the bank's size, also live mode's seed pool for `options`)."""
        return self.core.n_episodes

    @property
    def source(self) -> FrameSource:
        """Where the frames come from (replay with its memo, or live)."""
        return self.core.sources[0]

    @property
    def last_detections(self) -> dict:
        """agent -> (K, 6) fused boxes of the last step centred in its grid (world frame); for dataset-level AP."""
        return self.core.last_by_agent(0)[0]

    @property
    def last_gt(self) -> dict:
        """agent -> (M, 5) ground-truth boxes the last step scored it on."""
        return self.core.last_by_agent(0)[1]

    @property
    def last_deliveries(self) -> dict:
        """agent -> :class:`~hydracollab_env.comm.delivery.Delivery` of the last step."""
        return self.core.last_by_agent(0)[2]

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options: expected a dict or None, got {type(options).__name__} {options!r}")
        # only "episode" is read (other keys are ignored); a bad one fails here, before anything changes
        episode = check_episode((options or {}).get("episode"), self.n_episodes)
        obs, _ = self.core.reset(seed=seed, options=None if episode is None else {"episode": episode})
        self.core.last_detections, self.core.last_gt, self.core.last_deliveries = [], [], []
        self.agents = list(self.possible_agents)
        zeros = zero_infos(self.config, (1, len(self.agents)), self.n_peers)
        infos = {a: one_info(zeros, (0, i)) for i, a in enumerate(self.agents)}
        return self._split(obs), infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        request, regions = self._parse(actions)
        self.last_request = request  # (A, P, T) bool as checked, in agent order: what evaluate() books
        obs, scores, done = self.core.step_parsed(request[None], regions[None])
        rewards = {a: float(scores.rewards[0, i]) for i, a in enumerate(self.agents)}
        infos = {a: one_info(scores.infos, (0, i)) for i, a in enumerate(self.agents)}
        terminations = {a: False for a in self.agents}
        truncations = {a: bool(done[0]) for a in self.agents}
        if done[0]:
            self.agents = []
        return self._split(obs), rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        return render_frame(self)

    def close(self) -> None:
        pass

    # -- internals ----------------------------------------------------------
    def _parse(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Every live agent's action (this env's action space), checked before any state changes ->
        request (A, P, T) bool, regions (A, P, H, W) int."""
        if self.actions == "options":
            option = self._actions.parse_options(
                actions, self.agents, self.core.n_options, self._act_spaces[self.agents[0]]
            )
            request, regions = self.core.option_cells(option[None])
            return request[0], regions[0]
        if self.flat:
            shape = self._act_spaces[self.agents[0]].shape
            if isinstance(actions, Mapping):  # keys and shapes first; the parser checks values and dtypes
                bad = [a for a in actions if a in self.agents and np.shape(actions[a]) != shape]
                if bad:
                    got = np.shape(actions[bad[0]])
                    raise ActionError(f"action[{bad[0]!r}]: expected a flat action of shape {shape}, got {got}")
                actions = {
                    a: layout.unflatten_action(action_array(v, f"action[{a!r}]", shape), self.config)
                    if a in self.agents else v
                    for a, v in actions.items()
                }  # fmt: skip
        return self._actions.parse(actions, self.agents)

    def _split(self, obs: dict) -> dict:
        """The core's (1, A, ...) observation arrays as one dict per agent (views: fresh every frame);
        flat (N,) per agent with ``flat=True``."""
        if self.flat is True:
            flat = layout.flatten_observation(obs, self.config)[0]
            return {a: flat[i] for i, a in enumerate(self.possible_agents)}
        return {a: {k: v[0, i] for k, v in obs.items()} for i, a in enumerate(self.possible_agents)}
