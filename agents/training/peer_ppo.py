"""Peer credit (``--credit peer``): PPO with one decision per peer slot.

Every slot's choice has its own log-prob ratio and advantage; its reward is the env's
leave-one-out ``peer_gain`` (``reward.peer_credit``) minus gamma times the bytes that slot
sent / byte_scale (:func:`peer_rewards`); the critic has one value per slot. Frames are
independent (discount 0), so the advantage is r - V(s).
"""

from __future__ import annotations

import torch
from torch import distributions as D
from torch import nn

from agents.training.modules import Critic, GateLogits, choosable, obs_keys
from hydracollab_env.envs.torchrl_env import GROUP as G
from hydracollab_env.reward.credit import value


def peer_rewards(info, gamma: float, byte_scale: float) -> torch.Tensor:
    """(..., P) per-slot reward: the leave-one-out AP gain minus gamma * that slot's bytes / byte_scale."""
    return value(info["peer_gain"], info["peer_bytes"], gamma, byte_scale)


class PeerPPOLoss(nn.Module):
    """Clipped PPO over per-slot decisions. Frames are independent (discount 0), so a slot's
    advantage is its reward (:func:`peer_rewards`) minus the critic's value for that slot
    (``Critic(outputs=P)``), normalised over the minibatch's choosable slots; the ratio is that
    slot's own log-prob ratio. Slots without a choice (dead, or no type) are left out."""

    def __init__(self, logits: GateLogits, critic: Critic, clip: float, entropy_coeff: float):
        super().__init__()
        self.logits, self.critic = logits, critic
        self.clip, self.entropy_coeff = float(clip), float(entropy_coeff)

    def log_prob(self, obs: list, choice: torch.Tensor) -> torch.Tensor:
        """(..., A, P) log-prob of each slot's choice under the current gate."""
        return D.Categorical(logits=self.logits(*obs)).log_prob(choice)

    def forward(self, obs: list, choice, old_log_prob, reward) -> dict:
        """obs: the OBS tensors (N, A, ...); choice, old_log_prob, reward (N, A, P) -> loss terms."""
        dist = D.Categorical(logits=self.logits(*obs))
        has = choosable(obs[2], obs[3], self.logits.gate.cfg.n_types)
        v = self.critic(*obs)
        adv = (reward - v.detach())[has]
        adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6) if adv.numel() > 1 else adv
        ratio = torch.exp(dist.log_prob(choice)[has] - old_log_prob[has])
        clipped = torch.clamp(ratio, 1 - self.clip, 1 + self.clip)
        entropy = dist.entropy()[has].mean()
        return {
            "loss_objective": -torch.minimum(ratio * adv, clipped * adv).mean(),
            "loss_critic": ((v - reward) ** 2)[has].mean(),
            "loss_entropy": -self.entropy_coeff * entropy,
            "entropy": entropy.detach(),
        }


def check(args) -> None:
    """Refuse what peer credit cannot do (a SystemExit naming the flags)."""
    if args.channel == "shared" or args.team:
        raise SystemExit("--credit peer: its leave-one-out is per receiver; use --credit options or agent")
    if args.discount != 0:
        raise SystemExit("--credit peer: frames are independent decisions, --discount must be 0")


def critic_outputs(n_peers: int) -> int:
    """The critic's values per agent: one per peer slot."""
    return n_peers


def build(gate_logits: GateLogits, critic_net, actor, args) -> tuple:
    """(loss, None): :class:`PeerPPOLoss` (no GAE)."""
    return PeerPPOLoss(gate_logits, critic_net, args.clip, args.entropy), None


def update(learner, batch, args) -> tuple:
    """`args.epochs` epochs of :class:`PeerPPOLoss` over minibatches -> (flat batch, loss stats)."""
    batch = batch.exclude(("next", G, "observation")).reshape(-1)
    cfg = learner.env.core.config.reward
    obs = [batch[k] for k in obs_keys(G, learner.link)]
    choice = batch[G, "choice"]
    reward = peer_rewards(batch["next", G, "info"], cfg.gamma, cfg.byte_scale)
    with torch.no_grad():  # the collecting gate's per-slot log-probs (its parameters are unchanged so far)
        old = learner.loss.log_prob(obs, choice)
    return batch, learner.epochs(
        args, batch.numel(), lambda i: learner.loss([x[i] for x in obs], choice[i], old[i], reward[i])
    )
