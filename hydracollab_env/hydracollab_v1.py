"""The PettingZoo-style versioned entry point: ``from hydracollab_env import hydracollab_v1``.

    env = hydracollab_v1.parallel_env("v2xr")     # the ParallelEnv
    aec = hydracollab_v1.env("v2xr")              # the AEC env

The suffix is the environment's version (PettingZoo's convention: it moves whenever results change;
``metadata["name"]`` is ``"hydracollab_v1"``). v1 is 0.2.0's: the paper's masks keep every region they
mark and the fusion is a deployed detector's, so every number moved from v0's.
"""

from __future__ import annotations

from . import env as _env
from . import parallel_env as _parallel_env

VERSION = 1


def _versioned(kwargs: dict) -> dict:
    if kwargs.get("version", VERSION) != VERSION:
        raise ValueError(f"hydracollab_v{VERSION}: version={kwargs['version']!r} is another world; use hydracollab_env")
    return {**kwargs, "version": VERSION}


def parallel_env(scenario: str = "v2xr", **kwargs):
    """The v1 ParallelEnv (``hydracollab_env.parallel_env`` with ``version=1``)."""
    return _parallel_env(scenario, **_versioned(kwargs))


def env(scenario: str = "v2xr", **kwargs):
    """The v1 AEC env."""
    return _env(scenario, **_versioned(kwargs))


raw_env = parallel_env  # PettingZoo's name for the unwrapped env

__all__ = ["env", "parallel_env", "raw_env"]
