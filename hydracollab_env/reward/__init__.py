"""Layer 6, reward: detection AP (metrics), a frame's scores, rewards and infos (scoring), and
the reward credit (peer and option counterfactuals, the one value formula)."""
