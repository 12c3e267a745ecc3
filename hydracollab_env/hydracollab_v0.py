"""0.1.0's environment name: importing it is an error naming the current one (PettingZoo's convention:
the suffix moves whenever results change, so numbers published with v0 are not v1's)."""

raise ImportError(
    "hydracollab_v0 was 0.1.0's environment; since 0.2.0 (fidelity II moved every result) it is "
    "hydracollab_v1: from hydracollab_env import hydracollab_v1"
)
