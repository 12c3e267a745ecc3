"""Layer 6, reward: detection AP (metrics), a frame's scores, rewards and infos (scoring), a user's
reward terms (terms), and the reward credit (peer and option counterfactuals, the one value formula)."""
