"""Layer 5, decision: what an agent observes and how it acts (the observation and action
layout, action parsing), and the paper's mask rules over that view, which every policy and
the option credit call."""
