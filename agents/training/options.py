"""Option credit (``--credit options``, the default): every option of every slot judged per frame.

The env gives each option's counterfactual (``reward.option_credit``: the slot switched to one
type with its adaptive-mask cells at ``--threshold``, or to nothing, the other slots as
chosen); its value (:func:`option_values`) is the AP gain over nothing minus gamma times the
bytes it would send / byte_scale, and the gate's logits regress those values
(:class:`OptionValueLoss`; no critic): a contextual bandit with full information.
"""

from __future__ import annotations

import torch
from torch import nn

from agents.csa_gate import NEG
from agents.training.modules import GateLogits, choosable, obs_keys
from hydracollab_env.envs.torchrl_env import GROUP as G
from hydracollab_env.reward.credit import value


def option_values(info, gamma: float, byte_scale: float, team_size: int = 0) -> torch.Tensor:
    """(..., P, T + 1) value of each option of each slot: its counterfactual AP gain over "nothing"
    minus gamma * the bytes it would send / byte_scale (``reward.option_credit``). With the team
    reward (`team_size` A agents a scene) it is the option's share of the scene's summed rewards:
    the gain minus A * gamma * the bytes it adds / byte_scale, the bytes it adds being its air
    bytes on a shared channel (``option_air``: multicast) or the bytes it sends on independent links."""
    if not team_size:
        return value(info["option_gain"], info["option_bytes"], gamma, byte_scale)
    added = info["option_air"] if "option_air" in info.keys() else info["option_bytes"]
    return value(info["option_gain"], added, team_size * gamma, byte_scale)


class OptionValueLoss(nn.Module):
    """The gate's logits as option values: every option of every slot is judged on every frame
    (:func:`option_values`), so the gate regresses them, ``Q(o) ~ q_scale * logit(o)``, by mean
    squared error over the allowed options of the choosable slots (a contextual bandit with full
    information). Its top-1 is then the best option it expects; the soft gate of collection
    samples softmax(logits), i.e. a Boltzmann policy at temperature q_scale in AP units."""

    def __init__(self, logits: GateLogits, q_scale: float = 0.05):
        super().__init__()
        self.logits, self.q_scale = logits, float(q_scale)

    def forward(self, obs: list, values) -> dict:
        """obs: the OBS tensors (N, A, ...); values (N, A, P, T + 1) -> loss terms."""
        logits = self.logits(*obs)
        has = choosable(obs[2], obs[3], self.logits.gate.cfg.n_types)
        lg, q = logits[has], values[has]
        allowed = lg > NEG / 2
        err = (lg * self.q_scale - q)[allowed]
        return {
            "loss_objective": (err**2).mean() if err.numel() else logits.sum() * 0.0,
            "loss_critic": torch.zeros(()),
            "loss_entropy": torch.zeros(()),
        }


def check(args) -> None:
    """Frames are independent decisions: the discount must be 0."""
    if args.discount != 0:
        raise SystemExit("--credit options: frames are independent decisions, --discount must be 0")


def critic_outputs(n_peers: int) -> int:
    """The (unused) critic's values per agent: one."""
    return 1


def build(gate_logits: GateLogits, critic_net, actor, args) -> tuple:
    """(loss, None): :class:`OptionValueLoss` (no critic, no GAE)."""
    return OptionValueLoss(gate_logits), None


def update(learner, batch, args) -> tuple:
    """`args.epochs` epochs of :class:`OptionValueLoss` over minibatches -> (flat batch, loss stats)."""
    batch = batch.exclude(("next", G, "observation")).reshape(-1)
    cfg = learner.env.core.config.reward
    obs = [batch[k] for k in obs_keys(G, learner.link)]
    team = len(learner.env.core.possible_agents) if cfg.team else 0
    values = option_values(batch["next", G, "info"], cfg.gamma, cfg.byte_scale, team)
    return batch, learner.epochs(args, batch.numel(), lambda i: learner.loss([x[i] for x in obs], values[i]))
