"""The Gymnasium entry points of the registered ids: the other agents' policy by its registry name.

    import gymnasium, hydracollab_env
    env = gymnasium.make("hydracollab/V2XR-v1")                      # others: Where2comm at lambda 0.3
    env = gymnasium.make("hydracollab/V2XR-v1", ego="cav_0", others="fixed_gate",
                         others_params={"type": "lidar"}, flat=True, comm={"budget_bytes": 2e5})
    venv = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=8)    # the batched core, not 8 copies

Every keyword but ``others`` / ``others_params`` goes to
:class:`~hydracollab_env.envs.gymnasium_env.EgoEnv` (``ego``, ``flat``, ``render_mode``) or, as
config overrides, to the env (``scene={...}``, ``comm={...}``: ``parallel_env``'s ``**overrides``).
The ids live in ``hydracollab_env`` (registered on its import); the name lookup lives here, above
it, as the registry does.
"""

from __future__ import annotations

from baselines import make_for, policy_class
from hydracollab_env import GYMNASIUM_IDS, id_version
from hydracollab_env.envs.gymnasium_env import EgoEnv, EgoVectorEnv

DEFAULT_OTHERS = "where2comm"


def others_factory(name: str, params: dict | None):
    """A factory the ego envs call with their core: the registry policy `name` with `params` (a
    privileged one, which reads ground truth, is refused: the others must be deployable)."""
    if getattr(policy_class(name), "privileged", False):
        raise ValueError(f"others: {name!r} reads ground truth (privileged); choose a deployable policy")

    def build(core):
        return make_for(core, name, **(params or {}))

    return build


def check_id_scenario(scenario: str, id_scenario: str | None, version: int = 1) -> None:
    """A ``scenario=`` given to ``gymnasium.make`` must be the id's own (it would silently replace it);
    the error names the id of that scenario in the same world version."""
    if id_scenario is not None and scenario != id_scenario:
        ids = {s: g for g, s in GYMNASIUM_IDS.items() if id_version(g) == version}
        raise ValueError(f"scenario {scenario!r}: this id is the {id_scenario!r} preset's; use {ids.get(scenario)!r}")


def ego_env(
    scenario: str = "v2xr",
    others: str = DEFAULT_OTHERS,
    others_params: dict | None = None,
    id_scenario: str | None = None,
    **kwargs,
) -> EgoEnv:
    """``gymnasium.make``'s entry point: one scene, one ego (see :class:`EgoEnv`)."""
    check_id_scenario(scenario, id_scenario, kwargs.get("version", 1))
    return EgoEnv(scenario, others=others_factory(others, others_params), **kwargs)


def ego_vector_env(
    num_envs: int = 4,
    scenario: str = "v2xr",
    others: str = DEFAULT_OTHERS,
    others_params: dict | None = None,
    id_scenario: str | None = None,
    **kwargs,
) -> EgoVectorEnv:
    """``gymnasium.make_vec``'s entry point: `num_envs` scenes of the batched core (see :class:`EgoVectorEnv`)."""
    check_id_scenario(scenario, id_scenario, kwargs.get("version", 1))
    return EgoVectorEnv(num_envs, scenario, others=others_factory(others, others_params), **kwargs)
