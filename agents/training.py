"""torchrl pieces that train the CSA gate with PPO (used by ``scripts/train.py``).

- ``GateLogits``: the gate over the env's (batch, agents) layout;
- ``PeerChoices``: the soft gate, one categorical over {types, nothing} per peer
  (log-prob and entropy summed over peers);
- ``ChoiceToEnvAction``: the chosen types -> the env's (request, regions) with the
  adaptive masks (``agents.policy.env_action``, the Policy's own code);
- ``Critic``: a value per agent (or, with ``outputs=P``, per peer slot); ``mappo`` also
  sees the mean of all agents' encodings, ``ippo`` only its own;
- ``PeerPPOLoss``: PPO with per-peer credit: each slot's choice has its own log-prob
  ratio and advantage, from the env's leave-one-out ``peer_gain`` minus the bytes that
  slot sent (``reward.peer_credit``);
- ``OptionValueLoss``: the logits regress every option's counterfactual value
  (``reward.option_credit``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import distributions as D
from torch import nn

from .csa_gate import NEG, CSAGate
from .policy import env_action

OBS = ("own", "peers", "peer_mask", "available")


def obs_keys(group: str = "agents") -> list:
    return [(group, "observation", k) for k in OBS]


class GateLogits(nn.Module):
    """CSAGate over leading dims (..., A): logits (..., A, P, T + 1)."""

    def __init__(self, gate: CSAGate):
        super().__init__()
        self.gate = gate

    def forward(self, own, peers, peer_mask, available):
        lead = own.shape[:-3]

        def flat(x: torch.Tensor) -> torch.Tensor:
            return x.reshape(-1, *x.shape[len(lead) :])

        out = self.gate(flat(own), flat(peers), flat(peer_mask.float()), flat(available.float()))
        return out.reshape(*lead, *out.shape[1:])


class PeerChoices(D.Independent):
    """One categorical per peer slot, independent: sample (..., P) ints in [0, T] ("nothing" = T)."""

    def __init__(self, logits: torch.Tensor):
        super().__init__(D.Categorical(logits=logits), 1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.base_dist.logits.argmax(-1)


class ChoiceToEnvAction(nn.Module):
    """(obs, choice (..., A, P)) -> env action tensors request (..., A, P*T) int8, regions (..., A, P, H, W)."""

    def __init__(self, threshold: float):
        super().__init__()
        self.threshold = threshold

    chunk = 64  # samples per batched mask pass (bounds the temporaries: ~0.2 MB a sample)

    def forward(self, own, peers, peer_mask, available, choice):
        lead = choice.shape[:-1]
        p, t, h, w = peers.shape[-4:]
        n = int(np.prod(lead))
        req = np.empty((n, p * t), dtype=np.int8)
        reg = np.empty((n, p, h, w), dtype=np.int64)
        onehot = np.eye(t + 1, dtype=bool)[choice.reshape(n, p).cpu().numpy()]  # (N, P, T + 1)
        views = [x.reshape(n, *x.shape[len(lead) :]).cpu().numpy() for x in (own, peers, peer_mask, available)]
        for s in range(0, n, self.chunk):
            k = slice(s, s + self.chunk)
            obs = {"own": views[0][k], "peers": views[1][k], "peer_mask": views[2][k], "available": views[3][k]}
            act = env_action(obs, onehot[k], self.threshold)
            req[k], reg[k] = act["request"], act["regions"]
        return torch.from_numpy(req).reshape(*lead, p * t), torch.from_numpy(reg).reshape(*lead, p, h, w)


class Critic(nn.Module):
    """Value per agent from its maps (4x pooled); MAPPO adds the mean encoding of all agents."""

    def __init__(self, n_types: int, n_peers: int, hidden: int = 32, centralised: bool = True, outputs: int = 1):
        super().__init__()
        self.centralised = centralised
        self.enc = nn.Sequential(
            nn.AvgPool2d(4),
            nn.Conv2d(n_types * (n_peers + 1), hidden, 3, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(2 * hidden + n_peers, hidden), nn.ReLU(), nn.Linear(hidden, outputs))

    def forward(self, own, peers, peer_mask, available):
        lead = own.shape[:-3]  # (..., A)
        h, w = own.shape[-2:]
        pool = self.enc[0]  # pooled before the concatenation: the same numbers, 16x less to copy
        maps = [
            own.float().reshape(-1, own.shape[-3], h, w),
            peers.float().reshape(-1, peers.shape[-4] * peers.shape[-3], h, w),
        ]
        x = torch.cat([pool(m) for m in maps], dim=1)
        f = self.enc[1:](x).reshape(*lead, -1)
        g = f.mean(dim=-2, keepdim=True).expand_as(f) if self.centralised else torch.zeros_like(f)
        return self.head(torch.cat([f, g, peer_mask.float()], dim=-1))


def choosable(peer_mask: torch.Tensor, available: torch.Tensor, n_types: int) -> torch.Tensor:
    """(..., P) bool: live slots whose peer carries at least one type (where the gate has a choice)."""
    lead = peer_mask.shape[:-1]
    p = peer_mask.shape[-1]
    return available.reshape(*lead, p + 1, n_types)[..., 1:, :].bool().any(-1) & peer_mask.bool()


def peer_rewards(info, gamma: float, byte_scale: float) -> torch.Tensor:
    """(..., P) per-slot reward: the leave-one-out AP gain minus gamma * that slot's bytes / byte_scale."""
    return info["peer_gain"] - gamma * info["peer_bytes"] / byte_scale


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
        value = self.critic(*obs)
        adv = (reward - value.detach())[has]
        adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6) if adv.numel() > 1 else adv
        ratio = torch.exp(dist.log_prob(choice)[has] - old_log_prob[has])
        clipped = torch.clamp(ratio, 1 - self.clip, 1 + self.clip)
        entropy = dist.entropy()[has].mean()
        return {
            "loss_objective": -torch.minimum(ratio * adv, clipped * adv).mean(),
            "loss_critic": ((value - reward) ** 2)[has].mean(),
            "loss_entropy": -self.entropy_coeff * entropy,
            "entropy": entropy.detach(),
        }


def option_values(info, gamma: float, byte_scale: float, team_size: int = 0) -> torch.Tensor:
    """(..., P, T + 1) value of each option of each slot: its counterfactual AP gain over "nothing"
    minus gamma * the bytes it would send / byte_scale (``reward.option_credit``). With the team
    reward (`team_size` A agents a scene) it is the option's share of the scene's summed rewards:
    the gain minus A * gamma * the bytes it adds / byte_scale, the bytes it adds being its air
    bytes on a shared channel (``option_air``: multicast) or the bytes it sends on independent links."""
    if not team_size:
        return info["option_gain"] - gamma * info["option_bytes"] / byte_scale
    added = info["option_air"] if "option_air" in info.keys() else info["option_bytes"]
    return info["option_gain"] - team_size * gamma * added / byte_scale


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
