"""The batched core: B independent scenes of one configuration stepping together, arrays (B, A, ...).

``vector_env(scenario, num_envs=B, **overrides)`` returns a :class:`VectorEnv`; it is the one
implementation of the env. The PettingZoo env (:mod:`pettingzoo_env`) is its B = 1 view and the
torchrl env (:mod:`torchrl_env`) its tensor view. The core owns every scene's state (frame
source and generator, steps, previous channel load, messages in flight), reset and auto-reset,
and the one step order (:meth:`VectorEnv.step_parsed`):

validate (:mod:`~hydracollab_env.decision.actions`) -> the two-stage exchange of all B x A
agents in one pass, with the reward credit's counterfactual rows (:mod:`~hydracollab_env.comm.exchange`,
:mod:`~hydracollab_env.reward.credit`) -> score, one AP pass (:mod:`~hydracollab_env.reward.scoring`)
-> advance every scene (:mod:`frames`: replay or live, one scene bank and one memo) -> observe
(:mod:`~hydracollab_env.decision.layout`).

Spaces (``single_observation_space`` / ``single_action_space`` are one agent's, as in
the PettingZoo env; ``observation_space`` / ``action_space`` the batch's):

- observations: ``own`` (B, A, T, H, W), ``peers`` (B, A, P, T, H, W), ``peer_mask``
  (B, A, P), ``available`` (B, A, (P + 1) T), ``budget`` (B, A, 1);
- actions: ``request`` (B, A, P T) in {0, 1}, ``regions`` (B, A, P, H, W) in {0, 1, 2}; with
  ``actions="options"`` one array (B, A, P) of option indices in [0, O), one option per peer slot
  (:func:`~hydracollab_env.decision.options.option_action_space`: ``reward.option_set``, the
  adaptive masks at ``reward.option_threshold``), turned into the cells by
  :func:`~hydracollab_env.decision.options.slot_actions` on the observation the agents acted on;
  with ``actions="joint"`` one array (B, A) of joint indices in [0, O^P), each the slots' options
  as digits in base O (:func:`~hydracollab_env.decision.options.joint_to_options`);
- rewards, terminations, truncations (B, A); ``infos[key]`` (B, A) for every key of
  ``scoring.INFO_KEYS``, (B, A, P) for ``scoring.PEER_KEYS`` with ``reward.peer_credit``.

Auto-reset (Gymnasium's same-step style): a sub-env that reaches ``episode.max_cycles``
is truncated, its next episode starts at once (drawn from its own seeded generator, as
a single env's ``reset()`` would), the returned observation is that episode's first,
and ``infos["final_observation"]`` (arrays like the observations) holds the frame it
ended on where ``infos["_final"]`` (B,) is True.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..comm.exchange import exchange, make_round
from ..comm.fusion import fusion_of
from ..comm.geometry import CommGeometry
from ..comm.link import SenderMemory, completed, frame_link, in_flight, merge_links
from ..config import Config
from ..decision import layout
from ..decision.actions import ActionParser
from ..decision.options import (
    check_action_mode,
    joint_action_space,
    joint_to_options,
    n_options,
    option_action_space,
    slot_actions,
)
from ..reward.credit import credit, credit_rows
from ..reward.scoring import BatchScores, score_batch, zero_infos
from ..reward.terms import user_terms
from ..scenarios import checked_config, make_config
from ..sensing.bev import Splats
from ..sensing.perception import FramePerception
from ..world.scene import Frame
from .dataset_pool import dataset_table
from .frame_state import FrameState
from .frames import ReplayStore, check_count, check_episode, check_seed, frame_source


def batched(space: spaces.Space, lead: tuple) -> spaces.Space:
    """`space` (Box, MultiBinary, MultiDiscrete, Discrete or a Dict of them) with leading dims `lead`."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({k: batched(s, lead) for k, s in space.spaces.items()})
    if isinstance(space, spaces.Box):
        return spaces.Box(
            np.broadcast_to(space.low, lead + space.shape),
            np.broadcast_to(space.high, lead + space.shape),
            dtype=space.dtype,
        )
    if isinstance(space, spaces.MultiBinary):
        return spaces.MultiBinary(lead + tuple(np.atleast_1d(space.n)))
    if isinstance(space, spaces.MultiDiscrete):
        return spaces.MultiDiscrete(np.broadcast_to(space.nvec, lead + space.nvec.shape).copy())
    if isinstance(space, spaces.Discrete):
        return spaces.MultiDiscrete(np.full(lead, space.n, dtype=np.int64))
    raise TypeError(f"batched: unsupported space {space}")


class VectorEnv:
    """B scenes x A agents of one config (see the module docstring for the spaces)."""

    def __init__(
        self,
        scenario: str = "v2xr",
        num_envs: int = 4,
        config: Config | None = None,
        autoreset: bool = True,
        actions: str = "cells",
        **overrides,
    ):
        num_envs = check_count(num_envs, "vector_env num_envs")
        if config is not None and overrides:
            raise ValueError("vector_env: pass either config= or overrides, not both")
        config = make_config(scenario, **overrides) if config is None else checked_config(config)
        user_terms(config)  # a user's reward term or fusion that cannot load or be counted fails here
        fusion_of(config)
        self.config = config
        self.num_envs = int(num_envs)
        self.autoreset = bool(autoreset)  # False: the caller resets ended sub-envs (reset_envs), as torchrl does
        self.possible_agents = list(config.agents.names)
        self.n_agents = len(self.possible_agents)
        self.n_peers, self.n_types, h, w = layout.dims(config)
        self.grid_shape = (h, w)
        self.single_observation_space = layout.observation_space(config)
        self.actions = check_action_mode(actions)
        cells = self.actions == "cells"
        self.single_action_space = {"cells": layout.action_space, "options": option_action_space,
                                    "joint": joint_action_space}[self.actions](config)  # fmt: skip
        self.n_options = None if cells else n_options(config.reward.option_set, self.n_types)
        self.n_joint = int(self.single_action_space.n) if self.actions == "joint" else None
        self.obs: dict | None = None  # the observations the agents act on next (B, A, ...)
        lead = (self.num_envs, self.n_agents)
        self.observation_space = batched(self.single_observation_space, lead)
        self.action_space = batched(self.single_action_space, lead)
        self._actions = ActionParser(self.n_peers, self.n_types, self.grid_shape, {})
        store = ReplayStore(config) if config.scene.mode == "replay" else None
        self.sources = [frame_source(config, store) for _ in range(self.num_envs)]
        self.rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self.states: list[FrameState | None] = [None] * self.num_envs
        self.steps = np.zeros(self.num_envs, dtype=np.int64)  # steps into each sub-env's episode
        self.loads = np.zeros(self.num_envs)  # each sub-env's previous channel load (shared mode)
        self.inflight = [in_flight(config) for _ in range(self.num_envs)]  # messages in flight (link.py)
        self.memory: list = [None] * self.num_envs  # each scene's senders' previous frame (link.SenderMemory)
        self._dataset_table = None  # see dataset_table
        self.last_detections: list = []  # B x A x (K, 6) fused boxes in each agent's grid, of the last step
        self.last_gt: list = []  # B x A x (M, 5) the ground truth they were scored on
        self.last_deliveries: list = []  # B x A x Delivery of the last step

    @property
    def unwrapped(self) -> "VectorEnv":
        return self

    def last_by_agent(self, b: int) -> tuple[dict, dict, dict]:
        """Scene b's last step by agent name: (fused detections (K, 6) centred in its grid, the
        ground truth (M, 5) it was scored on, its Delivery); empty dicts before the first step."""
        if not self.last_detections:
            return {}, {}, {}
        names = self.possible_agents
        return (
            dict(zip(names, self.last_detections[b])),
            dict(zip(names, self.last_gt[b])),
            dict(zip(names, self.last_deliveries[b])),
        )

    @property
    def dataset_table(self):
        """The reference pool's :class:`~hydracollab_env.reward.dataset_value.MarginalTable` with
        ``reward.ap_value = "dataset"`` (built on first use, :mod:`dataset_pool`), else None."""
        if self.config.reward.ap_value != "dataset":
            return None
        if self._dataset_table is None:
            self._dataset_table = dataset_table(self.config)
        return self._dataset_table

    @property
    def n_episodes(self) -> int:
        return self.sources[0].n_episodes

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | list | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Every sub-env: seed b is ``seed + b`` (or ``seed[b]``); ``options={"episode": k or [k_b]}``."""
        envs = list(range(self.num_envs))
        peers = self._peer_buffer()
        self.reset_envs(envs, self.scene_seeds(seed), self.scene_episodes((options or {}).get("episode")), peers)
        zeros = zero_infos(self.config, (self.num_envs, self.n_agents), self.n_peers)
        self.observations(peers)
        return self.handout(), zeros

    def scene_seeds(self, seed) -> list | None:
        """A reset's seed per scene: ``seed + b`` for an int, the list as given (None: that scene is not
        reseeded), or None; anything else (a float, a string, a negative seed) is a ValueError."""
        if seed is None:
            return None
        if np.ndim(seed) == 0:
            return [check_seed(seed, "vector_env reset seed") + b for b in range(self.num_envs)]
        if isinstance(seed, (str, bytes)) or len(seed) != self.num_envs:
            raise ValueError(f"vector_env reset seed: expected an int or {self.num_envs} seeds, got {seed!r}")
        return [check_seed(s, f"vector_env reset seed[{b}]") for b, s in enumerate(seed)]

    def scene_episodes(self, episodes) -> list | None:
        """A reset's ``options['episode']`` per scene: one index for all, the list as given, or None."""
        if episodes is not None and np.ndim(episodes) == 0:
            episodes = [episodes] * self.num_envs
        if episodes is not None and len(episodes) != self.num_envs:
            raise ValueError(f"vector_env reset options['episode']: expected {self.num_envs} episodes, got {episodes}")
        return episodes

    def reset_envs(self, envs: list, seeds: list | None = None, episodes: list | None = None, peers=None) -> None:
        """Start the next episode of the listed sub-envs (seeds / episodes: one per listed env, or None);
        their peer maps go into rows of `peers` (B, A, P, T, H, W) when given. A bad episode index is
        an error before any sub-env changes."""
        for n, k in enumerate(episodes if episodes is not None else []):
            try:
                check_episode(k, self.n_episodes)
            except ValueError as exc:
                raise ValueError(f"vector_env reset: episode {k!r} of sub-env {envs[n]}: {exc}") from None
        for n, b in enumerate(envs):
            if seeds is not None and seeds[n] is not None:
                self.rngs[b] = np.random.default_rng(seeds[n])
            self.sources[b].maps_out = None if peers is None else peers[b]
            self.states[b] = self.sources[b].start(None if episodes is None else episodes[n], self.rngs[b])
            self.steps[b] = 0
            self.loads[b] = 0.0
            self.inflight[b].clear()
            self.memory[b] = None

    def step(self, actions: dict) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One frame of every sub-env; see the module docstring for shapes and auto-reset."""
        if self.states[0] is None:
            raise RuntimeError("vector_env step() before reset()")
        cfg = self.config
        ended = np.nonzero(self.steps >= cfg.episode.max_cycles)[0]
        if len(ended):
            raise RuntimeError(
                f"vector_env step(): sub-env(s) {list(ended)} ended their episode; reset_envs them first"
            )
        if self.actions == "options":
            option = self._actions.parse_options_batch(actions, self.num_envs, self.possible_agents, self.n_options)
            request, regions = self.option_cells(option)
        elif self.actions == "joint":
            joint = self._actions.parse_joint_batch(actions, self.num_envs, self.possible_agents, self.n_joint)
            request, regions = self.option_cells(joint_to_options(joint, self.n_options, self.n_peers))
        else:
            request, regions = self._actions.parse_batch(actions, self.num_envs, self.possible_agents)
        scores, done = self._advance(request, regions)
        infos = dict(scores.infos)
        infos["_final"] = done.copy()
        if done.any() and self.autoreset:
            ended = list(np.nonzero(done)[0])
            final = {k: np.zeros_like(v) for k, v in self.obs.items()}
            for k in final:
                final[k][ended] = self.obs[k][ended]
            infos["final_observation"] = final
            self._reset_rows(ended)
        truncations = np.repeat(done[:, None], self.n_agents, axis=1)
        return self.handout(), scores.rewards, np.zeros_like(truncations), truncations, infos

    def step_parsed(self, request: np.ndarray, regions: np.ndarray) -> tuple[dict, BatchScores, np.ndarray]:
        """The step order of every scene from checked actions: request (B, A, P, T) bool, regions
        (B, A, P, H, W) int -> (the next frame's observations (a copy: :meth:`handout`), the scores,
        done (B,)); no auto-reset."""
        scores, done = self._advance(request, regions)
        return self.handout(), scores, done

    def _advance(self, request: np.ndarray, regions: np.ndarray) -> tuple[BatchScores, np.ndarray]:
        """:meth:`step_parsed`'s work: exchange, score, advance; the next observations go to ``self.obs``."""
        cfg = self.config
        with_maps = cfg.comm.budget_bytes is not None or cfg.reward.option_credit or cfg.channel.mode == "shared"
        perc, geo = merge_scenes(self.states, with_maps=with_maps)  # one pass over B x A
        n_a = self.n_agents
        request = request.reshape((-1,) + request.shape[2:])
        regions = regions.reshape((-1,) + regions.shape[2:])
        links = [frame_link(s.perception, cfg, q, m) for s, q, m in zip(self.states, self.inflight, self.memory)]
        rnd = make_round(perc, geo, cfg, scene_size=n_a, link=merge_links([lk for lk, _ in links], n_a))
        plan = credit_rows(rnd, request, regions)  # the reward credit's counterfactual rows
        x = exchange(rnd, request, regions, plan.rows)
        without, options = credit(rnd, plan, x)
        if cfg.channel.latency_frames:
            for b, (_, made) in enumerate(links):
                outputs = x.outputs[b * n_a : (b + 1) * n_a]
                self.inflight[b].append(completed(made, outputs, cfg, self.memory[b]))
                self.memory[b] = SenderMemory(self.states[b].perception.detections, outputs)
        fused = [x.fused[b * n_a : (b + 1) * n_a] for b in range(self.num_envs)]
        deliveries = [x.deliveries[b * n_a : (b + 1) * n_a] for b in range(self.num_envs)]
        channel = None if x.air_bytes is None else (x.air_bytes, x.channel_load)
        scores = score_batch(self.states, fused, deliveries, cfg, without, options, channel, self.dataset_table)
        if channel is not None:
            self.loads = np.minimum(1.0, x.channel_load)
        self.last_detections, self.last_gt = scores.detections, [list(s.ground_truth) for s in self.states]
        self.last_deliveries = deliveries
        self.steps += 1
        done = self.steps >= cfg.episode.max_cycles
        peers = self._peer_buffer()
        for b, source in enumerate(self.sources):
            source.maps_out = peers[b]
            self.states[b] = source.advance()
        self.observations(peers)
        return scores, done

    def option_cells(self, option: np.ndarray, obs: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Checked options (..., P) int -> (request (..., P, T) bool, regions (..., P, H, W) int64) on `obs`
        (leading dims ``...``; default the current observations, (B, A, ...)) by ``slot_actions`` with the
        config's option set and lambda."""
        r = self.config.reward
        return slot_actions(self.obs if obs is None else obs, option, r.option_set, r.option_threshold)

    def reset_rows(self, envs: list) -> dict:
        """Start the next episode of the listed sub-envs (drawn from their own generators); the other
        rows stay -> the observations the agents act on (a copy: :meth:`handout`)."""
        self._reset_rows(envs)
        return self.handout()

    def handout(self) -> dict:
        """A copy of the current observations (B, A, ...), what every front end hands out: the env keeps
        ``self.obs`` (and the peer maps its frame states read) to itself, so no write into anything it
        returned changes a later step."""
        return {k: v.copy() for k, v in self.obs.items()}

    def _reset_rows(self, envs: list) -> None:
        """The listed sub-envs' next episodes, their rows of ``self.obs`` (peer maps included) rewritten in place."""
        self.reset_envs(envs, peers=self.obs["peers"])
        self._write_rows(self.obs, envs)

    def snapshot(self) -> dict:
        """Where every sub-env stands (episode, frame, steps, generator state): JSON-able, for
        :meth:`restore` to continue exactly here in another process (a resumed training run). With
        ``channel.latency_frames > 0`` the messages in flight (feature entries and outputs of earlier
        frames, made from earlier actions) would not be carried, so a restore could not continue
        exactly: the snapshot is refused."""
        self._refuse_with_latency("snapshot")
        return {
            "episodes": [int(s.episode) for s in self.states],
            "frames": [int(s.frame.index) for s in self.states],
            "steps": [int(x) for x in self.steps],
            "rngs": [r.bit_generator.state for r in self.rngs],
            "loads": [float(x) for x in self.loads],
        }

    def restore(self, snap: dict) -> dict:
        """Put every sub-env where `snap` (:meth:`snapshot`) says -> the observations there, as reset gives
        (refused with latency, as :meth:`snapshot` is)."""
        self._refuse_with_latency("restore")
        if len(snap["episodes"]) != self.num_envs:
            raise ValueError(
                f"vector_env restore: a snapshot of {len(snap['episodes'])} sub-envs, this has {self.num_envs}"
            )
        peers = self._peer_buffer()
        for b, source in enumerate(self.sources):
            rng = np.random.default_rng()
            rng.bit_generator.state = snap["rngs"][b]
            self.rngs[b] = rng
            source.maps_out = peers[b]
            self.states[b] = source.resume(snap["episodes"][b], snap["frames"][b])
            self.steps[b] = snap["steps"][b]
            self.loads[b] = snap.get("loads", [0.0] * self.num_envs)[b]
        self.observations(peers)
        return self.handout()

    def close(self) -> None:
        pass

    def _refuse_with_latency(self, what: str) -> None:
        """A ValueError for a snapshot / restore while messages are in flight (``latency_frames > 0``)."""
        k = self.config.channel.latency_frames
        if k > 0:
            raise ValueError(
                f"vector_env {what}: channel.latency_frames = {k} keeps messages in flight that a snapshot "
                "cannot carry (a restore would not continue exactly); snapshots need latency_frames = 0"
            )

    # -- internals ----------------------------------------------------------
    def _peer_buffer(self) -> np.ndarray:
        p, t, h, w = layout.dims(self.config)
        return np.empty((self.num_envs, self.n_agents, p, t, h, w), dtype=np.float32)

    def observations(self, peers: np.ndarray) -> dict:
        """Fresh (B, A, ...) observation arrays of the current states, kept as ``self.obs`` (the env's own:
        hand out :meth:`handout`); `peers` (B, A, P, T, H, W) already holds their peer maps
        (``reset_envs`` / ``step`` write them there)."""
        obs = layout.empty_observations(self.config, (self.num_envs, self.n_agents), peers)
        self._write_rows(obs, range(self.num_envs))
        self.obs = obs
        return obs

    def _write_rows(self, obs: dict, envs) -> None:
        """Fill the listed sub-envs' rows of `obs` from their current states (peer maps and budget excepted)."""
        for b in envs:
            age = min(int(self.steps[b]), self.config.channel.latency_frames)  # frame 0's messages at first
            perc = self.states[b].perception
            state = self.states[b]  # its reports and free space: computed once a frame, memoised with it
            layout.write_observations(
                obs, b, perc, state.geometry, self.loads[b], age, state.reports, self.config, state.free_space
            )


def merge_scenes(states: list, with_maps: bool) -> tuple[FramePerception, CommGeometry]:
    """B scenes' frame states as one scene of B x A agents (agent b A + a; each receiver's peer slots
    stay within its own scene), for one exchange pass over all of them: the perception's grids,
    splat entries, types and own boxes, the frame's boxes and own vehicles, and the comm geometry
    (dense peer maps and own confidence maps only `with_maps`: a budget's trim and the option
    counterfactuals' masks read them). What the exchange does not
    read (raw detections, sensor tables, confidence maps) is left out (None)."""
    if len(states) == 1:  # one scene is its own merge (what the exchange reads is all there)
        return states[0].perception, states[0].geometry
    percs, geos = [s.perception for s in states], [s.geometry for s in states]
    n_a = len(percs[0].grids)
    n_boxes = np.cumsum([0] + [len(p.frame.boxes) for p in percs])
    own = [np.where(p.frame.agent_vehicle >= 0, p.frame.agent_vehicle + n_boxes[b], -1) for b, p in enumerate(percs)]
    frame = Frame(
        index=-1,
        episode_seed=-1,
        boxes=np.concatenate([p.frame.boxes for p in percs]),
        heights=np.concatenate([p.frame.heights for p in percs]),
        is_truck=np.concatenate([p.frame.is_truck for p in percs]),
        agent_pose=np.concatenate([p.frame.agent_pose for p in percs]),
        agent_vehicle=np.concatenate(own),
    )
    splats = Splats.concat([p.splats for p in percs])
    perc = FramePerception(
        frame=frame,
        grids=[g for p in percs for g in p.grids],
        detections=None,
        splats=splats,
        entry_agent=np.concatenate([p.entry_agent + b * n_a for b, p in enumerate(percs)]),
        entry_sensor=np.concatenate([p.entry_sensor for p in percs]),
        has_sensor=None,
        type_available=np.concatenate([p.type_available for p in percs]),
        type_confidence=np.concatenate([p.type_confidence for p in percs]) if with_maps else None,
        local_boxes=[x for p in percs for x in p.local_boxes],
    )
    geo = CommGeometry(
        slots=[[j + b * n_a for j in row] for b, g in enumerate(geos) for row in g.slots],
        live=np.concatenate([g.live for g in geos]),
        inside=np.concatenate([g.inside for g in geos]),
        premap=np.concatenate([g.premap for g in geos]),
        window=np.concatenate([g.window for g in geos]),
        shift=np.concatenate([g.shift for g in geos]),
        own_maps=None,
        peer_conf=np.concatenate([g.peer_conf for g in geos]) if with_maps else None,
    )
    return perc, geo


def vector_env(scenario: str = "v2xr", num_envs: int = 4, actions: str = "cells", **overrides) -> VectorEnv:
    """`num_envs` scenes of a preset with nested per-section overrides, stepped together; `actions`:
    ``"cells"`` (every cell's code), ``"options"`` (one option per peer slot) or ``"joint"`` (one index
    over every slot's options, :func:`~hydracollab_env.decision.options.joint_to_options`)."""
    return VectorEnv(scenario, num_envs, actions=actions, **overrides)
