"""hydracollab_env: adaptive collaborative perception as a multi-agent RL environment.

``parallel_env(scenario="v2xr", **overrides)`` returns a PettingZoo ParallelEnv
(:class:`~hydracollab_env.envs.pettingzoo_env.HydraCollabEnv`, whose docstring is the spec);
``env(...)`` the same as an AEC env; ``vector_env(...)`` / ``torchrl_env(...)`` B scenes of the
batched core; ``make_config(...)`` a validated config.

Layers, bottom up, in data-flow order (a module imports only its own layer or a lower one;
``tests/test_architecture.py`` reads this list, and each sub-package's docstring names its layer):

0. config, plugins, atomic, numba_cache, progress: the typed config, loading a user's plug-in, atomic file writes,
   numba's cache folder, progress bars
1. scenarios: the registered scenarios (the presets among them) and a scenario's validated config
2. world: the traffic scene and box geometry
3. sensing: sensors, the BEV splat, a frame's perception and a bank's stored perception
4. comm: comm geometry, delivery and bytes, channel, link, fusion, the two-stage exchange
5. decision: the observation and action layout, action parsing, the paper's mask rules
6. reward: metrics, scoring, a user's reward terms, reward credit
7. envs: the batched core, its frame sources and a frame's state, the PettingZoo and torchrl views, render
8. evaluation, bootstrap, experiments, hydracollab_v2, hydracollab_v1, hydracollab_v0: a policy run over a split,
   paired intervals over its episodes, what the study scripts share (a results row's names and frames, the
   fronts it is judged against); the versioned entry points (v0: an error naming v1); the entry points
"""

from __future__ import annotations

from importlib import metadata as _metadata
from pathlib import Path

from pettingzoo.utils import wrappers

from .numba_cache import configure as _configure_numba_cache

_configure_numba_cache(Path(__file__).parent)  # before any compiled kernel is defined

from .config import WORLD_VERSIONS, Config, ConfigError  # noqa: E402
from .envs.core import VectorEnv, vector_env  # noqa: E402
from .envs.pettingzoo_env import ActionError, HydraCollabAEC, HydraCollabEnv  # noqa: E402
from .scenarios import Scenario, make_config, on_register, plugin_names, registered  # noqa: E402

try:
    __version__ = _metadata.version("hydracollab")
except _metadata.PackageNotFoundError:  # a source tree on sys.path, never installed
    __version__ = "0+unknown"

# The -v1 ids and ``hydracollab_v1`` since 0.2.0 (fidelity II moved every result): 0.2.0's world, byte for
# byte; the -v2 ids and ``hydracollab_v2``: the persistent-error world of fidelity III (config.WORLD_VERSIONS).
# Gymnasium refuses a -v0 id with a DeprecatedEnv naming the -v1 one.
GYMNASIUM_IDS: dict[str, str] = {}  # Gymnasium id -> scenario name, every registered scenario's (plug-ins too)


def id_version(gid: str) -> int:
    """The world version of a Gymnasium id (its ``-vN`` suffix)."""
    return int(gid.rsplit("-v", 1)[1])


def _register_ids(name: str, gym_name: str | None, versions: tuple | None = None) -> None:
    """Register scenario `name`'s ids ``hydracollab/<gym_name>-vN`` of each world version with Gymnasium
    (none for a name with a colon: Gymnasium reads ``module:`` as a module to import)."""
    from gymnasium.envs.registration import register, registry

    gym_name = gym_name or (None if ":" in name else name)
    if gym_name is None:
        return
    for v in sorted(WORLD_VERSIONS) if versions is None else versions:
        gid = f"hydracollab/{gym_name}-v{v}"
        GYMNASIUM_IDS.setdefault(gid, name)
        if gid not in registry:
            register(
                id=gid,
                entry_point="baselines.gymnasium_envs:ego_env",
                vector_entry_point="baselines.gymnasium_envs:ego_vector_env",
                # a scenario= overriding the id's is refused; the id's version builds its world
                kwargs={"scenario": name, "id_scenario": name, "version": v},
            )


def register_gymnasium_ids() -> None:
    """Register every scenario's Gymnasium ids (:data:`GYMNASIUM_IDS`; done on import, and for each
    scenario registered later): ``gymnasium.make(id, **kwargs)`` gives a single-ego env,
    ``gymnasium.make_vec(id, num_envs=B)`` B scenes of the batched core (``envs/gymnasium_env.py``;
    entry points in ``baselines/gymnasium_envs.py``, which name the other agents' policy through the
    registry). An installed scenario plug-in's ids carry its entry point's name. Without a prior
    import: ``gymnasium.make("hydracollab_env:<id>")`` (Gymnasium >= 1.0 has no entry-point plug-in loader)."""
    for v in sorted(WORLD_VERSIONS):  # the -v1 ids of every scenario, then the -v2 ids
        for name, scenario in registered().items():
            _register_ids(name, scenario.gym_name, (v,))
    for name in plugin_names():
        _register_ids(name, None)


on_register(lambda name, scenario: _register_ids(name, scenario.gym_name))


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
    "Scenario",
    "VectorEnv",
    "env",
    "make_config",
    "parallel_env",
    "register_gymnasium_ids",
    "torchrl_env",
    "vector_env",
    "versioned_entry_points",
]
