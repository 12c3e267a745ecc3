"""The torchrl pieces of training: the batched choice -> action equals the per-sample Policy code."""

import numpy as np
import torch

import hydracollab_env as hc
from agents.policy import env_action
from agents.training import ChoiceToEnvAction


def test_choice_to_env_action_equals_env_action_sample_by_sample(small_overrides):
    venv = hc.vector_env("v2xr", num_envs=3, **small_overrides)
    obs, _ = venv.reset(seed=0)
    n_b, n_a, p, t = 3, venv.n_agents, venv.n_peers, venv.n_types
    choice = torch.from_numpy(np.random.default_rng(0).integers(0, t + 1, (n_b, n_a, p)))
    module = ChoiceToEnvAction(0.3)
    module.chunk = 4  # several chunks, one of them partial
    tensors = [torch.from_numpy(obs[k]) for k in ("own", "peers", "peer_mask", "available")]
    req, reg = module(*tensors, choice)
    assert req.shape == (n_b, n_a, p * t) and reg.shape == (n_b, n_a, p) + venv.grid_shape
    for b in range(n_b):
        for a in range(n_a):
            one = {k: v[b, a] for k, v in obs.items()}
            onehot = np.eye(t + 1, dtype=bool)[choice[b, a].numpy()]
            want = env_action(one, onehot, 0.3)
            assert np.array_equal(req[b, a].numpy(), want["request"])
            assert np.array_equal(reg[b, a].numpy(), want["regions"])
