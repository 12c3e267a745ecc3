"""The PettingZoo-style versioned entry point of the persistent-error world: ``hydracollab_v2``.

    env = hydracollab_v2.parallel_env("v2xr")     # the ParallelEnv (metadata["name"] "hydracollab_v2")
    aec = hydracollab_v2.env("v2xr")              # the AEC env

v2 (fidelity III) is the preset with ``config.WORLD_VERSIONS[2]`` laid over it: the errors that real
sensors make persist and show (a sender's pose drifts slowly, detection offsets correlate from frame
to frame, a blocked window blinds a sector for the episode and shows in the peers' sector return
counts). Any override still applies on top; ``hydracollab_v1`` keeps 0.2.0's world byte for byte.
"""

from __future__ import annotations

from . import versioned_entry_points

VERSION = 2
parallel_env, env = versioned_entry_points(VERSION)
raw_env = parallel_env  # PettingZoo's name for the unwrapped env

__all__ = ["env", "parallel_env", "raw_env"]
