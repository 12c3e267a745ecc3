"""The PettingZoo-style versioned entry point: ``from hydracollab_env import hydracollab_v1``.

    env = hydracollab_v1.parallel_env("v2xr")     # the ParallelEnv
    aec = hydracollab_v1.env("v2xr")              # the AEC env

The suffix is the environment's version (PettingZoo's convention: it moves whenever results change;
``metadata["name"]`` is ``"hydracollab_v1"``). v1 is 0.2.0's: the paper's masks keep every region they
mark and the fusion is a deployed detector's, so every number moved from v0's.
"""

from __future__ import annotations

from . import versioned_entry_points

VERSION = 1
parallel_env, env = versioned_entry_points(VERSION)
raw_env = parallel_env  # PettingZoo's name for the unwrapped env

__all__ = ["env", "parallel_env", "raw_env"]
