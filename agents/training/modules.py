"""The torchrl modules every training algorithm shares, over the env's (batch, agents) layout.

- ``GateLogits``: the gate over leading dims (..., A);
- ``PeerChoices``: the soft gate, one categorical over {types, nothing} per peer
  (log-prob and entropy summed over peers);
- ``ChoiceToEnvAction``: the chosen types -> the env's (request, regions) with the
  adaptive masks (``agents.policy.env_action``, the Policy's own code);
- ``Critic``: a value per agent (or, with ``outputs=P``, per peer slot); ``mappo`` also
  sees the mean of all agents' encodings, ``ippo`` only its own;
- ``choosable``: the slots where the gate has a choice.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import distributions as D
from torch import nn

from agents.csa_gate import LINK_KEYS, CSAGate, link_features
from agents.policy import env_action
from hydracollab_env.decision.layout import split_available
from hydracollab_env.decision.options import n_options
from hydracollab_env.envs.torchrl_env import GROUP as G

OBS = ("own", "peers", "peer_mask", "available")


def link_keys(gate: CSAGate, observation_keys) -> tuple:
    """The observation keys a gate reads beside its maps from an env with `observation_keys`: the link's
    (none without ``link``), then ``sensor_info`` for a gate with ``sensor_info``."""
    link = tuple(k for k in LINK_KEYS if gate.cfg.link and k in observation_keys)
    return link + (("sensor_info",) if gate.cfg.sensor_info else ())


def obs_keys(group: str = G, link: tuple = ()) -> list:
    """The torchrl keys of the gate's inputs: the maps, mask and types, then the `link` keys."""
    return [(group, "observation", k) for k in OBS + tuple(link)]


class GateLogits(nn.Module):
    """CSAGate over leading dims (..., A): logits (..., A, P, O); after the maps, mask and types it
    takes the observation tensors of `link` (:func:`link_keys`): the gate's link features and its
    peers' sensor reports."""

    def __init__(self, gate: CSAGate, link: tuple = ()):
        super().__init__()
        self.gate, self.link = gate, tuple(link)

    def forward(self, own, peers, peer_mask, available, *link_obs):
        lead = own.shape[:-3]

        def flat(x: torch.Tensor) -> torch.Tensor:
            return x.reshape(-1, *x.shape[len(lead) :])

        named = dict(zip(self.link, link_obs))
        extra = ()
        if self.gate.cfg.link:
            extra = (link_features(flat(peer_mask), **{k: flat(named[k]) for k in LINK_KEYS if k in named}),)
        if self.gate.cfg.sensor_info:
            extra += (flat(named["sensor_info"]),)
        out = self.gate(flat(own), flat(peers), flat(peer_mask.float()), flat(available.float()), *extra)
        return out.reshape(*lead, *out.shape[1:])


class PeerChoices(D.Independent):
    """One categorical per peer slot, independent: sample (..., P) ints in [0, O) ("nothing" last)."""

    def __init__(self, logits: torch.Tensor):
        super().__init__(D.Categorical(logits=logits), 1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.base_dist.logits.argmax(-1)


class ChoiceToEnvAction(nn.Module):
    """(obs, choice (..., A, P)) -> env action tensors request (..., A, P*T) int8, regions (..., A, P, H, W)."""

    def __init__(self, threshold: float, options: str = "types"):
        super().__init__()
        self.threshold, self.options = threshold, options

    chunk = 64  # samples per batched mask pass (bounds the temporaries: ~0.2 MB a sample)

    def forward(self, own, peers, peer_mask, available, choice):
        lead = choice.shape[:-1]
        p, t, h, w = peers.shape[-4:]
        n = int(np.prod(lead))
        req = np.empty((n, p * t), dtype=np.int8)
        reg = np.empty((n, p, h, w), dtype=np.int64)
        onehot = np.eye(n_options(self.options, t), dtype=bool)[choice.reshape(n, p).cpu().numpy()]  # (N, P, O)
        views = [x.reshape(n, *x.shape[len(lead) :]).cpu().numpy() for x in (own, peers, peer_mask, available)]
        for s in range(0, n, self.chunk):
            k = slice(s, s + self.chunk)
            obs = {"own": views[0][k], "peers": views[1][k], "peer_mask": views[2][k], "available": views[3][k]}
            act = env_action(obs, onehot[k], self.threshold, options=self.options)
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
    return split_available(available, peer_mask.shape[-1], n_types)[1].bool().any(-1) & peer_mask.bool()
