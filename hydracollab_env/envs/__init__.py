"""Layer 7, envs: the batched core of B scenes (core) with its frame sources and state, and its
views: the PettingZoo env (B = 1) and the torchrl env; rendering."""
