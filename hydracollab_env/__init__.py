"""hydracollab_env: adaptive collaborative perception as a multi-agent RL environment.

``parallel_env(scenario="v2xr", **overrides)`` returns a PettingZoo ParallelEnv
(:class:`~hydracollab_env.envs.pettingzoo_env.HydraCollabEnv`, whose docstring is the spec);
``env(...)`` the same as an AEC env; ``vector_env(...)`` / ``torchrl_env(...)`` B scenes of the
batched core; ``make_config(...)`` a validated config.

Layers, bottom up, in data-flow order (a module imports only its own layer or a lower one;
``tests/test_architecture.py`` reads this list, and each sub-package's docstring names its layer):

0. config, atomic, numba_cache, progress: the typed config, atomic file writes, numba's cache folder, progress bars
1. world: the traffic scene and box geometry
2. sensing: sensors, the BEV splat, a frame's perception and a bank's stored perception
3. comm: comm geometry, delivery and bytes, channel, link, fusion, the two-stage exchange
4. decision: the observation and action layout, action parsing, the paper's mask rules
5. reward: metrics, a frame's action-independent state, scoring, reward credit
6. envs: the batched core, its frame sources, the PettingZoo and torchrl views, render
7. evaluation, bootstrap, hydracollab_v2, hydracollab_v1, hydracollab_v0: a policy run over a split, paired
   intervals over its episodes; the versioned entry points (v0: an error naming v1); the entry points
"""

from __future__ import annotations

from importlib import metadata as _metadata
from pathlib import Path

from pettingzoo.utils import wrappers

from .numba_cache import configure as _configure_numba_cache

_configure_numba_cache(Path(__file__).parent)  # before any compiled kernel is defined

from .config import Config, ConfigError, make_config  # noqa: E402
from .envs.core import VectorEnv, vector_env  # noqa: E402
from .envs.pettingzoo_env import ActionError, HydraCollabAEC, HydraCollabEnv  # noqa: E402

try:
    __version__ = _metadata.version("hydracollab")
except _metadata.PackageNotFoundError:  # a source tree on sys.path, never installed
    __version__ = "0+unknown"

# The -v1 ids and ``hydracollab_v1`` since 0.2.0 (fidelity II moved every result): 0.2.0's world, byte for
# byte; the -v2 ids and ``hydracollab_v2``: the persistent-error world of fidelity III (config.WORLD_VERSIONS).
# Gymnasium refuses a -v0 id with a DeprecatedEnv naming the -v1 one.
_ID_NAMES = {"v2xr": "V2XR", "v2x_radar": "V2XRadar", "uav": "UAV", "v2xr_dense": "V2XRDense"}
GYMNASIUM_IDS = {f"hydracollab/{name}-v{v}": scenario for v in (1, 2) for scenario, name in _ID_NAMES.items()}


def id_version(gid: str) -> int:
    """The world version of a Gymnasium id (its ``-vN`` suffix)."""
    return int(gid.rsplit("-v", 1)[1])


def register_gymnasium_ids() -> None:
    """Register :data:`GYMNASIUM_IDS` with Gymnasium (done on import): ``gymnasium.make(id, **kwargs)``
    gives a single-ego env, ``gymnasium.make_vec(id, num_envs=B)`` B scenes of the batched core
    (``envs/gymnasium_env.py``; entry points in ``baselines/gymnasium_envs.py``, which name the other
    agents' policy through the registry). Without a prior import: ``gymnasium.make("hydracollab_env:<id>")``
    (Gymnasium >= 1.0 has no entry-point plug-in loader)."""
    from gymnasium.envs.registration import register, registry

    for gid, scenario in GYMNASIUM_IDS.items():
        if gid not in registry:
            register(
                id=gid,
                entry_point="baselines.gymnasium_envs:ego_env",
                vector_entry_point="baselines.gymnasium_envs:ego_vector_env",
                # a scenario= overriding the id's is refused; the id's version builds its world
                kwargs={"scenario": scenario, "id_scenario": scenario, "version": id_version(gid)},
            )


register_gymnasium_ids()


def torchrl_env(
    scenario: str = "v2xr", num_envs: int = 4, seed: int | None = None, actions: str = "cells", **overrides
):
    """A native torchrl env of `num_envs` scenes (``envs.torchrl_env.HydraCollabTorchEnv``; imports torch);
    ``actions="options"``: one option per peer slot instead of every cell's code."""
    from .envs.torchrl_env import torchrl_env as make

    return make(scenario, num_envs, seed=seed, actions=actions, **overrides)


def parallel_env(
    scenario: str = "v2xr",
    render_mode: str | None = None,
    max_cycles: int | None = None,
    actions: str = "cells",
    flat: bool | str = False,
    **overrides,
) -> HydraCollabEnv:
    """The ParallelEnv of a scenario preset with nested per-section overrides; ``actions="options"``
    (one option per peer slot), ``flat=True`` (Box observation, flat action) or ``flat="action"``."""
    return HydraCollabEnv(
        scenario, render_mode=render_mode, max_cycles=max_cycles, actions=actions, flat=flat, **overrides
    )


def env(scenario: str = "v2xr", render_mode: str | None = None, max_cycles: int | None = None, **overrides):
    """The same environment through PettingZoo's AEC API (``parallel_to_aec``; each agent's action is
    checked when it is given: :class:`~hydracollab_env.envs.pettingzoo_env.HydraCollabAEC`)."""
    aec = HydraCollabAEC(parallel_env(scenario, render_mode=render_mode, max_cycles=max_cycles, **overrides))
    return wrappers.OrderEnforcingWrapper(aec)


def versioned_entry_points(version: int) -> tuple:
    """``(parallel_env, env)`` of world `version` (the ``hydracollab_vN`` modules): the two entry points
    above with ``version=N``; another version passed to them is a ValueError."""

    def fixed(kwargs: dict) -> dict:
        if kwargs.get("version", version) != version:
            raise ValueError(
                f"hydracollab_v{version}: version={kwargs['version']!r} is another world; use hydracollab_env"
            )
        return {**kwargs, "version": version}

    def versioned_parallel_env(scenario: str = "v2xr", **kwargs) -> HydraCollabEnv:
        return parallel_env(scenario, **fixed(kwargs))

    def versioned_env(scenario: str = "v2xr", **kwargs):
        return env(scenario, **fixed(kwargs))

    versioned_parallel_env.__doc__ = (
        f"The v{version} ParallelEnv (``hydracollab_env.parallel_env`` with ``version={version}``)."
    )
    versioned_env.__doc__ = f"The v{version} AEC env (``hydracollab_env.env`` with ``version={version}``)."
    return versioned_parallel_env, versioned_env


__all__ = [
    "GYMNASIUM_IDS",
    "__version__",
    "ActionError",
    "Config",
    "ConfigError",
    "HydraCollabEnv",
    "VectorEnv",
    "env",
    "make_config",
    "parallel_env",
    "register_gymnasium_ids",
    "torchrl_env",
    "vector_env",
    "versioned_entry_points",
]
