"""Learned policies: the paper's CSA gate (``csa_gate``), its Policy wrapper and torchrl training.

``baselines``' registry names ``csa_gate`` as the entry point ``agents.policy:CSAGatePolicy``;
the shipped gates are package data under ``agents/checkpoints/<preset>/``.
"""
