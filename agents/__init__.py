"""Learned policies: the paper's CSA gate (``csa_gate``), its Policy wrapper and torchrl training.

``agents.policy`` registers ``csa_gate`` with the baselines registry.
"""
