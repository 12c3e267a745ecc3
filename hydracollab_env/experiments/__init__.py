"""Layer 8, experiments: what every study script shares, so that no script imports another: how a
results row names its point (:mod:`.rows`) and the accuracy / bandwidth fronts it is judged against
(:mod:`.fronts`). The command lines in ``scripts/`` are built over it."""
