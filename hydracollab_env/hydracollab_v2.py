"""The PettingZoo-style versioned entry point of the persistent-error world: ``hydracollab_v2``.

    env = hydracollab_v2.parallel_env("v2xr")     # the ParallelEnv (metadata["name"] "hydracollab_v2")
    aec = hydracollab_v2.env("v2xr")              # the AEC env

v2 (fidelity III) is the preset with ``config.WORLD_VERSIONS[2]`` laid over it: the errors that real
sensors make persist and show (a sender's pose drifts slowly, detection offsets correlate from frame
to frame, a blocked window blinds a sector for the episode and shows in the peers' sector return
counts). Any override still applies on top; ``hydracollab_v1`` keeps 0.2.0's world byte for byte.
"""

from __future__ import annotations

from . import env as _env
from . import parallel_env as _parallel_env

VERSION = 2


def _versioned(kwargs: dict) -> dict:
    if kwargs.get("version", VERSION) != VERSION:
        raise ValueError(f"hydracollab_v{VERSION}: version={kwargs['version']!r} is another world; use hydracollab_env")
    return {**kwargs, "version": VERSION}


def parallel_env(scenario: str = "v2xr", **kwargs):
    """The v2 ParallelEnv (``hydracollab_env.parallel_env`` with ``version=2``)."""
    return _parallel_env(scenario, **_versioned(kwargs))


def env(scenario: str = "v2xr", **kwargs):
    """The v2 AEC env."""
    return _env(scenario, **_versioned(kwargs))


raw_env = parallel_env  # PettingZoo's name for the unwrapped env

__all__ = ["env", "parallel_env", "raw_env"]
