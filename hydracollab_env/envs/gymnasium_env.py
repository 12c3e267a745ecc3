"""Gymnasium views of the batched core: in each scene one learner-controlled agent, the ego.

:class:`EgoVectorEnv` (``gymnasium.make_vec(id, num_envs=B)``) runs B scenes of the core at once;
:class:`EgoEnv` (``gymnasium.make(id)``) is its B = 1 case. The ids (``hydracollab/V2XR-v1``,
``hydracollab/V2XRadar-v1``, ``hydracollab/UAV-v1``) are registered when ``hydracollab_env`` is
imported; their entry points (``baselines/gymnasium_envs.py``) resolve the other agents' policy
by its registry name.

- The ego: ``ego="cav_0"`` (fixed), or ``None`` (default): drawn per episode, uniformly over the
  agents, from the scene's own seeded generator.
- Every other agent acts by ``others``: a policy object with ``act_batch`` (a batch of
  observations (B, A, ...) -> actions (B, A, ...)) or ``act`` (one dict per agent), or a factory
  that makes one from the core; it is applied to all agents, and the ego's rows are then replaced
  by the learner's action. A deterministic ``others`` (the default, Where2comm) makes the B scenes
  exactly B single envs.
- Spaces: the ego's (``decision/layout.py``), or with ``flat=True`` a Box observation and a
  MultiDiscrete action (:func:`~hydracollab_env.decision.layout.flat_observation_space`,
  :func:`~hydracollab_env.decision.layout.flat_action_space`: request bits, then region codes).
  ``actions="joint"``: one Discrete (O^P), the same options as one index (DQN and other value-based methods);
  ``actions="options"``: the ego's action is one option per peer slot, MultiDiscrete (P,)
  (:func:`~hydracollab_env.decision.options.option_action_space`; its cells by ``slot_actions`` at
  ``reward.option_set`` / ``reward.option_threshold``), whatever ``flat`` says of the observation.
- Reward: the ego's (with ``reward.team`` the scene's team reward); ``info``: the ego's info keys
  (floats; (P,) / (P, T + 1) arrays for the credit keys) and ``ego`` (its agent index).
- Termination never happens; truncation after ``episode.max_cycles`` steps. The vector env
  auto-resets in the same step (Gymnasium's ``AutoresetMode.SAME_STEP``): ``infos["final_obs"]``
  holds the ended episodes' last observations, ``infos["final_info"]`` their infos.
- Seeding: ``reset(seed=s)`` seeds scene b with ``s + b`` (its episode draw, its ego draw) and resets
  ``others`` with ``s``; without a seed every generator carries on.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode

from ..decision import layout
from ..decision.actions import ActionError, action_array
from ..decision.options import (
    allowed_options,
    check_action_mode,
    joint_action_mask,
    joint_action_space,
    joint_to_options,
    n_options,
    option_action_space,
)
from ..reward.scoring import info_keys, one_info
from .core import VectorEnv


class _EgoScenes:
    """The ego of each of B scenes, the others' policy, and the step that combines their actions."""

    def __init__(self, core: VectorEnv, others, ego: str | None, flat: bool, actions: str = "cells", single=False):
        if callable(others) and not (hasattr(others, "act_batch") or hasattr(others, "act")):
            others = others(core)  # a factory of the policy, given the core (its config and shapes)
        if not (hasattr(others, "act_batch") or hasattr(others, "act")):
            raise TypeError(f"others: expected a policy (act_batch or act), got {type(others).__name__}")
        if getattr(others, "privileged", False):
            raise ValueError(f"others: {getattr(others, 'name', others)!r} reads ground truth; choose a deployable one")
        names = core.possible_agents
        if ego is not None and ego not in names:
            raise ValueError(f"ego: expected None or one of {names}, got {ego!r}")
        layout.check_flat(flat, (False, True))
        self.core, self.others, self.flat = core, others, bool(flat)
        self.single = int(single)  # 1: one scene (EgoEnv) whose errors name the unbatched shapes
        self.joint = check_action_mode(actions) == "joint"
        self.options = actions in ("options", "joint")  # a joint index is its slots' options
        self.fixed = None if ego is None else names.index(ego)
        self.ego = np.zeros(core.num_envs, dtype=np.int64)
        self.rngs = [np.random.default_rng() for _ in range(core.num_envs)]
        self.obs: dict | None = None  # the core's current observations (B, A, ...)
        others.reset(seed=None)
        self.keys = info_keys(core.config)
        cfg = core.config
        self.observation_space = layout.flat_observation_space(cfg) if flat else layout.observation_space(cfg)
        self.n_options = n_options(cfg.reward.option_set, core.n_types)  # O, for the options and joint actions
        if self.options:
            self.action_space = joint_action_space(cfg) if self.joint else option_action_space(cfg)
        else:
            self.action_space = layout.flat_action_space(cfg) if flat else layout.action_space(cfg)

    def draw(self, envs) -> None:
        """Each listed scene's ego for its new episode."""
        for b in envs:
            self.ego[b] = self.fixed if self.fixed is not None else self.rngs[b].integers(self.core.n_agents)

    def reset(self, seed, episode) -> tuple[dict, dict]:
        """Every scene's next episode (`seed` / `episode`: as the core's reset takes them, or None) ->
        (ego obs, ego infos)."""
        seeds, episodes = self.core.scene_seeds(seed), self.core.scene_episodes(episode)
        if seeds is not None:  # a scene's seed None: its ego generator carries on
            self.rngs = [r if s is None else np.random.default_rng([int(s), 1]) for r, s in zip(self.rngs, seeds)]
            self.others.reset(seed=None if seeds[0] is None else int(seeds[0]))  # apart from the core's stream
        self.obs, infos = self.core.reset(seed=seeds, options=None if episodes is None else {"episode": episodes})
        self.draw(range(self.core.num_envs))
        return self.view(self.obs), self.ego_infos(infos)

    def checked(self, action) -> tuple[np.ndarray, np.ndarray]:
        """The egos' actions (leading dim B; Dict, or flat with ``flat``) through the parser ``parallel_env``
        uses (:class:`~hydracollab_env.decision.actions.ActionParser`): keys, shapes, integer dtype and ranges
        checked before any cast -> request (B, P, T) bool, regions (B, P, H, W) int8; else an ActionError.
        Options (B, P) become their cells on the egos' observations."""
        if self.options:
            b, p = self.core.num_envs, self.core.n_peers
            shape = (b,) if self.joint else (b, p)  # a joint index per ego, or its slots' options
            given = action_array(action, "action", shape)
            if given.shape != shape:  # exactly: a (B, 1, P) action is not a (B, P) one
                what = "a joint index" if self.joint else "options"
                raise ActionError(
                    f"action: expected {what} of shape {shape[self.single :]}, got {given.shape[self.single :]}"
                )
            if self.joint:
                joint = self.core._actions.parse_joint_batch(given[:, None], b, ["ego"], int(self.action_space.n))
                option = joint_to_options(joint[:, 0], self.n_options, p)
            else:
                option = self.core._actions.parse_options_batch(given[:, None], b, ["ego"], self.n_options)[:, 0]
            rows = np.arange(b)
            return self.core.option_cells(option, {k: v[rows, self.ego] for k, v in self.obs.items()})
        if self.flat:  # views in the action's own dtype: the parser refuses a float one
            shape = (self.core.num_envs, *self.action_space.shape)
            flat = action_array(action, "flat action", shape)
            if flat.shape != shape:
                raise ActionError(
                    f"flat action: expected shape {shape[self.single :]}, got {flat.shape[self.single :]}"
                )
            action = layout.unflatten_action(flat, self.core.config)
        if not isinstance(action, Mapping) or set(action) != {"request", "regions"}:
            got = sorted(action) if isinstance(action, Mapping) else type(action).__name__
            raise ActionError(f"action: expected a dict with exactly the keys ['regions', 'request'], got {got}")
        shape = {k: (self.core.num_envs, *sp.shape) for k, sp in self.core.single_action_space.spaces.items()}
        ego = {k: action_array(v, f"action[{k!r}]", shape.get(k, ())) for k, v in action.items()}
        ego = {
            k: a[:, None] if a.ndim else a for k, a in ego.items()
        }  # (B, 1 ego, ...); a scalar fails the shape check
        request, regions = self.core._actions.parse_batch(ego, self.core.num_envs, ["ego"])
        return request[:, 0], regions[:, 0]

    def step(self, action) -> tuple:
        """The ego's action per scene (batched: leading dim B) -> the core's step, ego rows out."""
        ego_request, ego_regions = self.checked(action)  # before anything is cast or any state changes
        joint = self.others_actions(self.obs)
        rows = np.arange(self.core.num_envs)
        request = np.array(joint["request"], dtype=np.int8)
        regions = np.array(joint["regions"], dtype=np.int64)
        request[rows, self.ego] = ego_request.reshape(request[rows, self.ego].shape)
        regions[rows, self.ego] = ego_regions
        obs, rewards, terms, truncs, infos = self.core.step({"request": request, "regions": regions})
        scored = (rewards[rows, self.ego], terms[rows, self.ego], truncs[rows, self.ego])
        ego_infos = self.ego_infos(infos)  # of the egos that acted
        final = None
        if "final_observation" in infos:
            ended = list(np.nonzero(infos["_final"])[0])
            final = (ended, self.view(infos["final_observation"]))
            self.draw(ended)  # the new episodes' egos, for the auto-reset observations
        self.obs = obs
        return (self.view(obs),) + scored, ego_infos, final

    def others_actions(self, obs: dict) -> dict:
        """Every agent's action by the others' policy, (B, A, ...)."""
        if hasattr(self.others, "act_batch"):
            return self.others.act_batch(obs)
        names = self.core.possible_agents
        per_scene = []
        for b in range(self.core.num_envs):
            acts = self.others.act({a: {k: v[b, i] for k, v in obs.items()} for i, a in enumerate(names)})
            per_scene.append(acts)
        return {k: np.stack([np.stack([s[a][k] for a in names]) for s in per_scene]) for k in ("request", "regions")}

    def view(self, obs: dict):
        """The egos' rows of batched observations (B, ...), flat when asked."""
        rows = np.arange(self.core.num_envs)
        mine = {k: v[rows, self.ego] for k, v in obs.items()}
        return layout.flatten_observation(mine, self.core.config) if self.flat else mine

    def ego_infos(self, infos: dict) -> dict:
        """The egos' info entries, (B, ...) per key, and ``ego`` (B,)."""
        rows = np.arange(self.core.num_envs)
        out = {k: np.asarray(infos[k])[rows, self.ego] for k in self.keys}
        out["ego"] = self.ego.copy()
        return out


class EgoVectorEnv(gymnasium.vector.VectorEnv):
    """B scenes of the core, one ego each, as a Gymnasium vector env (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 4,
        scenario: str = "v2xr",
        others=None,
        ego: str | None = None,
        flat: bool = False,
        max_episode_steps: int | None = None,
        actions: str = "cells",
        **overrides,
    ):
        if max_episode_steps is not None:  # make_vec passes the spec's; the config's episode length rules
            overrides["episode"] = {**overrides.get("episode", {}), "max_cycles": int(max_episode_steps)}
        self.core = VectorEnv(scenario, num_envs, autoreset=True, **overrides)
        self.scenes = _EgoScenes(self.core, others, ego, flat, actions)
        self.num_envs = self.core.num_envs
        self.single_observation_space = self.scenes.observation_space
        self.single_action_space = self.scenes.action_space
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        obs, infos = self.scenes.reset(seed, (options or {}).get("episode"))
        return obs, self._with_masks(infos)

    def step(self, actions):
        (obs, rewards, terms, truncs), infos, final = self.scenes.step(actions)
        infos = self._with_masks(infos)
        if final is not None:
            ended, last = final
            final_obs = np.full(self.num_envs, None, dtype=object)
            for b in ended:
                final_obs[b] = last[b] if self.scenes.flat else {k: v[b] for k, v in last.items()}
            infos["final_obs"] = final_obs
            infos["_final_obs"] = np.isin(np.arange(self.num_envs), ended)
            infos["final_info"] = {k: v for k, v in infos.items() if not k.startswith(("_", "final"))}
            infos["_final_info"] = infos["_final_obs"].copy()
        return obs, rewards.astype(np.float64), terms.astype(bool), truncs.astype(bool), infos

    def _with_masks(self, infos: dict) -> dict:
        """Gymnasium's vector info layout: every key with its ``_key`` mask (every scene has every key)."""
        out = dict(infos)
        for k in list(infos):
            out[f"_{k}"] = np.ones(self.num_envs, dtype=bool)
        return out


class EgoEnv(gymnasium.Env):
    """One scene of the core, one ego, as a Gymnasium env: the B = 1 case of :class:`EgoVectorEnv`."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str = "v2xr",
        others=None,
        ego: str | None = None,
        flat: bool = False,
        render_mode: str | None = None,
        actions: str = "cells",
        **overrides,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.core = VectorEnv(scenario, 1, autoreset=False, **overrides)
        self.scenes = _EgoScenes(self.core, others, ego, flat, actions, single=True)
        self.observation_space = self.scenes.observation_space
        self.action_space = self.scenes.action_space
        self.render_mode = render_mode
        self._done = True

    @property
    def ego(self) -> str:
        """The ego of the current episode (an agent name)."""
        return self.core.possible_agents[int(self.scenes.ego[0])]

    def action_masks(self) -> np.ndarray:
        """The ego's allowed actions now (sb3-contrib's ``MaskablePPO`` convention): with
        ``actions="options"`` (P * O,) bool, slot by slot (a MultiDiscrete's masks concatenated); with
        ``actions="joint"`` (O^P,) bool (:func:`~hydracollab_env.decision.options.joint_action_mask`). The
        cells action has no mask (every code is allowed)."""
        if not self.scenes.options:
            raise ValueError('action_masks: only with actions="options" or "joint" (every cells action is allowed)')
        if self.scenes.obs is None:
            raise RuntimeError("action_masks() before reset()")
        ego = int(self.scenes.ego[0])
        obs = {k: v[0, ego] for k, v in self.scenes.obs.items()}
        allowed = allowed_options(obs, self.core.config.reward.option_set)  # (P, O)
        return joint_action_mask(allowed) if self.scenes.joint else allowed.reshape(-1)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.scenes.reset(seed, (options or {}).get("episode"))
        self._done = False
        return self._one(obs), one_info(infos, (0,))

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if self.scenes.options or self.scenes.flat:
            batched = action_array(action, "action", self.action_space.shape)[None]
        elif isinstance(action, Mapping):
            shape = {k: sp.shape for k, sp in self.scenes.core.single_action_space.spaces.items()}
            batched = {k: action_array(v, f"action[{k!r}]", shape.get(k, ()))[None] for k, v in action.items()}
        else:
            raise ActionError(f"action: expected a dict with keys ['regions', 'request'], got {type(action).__name__}")
        (obs, rewards, terms, truncs), infos, _ = self.scenes.step(batched)
        self._done = bool(truncs[0] or terms[0])
        return self._one(obs), float(rewards[0]), bool(terms[0]), bool(truncs[0]), one_info(infos, (0,))

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        return render_frame(self._scene_view(), int(self.scenes.ego[0]))

    def _scene_view(self):
        """What :func:`render.render_frame` reads of an env, for this env's one scene."""
        det, gt, deliveries = self.core.last_by_agent(0)
        names = self.core.possible_agents
        return SimpleNamespace(
            frame_state=self.core.states[0], config=self.core.config, possible_agents=names,
            grid_shape=self.core.grid_shape, last_detections=det, last_gt=gt, last_deliveries=deliveries,
        )  # fmt: skip

    def _one(self, obs):
        return obs[0] if self.scenes.flat else {k: v[0] for k, v in obs.items()}
