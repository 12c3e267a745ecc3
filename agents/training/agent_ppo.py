"""Agent credit (``--credit agent``): one reward per agent for all its slots, torchrl's PPO.

The reward is AP - gamma * bytes / byte_scale minus the agent's own-sensor AP
(``reward.baseline = "local"``); torchrl's ``ClipPPOLoss`` and ``GAE`` over each env's time axis.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from agents.training.modules import obs_keys
from hydracollab_env.envs.torchrl_env import GROUP as G


def check(args) -> None:
    """Any discount goes (GAE runs along each env's time axis)."""


def critic_outputs(n_peers: int) -> int:
    """The critic's values per agent: one."""
    return 1


def build(gate_logits, critic_net, actor, args) -> tuple:
    """(ClipPPOLoss over the actor and a critic module, its GAE), keys in the env's agents group."""
    critic = TensorDictModule(critic_net, in_keys=obs_keys(G), out_keys=[(G, "state_value")])
    gae = GAE(gamma=args.discount, lmbda=args.lmbda, value_network=critic)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=args.clip, entropy_coeff=args.entropy, normalize_advantage=True)
    keys = dict(
        action=(G, "choice"),
        sample_log_prob=(G, "choice_log_prob"),
        value=(G, "state_value"),
        reward=(G, "reward"),
        done=(G, "done"),
        terminated=(G, "terminated"),
        advantage=(G, "advantage"),
        value_target=(G, "value_target"),
    )
    loss.set_keys(**keys)
    gae.set_keys(**{k: v for k, v in keys.items() if k not in ("action", "sample_log_prob")})
    return loss, gae


def update(learner, batch, args) -> tuple:
    """GAE, then `args.epochs` PPO epochs over minibatches -> (flat batch, per-minibatch loss stats)."""
    with torch.no_grad():
        learner.gae(batch)  # (envs, steps): advantages along each env's time axis
    # the loss reads this frame's maps only: no minibatch copies of the next frame's
    batch = batch.exclude(("next", G, "observation")).reshape(-1)
    return batch, learner.epochs(args, batch.numel(), lambda i: learner.loss(batch[i]))
