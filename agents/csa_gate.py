"""The Compression-Sharing-Attention gate (section IV-B of the HydraCollab paper).

Inputs are one agent's observation (batched): its own confidence maps and its
peers' maps in its grid, sorted by feature type. Per type, a convolutional
encoder compresses every agent's map (4x4 patches, then a 3x3 conv); the encoded maps of all types
are concatenated per agent; multi-head self-attention across the agents at every
location shares global information (dead peer slots are masked out of the keys);
a request-generation head upsamples the ego's attended information bilinearly to
map resolution, concatenates it with peer j's maps and runs a small CNN decision
network ending in logits over the feature types plus "nothing", per peer.
Unavailable types and dead peers are masked to -inf (a dead peer can only get
"nothing"), so the gate never reads a missing sensor's zeros as evidence.

Shapes: own (B, T, H, W), peers (B, P, T, H, W), peer_mask (B, P),
available (B, (P + 1) * T); logits (B, P, T + 1), "nothing" last.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

NEG = -1e9


@dataclass
class GateConfig:
    n_types: int  # T
    n_peers: int  # P
    height: int  # H
    width: int  # W
    channels: int = 8  # encoder channels per type
    heads: int = 2  # attention heads (must divide T * channels)
    hidden: int = 16  # decision-network channels
    top_k: int = 1  # choices per live peer at inference

    def validate(self) -> "GateConfig":
        for k in ("n_types", "n_peers", "height", "width", "channels", "heads", "hidden", "top_k"):
            if int(getattr(self, k)) < 1:
                raise ValueError(f"gate config {k}: must be >= 1, got {getattr(self, k)}")
        if (self.n_types * self.channels) % self.heads:
            raise ValueError(
                f"gate config heads: {self.heads} must divide n_types * channels = {self.n_types * self.channels}"
            )
        if self.top_k > self.n_types + 1:
            raise ValueError(f"gate config top_k: at most n_types + 1 = {self.n_types + 1}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_env(cls, env, **fields) -> "GateConfig":
        """The gate shape of a HydraCollab env (its types, peer slots, grid and preset top-k)."""
        env = env.unwrapped
        return cls(
            len(env.config.feature_types), env.n_peers, *env.grid_shape, **{"top_k": env.config.gate_top_k, **fields}
        )


class CSAGate(nn.Module):
    def __init__(self, cfg: GateConfig):
        super().__init__()
        self.cfg = cfg.validate()
        c, t = cfg.channels, cfg.n_types
        self.encoders = nn.ModuleList(
            nn.Sequential(nn.Conv2d(1, c, 4, stride=4), nn.ReLU(), nn.Conv2d(c, c, 3, padding=1), nn.ReLU())
            for _ in range(t)
        )
        self.attention = nn.MultiheadAttention(t * c, cfg.heads, batch_first=True)
        # decision network: its first conv on concat(upsampled ego info, peer maps) is split by
        # linearity into an ego part (computed once per ego) and a peer part (once per peer)
        self.decide_ego = nn.Conv2d(t * c, cfg.hidden, 4, stride=4)
        self.decide_peer = nn.Conv2d(t, cfg.hidden, 4, stride=4, bias=False)
        self.decision = nn.Sequential(
            nn.ReLU(),
            nn.Conv2d(cfg.hidden, cfg.hidden, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Linear(cfg.hidden, t + 1),
        )

    def forward(
        self, own: torch.Tensor, peers: torch.Tensor, peer_mask: torch.Tensor, available: torch.Tensor
    ) -> torch.Tensor:
        b, p, t, h, w = peers.shape
        maps = torch.cat([own.unsqueeze(1), peers], dim=1).float()  # (B, N, T, H, W), ego first
        n = p + 1
        enc = torch.cat(
            [self.encoders[k](maps[:, :, k].reshape(b * n, 1, h, w)) for k in range(t)], dim=1
        )  # (B*N, T*C, h', w')
        d, hh, ww = enc.shape[1:]
        tokens = enc.reshape(b, n, d, hh * ww).permute(0, 3, 1, 2).reshape(b * hh * ww, n, d)  # agents are the sequence
        live = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=own.device), peer_mask.bool()], dim=1)  # (B, N)
        pad = (~live).repeat_interleave(hh * ww, dim=0)
        shared, _ = self.attention(
            tokens[:, :1], tokens, tokens, key_padding_mask=pad, need_weights=False
        )  # ego queries all
        ego = shared.reshape(b, hh, ww, d).permute(0, 3, 1, 2)  # (B, T*C, h', w')
        ego = F.interpolate(ego, size=(h, w), mode="bilinear", align_corners=False)  # back to map resolution
        e = self.decide_ego(ego)  # (B, hidden, h', w')
        q = self.decide_peer(peers.float().reshape(b * p, t, h, w))  # (B*P, hidden, h', w')
        first = (q.reshape(b, p, *q.shape[1:]) + e.unsqueeze(1)).reshape(b * p, *q.shape[1:])
        logits = self.decision(first).reshape(b, p, t + 1)
        return mask_logits(logits, peer_mask, available, t)


def mask_logits(logits: torch.Tensor, peer_mask: torch.Tensor, available: torch.Tensor, n_types: int) -> torch.Tensor:
    """Forbid types a peer lacks and everything but "nothing" for dead peers."""
    b, p, _ = logits.shape
    peer_av = available.reshape(b, p + 1, n_types)[:, 1:].bool() & peer_mask.bool().unsqueeze(-1)  # (B, P, T)
    allowed = torch.cat([peer_av, torch.ones(b, p, 1, dtype=torch.bool, device=logits.device)], dim=-1)
    return logits.masked_fill(~allowed, NEG)


def top_k_choice(logits: torch.Tensor, k: int) -> torch.Tensor:
    """(B, P, T + 1) logits -> (B, P, T + 1) bool: exactly k choices per peer among its allowed
    options (fewer only where fewer are allowed; a dead peer gets "nothing" only)."""
    allowed = logits > NEG / 2
    kk = min(k, logits.shape[-1])
    idx = logits.topk(kk, dim=-1).indices
    pick = torch.zeros_like(logits, dtype=torch.bool).scatter(-1, idx, True)
    return pick & allowed


def choice_to_request(choice: torch.Tensor) -> torch.Tensor:
    """(…, P, T + 1) bool -> (…, P, T) request ("nothing" dropped)."""
    return choice[..., :-1]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def flops_per_frame(model: CSAGate, n_agents: int) -> int:
    """FLOPs of one frame's gating: one forward per agent (torch's flop counter)."""
    from torch.utils.flop_counter import FlopCounterMode

    c = model.cfg
    x = example_inputs(c, n_agents)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model(*x)
    return int(counter.get_total_flops())


def example_inputs(c: GateConfig, batch: int) -> tuple:
    g = torch.Generator().manual_seed(0)
    own = torch.rand(batch, c.n_types, c.height, c.width, generator=g)
    peers = torch.rand(batch, c.n_peers, c.n_types, c.height, c.width, generator=g)
    return own, peers, torch.ones(batch, c.n_peers), torch.ones(batch, (c.n_peers + 1) * c.n_types)
