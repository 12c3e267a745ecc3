"""A native torchrl env over the batched core: ``hydracollab_env.torchrl_env(scenario, num_envs=B, **overrides)``.

An ``EnvBase`` with ``batch_size=[B]`` whose tensors come straight from
:class:`~core.VectorEnv` (``torch.from_numpy`` of the copies it hands out every step: no
per-agent spec indexing, and no write into a returned TensorDict reaches the env). The keys are the layout of torchrl's
``PettingZooWrapper(group_map=ALL_IN_ONE_GROUP)`` on the PettingZoo env, so the same
actor and critic modules run on both:

- ``("agents", "observation", k)`` for k in own, peers, peer_mask, available, budget,
  shapes (B, A, ...) as the vector env's;
- ``("agents", "info", k)`` (B, A) float32 for every ``scoring.INFO_KEYS``, and (B, A, P) /
  (B, A, P, T + 1) for ``scoring.PEER_KEYS`` / ``OPTION_KEYS`` with ``reward.peer_credit`` /
  ``reward.option_credit``;
- ``("agents", "action", "request" | "regions")`` (B, A, P T) int8, (B, A, P, H, W) int64; with
  ``actions="options"`` one tensor ``("agents", "action")`` (B, A, P) int64, one option per peer
  slot (a ``Categorical`` spec of O options: torchrl's multi-agent recipes, a categorical
  policy per slot, run on it with no key surgery); with ``actions="joint"`` (B, A) int64, one
  index in [0, O^P) per agent (a ``Categorical`` of O^P: DQN's and other value-based recipes);
- ``("agents", "reward")`` (B, A, 1); ``done`` / ``terminated`` / ``truncated`` at the
  top (B, 1) and per agent (B, A, 1).

torchrl resets the sub-envs that are done (``_reset`` masks); the others carry on.
``set_seed(s)`` seeds the next full reset: sub-env b gets ``s + b``; ``snapshot()`` /
``restore(snap)`` carry the sub-envs' positions and generators to another process (not with
``channel.latency_frames > 0``: messages in flight are not carried, so both refuse), whose
next full reset continues there.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..decision.actions import action_array
from ..reward.scoring import info_keys, info_shape, zero_infos
from .core import VectorEnv

G = GROUP = "agents"  # the one TensorDict group of every agent (GROUP: its name for other modules)


class HydraCollabTorchEnv(EnvBase):
    """B scenes of one config as a torchrl env (see the module docstring)."""

    def __init__(
        self, scenario: str = "v2xr", num_envs: int = 4, seed: int | None = None, actions: str = "cells", **overrides
    ):
        self.core = VectorEnv(scenario, num_envs, autoreset=False, actions=actions, **overrides)
        b = self.core.num_envs
        super().__init__(batch_size=torch.Size([b]), device="cpu")
        self._seed = seed
        self._obs: dict | None = None
        self._restored: dict | None = None  # observations of a restore, handed out by the next full reset
        self._build_specs()

    @property
    def possible_agents(self) -> list:
        return self.core.possible_agents

    def _build_specs(self) -> None:
        c = self.core
        b, a, p = c.num_envs, c.n_agents, c.n_peers
        lead = (b, a)
        obs = spec_of(c.single_observation_space, lead)  # the layout's spaces (decision/layout.py)
        self._info_keys = info_keys(c.config)
        info = Composite(
            {k: Unbounded(lead + info_shape(c.config, k, p), dtype=torch.float32) for k in self._info_keys},
            shape=lead,
        )
        self.observation_spec = Composite({G: Composite(observation=obs, info=info, shape=lead)}, shape=(b,))
        action = spec_of(c.single_action_space, lead)
        self.action_spec = Composite({G: Composite(action=action, shape=lead)}, shape=(b,))
        self.reward_spec = Composite({G: Composite(reward=Unbounded(lead + (1,)), shape=lead)}, shape=(b,))
        flags = ("done", "terminated", "truncated")
        per_agent = Composite({k: Categorical(2, lead + (1,), dtype=torch.bool) for k in flags}, shape=lead)
        self.done_spec = Composite(
            {**{k: Categorical(2, (b, 1), dtype=torch.bool) for k in flags}, G: per_agent}, shape=(b,)
        )

    def snapshot(self) -> dict:
        """Where the sub-envs stand (:meth:`VectorEnv.snapshot`)."""
        return self.core.snapshot()

    def restore(self, snap: dict) -> None:
        """Continue from `snap`: the next full reset (a collector's first) starts there instead of drawing
        episodes, and a pending ``set_seed`` is dropped (the snapshot's generators replace it)."""
        self._restored = self.core.restore(snap)
        self._seed = None

    # -- EnvBase ------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            for key in ("_reset", (G, "_reset")):
                m = tensordict.get(key, None)
                if m is not None:
                    m = m.reshape(self.core.num_envs, -1).any(-1).numpy()
                    mask = m if mask is None else mask | m
        if self._restored is not None and (mask is None or mask.all()):  # until the first step
            self._obs = {k: v.copy() for k, v in self._restored.items()}
        elif self._obs is None or mask is None or mask.all():
            seed, self._seed = self._seed, None
            self._obs, _ = self.core.reset(seed=seed)
        else:  # the kept rows as the env last gave them (its own copy, not the tensors that went out)
            self._obs = self.core.reset_rows(list(np.nonzero(mask)[0]))
        zeros = zero_infos(self.core.config, (self.core.num_envs, self.core.n_agents), self.core.n_peers)
        done = np.zeros(self.core.num_envs, dtype=bool)
        return self._tensordict(self._obs, zeros, done, reward=None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._restored = None
        act = tensordict.get((G, "action"))
        core = self.core
        lead = (core.num_envs, core.n_agents)
        if core.actions == "options":  # the core's parser checks shapes, dtypes and ranges
            actions = action_array(act, "actions", lead + (core.n_peers,))
        elif core.actions == "joint":
            actions = action_array(act, "actions", lead)
        else:
            shape = {k: lead + sp.shape for k, sp in core.single_action_space.spaces.items()}
            actions = {k: action_array(act.get(k), f"actions[{k!r}]", shape[k]) for k in ("request", "regions")}
        obs, rewards, _, truncations, infos = self.core.step(actions)
        self._obs = obs
        return self._tensordict(obs, infos, truncations[:, 0], reward=rewards)

    def _tensordict(self, obs: dict, infos: dict, done: np.ndarray, reward: np.ndarray | None) -> TensorDictBase:
        b, a = self.core.num_envs, self.core.n_agents
        top = torch.from_numpy(done.reshape(b, 1).copy())
        agent_done = top.unsqueeze(1).expand(b, a, 1).clone()
        lead = (b, a)
        agents = TensorDict(
            {
                "observation": TensorDict({k: torch.from_numpy(v) for k, v in obs.items()}, batch_size=lead),
                "info": TensorDict(
                    {k: torch.from_numpy(np.asarray(infos[k], dtype=np.float32)) for k in self._info_keys},
                    batch_size=lead,
                ),
                "done": agent_done,
                "truncated": agent_done.clone(),
                "terminated": torch.zeros(b, a, 1, dtype=torch.bool),
            },
            batch_size=lead,
        )
        if reward is not None:
            agents["reward"] = torch.from_numpy(np.asarray(reward, dtype=np.float32)).unsqueeze(-1)
        data = {G: agents, "done": top, "truncated": top.clone(), "terminated": torch.zeros(b, 1, dtype=torch.bool)}
        return TensorDict(data, batch_size=self.batch_size)


def spec_of(space: spaces.Space, lead: tuple):
    """The torchrl spec of one agent's gymnasium `space` (a Dict of Box, MultiBinary, MultiDiscrete)
    with leading dims `lead`: Bounded float32, Binary int8, Categorical int64 (a Discrete: shape `lead`)."""
    if isinstance(space, spaces.Dict):
        return Composite({k: spec_of(s, lead) for k, s in space.spaces.items()}, shape=lead)
    shape = lead + tuple(space.shape)
    if isinstance(space, spaces.Box):
        low, high = float(np.min(space.low)), float(np.max(space.high))
        return Bounded(low, high, shape, dtype=torch.float32)
    if isinstance(space, spaces.MultiBinary):
        return Binary(shape[-1], shape, dtype=torch.int8)
    if isinstance(space, spaces.MultiDiscrete):
        return Categorical(int(np.max(space.nvec)), shape, dtype=torch.int64)
    if isinstance(space, spaces.Discrete):  # actions="joint": one index per agent
        return Categorical(int(space.n), shape, dtype=torch.int64)
    raise TypeError(f"torchrl_env: no spec for the space {space}")


def torchrl_env(
    scenario: str = "v2xr", num_envs: int = 4, seed: int | None = None, actions: str = "cells", **overrides
) -> HydraCollabTorchEnv:
    """A torchrl env of `num_envs` scenes of a preset (nested per-section overrides); `actions`:
    ``"cells"``, ``"options"`` (one option per peer slot) or ``"joint"`` (one index over them)."""
    return HydraCollabTorchEnv(scenario, num_envs, seed=seed, actions=actions, **overrides)
