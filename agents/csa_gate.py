"""The Compression-Sharing-Attention gate (section IV-B of the HydraCollab paper).

Inputs are one agent's observation (batched): its own confidence maps and its
peers' maps in its grid, sorted by feature type. Per type, a convolutional
encoder compresses every agent's map (4x4 patches, then a 3x3 conv); the encoded maps of all types
are concatenated per agent; multi-head self-attention across the agents at every
location shares global information (dead peer slots are masked out of the keys);
a request-generation head upsamples the ego's attended information bilinearly to
map resolution, concatenates it with peer j's maps and runs a small CNN decision
network ending in logits over the feature types plus "nothing", per peer. The decision
network sum-pools its last feature map (the paper leaves its pooling open): the evidence a
peer's maps hold is extensive (how many objects, how far it sees), and an average over the
mostly empty grid shrinks it below what training on noisy AP gains could pick up (measured:
a gate trained to tell the weather from the maps reached 61 % with average pooling, 82 %
with sum pooling, in the same 6 epochs).
Unavailable types and dead peers are masked to -inf (a dead peer can only get
"nothing"), so the gate never reads a missing sensor's zeros as evidence.

Shapes: own (B, T, H, W), peers (B, P, T, H, W), peer_mask (B, P),
available (B, (P + 1) * T); logits (B, P, O), "nothing" last: O = T + 1 options for the paper's
gate (``options = "types"``: a type on the adaptive masks, or nothing), 2 T + 2 for a gate that
also picks the collaboration mode (``"modes"``: a type on the adaptive masks or on Where2comm's
dense cells, late boxes only, or nothing; ``hydracollab_env/decision/options.py``). A gate with
``link`` also reads, per peer, the previous frame's channel load, its message's age and the byte
budget (:func:`link_features`): they join the decision network's pooled features before its last
linear layer.

Two forwards, one function and one set of parameters: :meth:`CSAGate.forward_reference`
is the structure above written out; :meth:`CSAGate.forward` computes the same at the
cost it needs (the per-type encoders as one grouped conv; attention as channel-first
einsums, no token copies; and the bilinear x4 upsample followed by the 4x4 stride-4
conv folded into one 3x3 conv on the coarse map with replicate padding, exact because
both are linear: see :func:`upsample_conv_kernel`). A test holds them equal to 1e-5.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from hydracollab_env.decision.layout import MAX_AGE_FRAMES, sensor_info_shape
from hydracollab_env.decision.options import OPTION_SETS, n_options, option_needs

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
    options: str = "types"  # "types": the paper's T + 1 | "modes": 2 T + 2 (type x mode) | "span": every rule
    link: bool = False  # the decision network also reads the link (:func:`link_features`)
    sensor_info: int = 0  # features per peer of its sensor report (the ``sensor_info`` observation, S x 3); 0: none

    SIZES = ("n_types", "n_peers", "height", "width", "channels", "heads", "hidden", "top_k")

    @property
    def n_options(self) -> int:
        """Logits per peer slot (decision/options.py), "nothing" last."""
        return n_options(self.options, self.n_types)

    def validate(self) -> "GateConfig":
        for k in self.SIZES:
            if int(getattr(self, k)) < 1:
                raise ValueError(f"gate config {k}: must be >= 1, got {getattr(self, k)}")
        if self.options not in OPTION_SETS:
            raise ValueError(f"gate config options: expected one of {OPTION_SETS}, got {self.options!r}")
        if not isinstance(self.link, bool):
            raise ValueError(f"gate config link: expected a bool, got {self.link!r}")
        if not (isinstance(self.sensor_info, int) and not isinstance(self.sensor_info, bool) and self.sensor_info >= 0):
            raise ValueError(f"gate config sensor_info: expected an int >= 0, got {self.sensor_info!r}")
        if self.options != "types" and self.top_k != 1:
            raise ValueError(
                f"gate config top_k: a {self.options} gate picks one option per peer, got top_k = {self.top_k}"
            )
        if (self.n_types * self.channels) % self.heads:
            raise ValueError(
                f"gate config heads: {self.heads} must divide n_types * channels = {self.n_types * self.channels}"
            )
        if self.top_k > self.n_options:
            raise ValueError(f"gate config top_k: at most the {self.n_options} options")
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_env(cls, env, **fields) -> "GateConfig":
        """The gate shape of a HydraCollab env (its types, peer slots, grid and preset top-k; its peers'
        sensor reports where the env observes them: ``comm.sensor_info``)."""
        env = env.unwrapped
        info = int(np.prod(sensor_info_shape(env.config)[1:])) if env.config.comm.sensor_info else 0
        fields = {"top_k": env.config.gate_top_k, "sensor_info": info, **fields}
        return cls(len(env.config.feature_types), env.n_peers, *env.grid_shape, **fields)


class SumPool2d(nn.Module):
    """(N, C, H, W) -> (N, C, 1, 1): the sum over the map."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.sum(dim=(-2, -1), keepdim=True)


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
            SumPool2d(),
            nn.Flatten(),
            *([] if self.extra_features else [nn.Linear(cfg.hidden, cfg.n_options)]),
        )
        if self.extra_features:  # the pooled maps' features beside each peer's link features and sensor report
            self.head = nn.Linear(cfg.hidden + self.extra_features, cfg.n_options)

    @property
    def extra_features(self) -> int:
        """Per-peer features beside the pooled maps: the link's (3) and the sensor report's."""
        return LINK_FEATURES * self.cfg.link + self.cfg.sensor_info

    def _decide(self, first: torch.Tensor, b: int, p: int, extra: tuple) -> torch.Tensor:
        """The decision network from its first feature map (B P, hidden, h', w') -> logits (B, P, O);
        `extra`: the link features (B, P, 3) for a ``link`` gate, then the sensor reports (B, P, S, F)
        for a ``sensor_info`` gate."""
        x = self.decision(first)
        if self.extra_features:
            want = int(self.cfg.link) + int(self.cfg.sensor_info > 0)
            if len(extra) != want or any(e is None for e in extra):
                raise ValueError(
                    f"this gate reads {want} per-peer inputs after the maps (link {self.cfg.link}: its link features, "
                    f"agents.csa_gate.link_features (B, P, 3); sensor_info {self.cfg.sensor_info}: that many features "
                    f"a peer, the sensor_info observation (B, P, S, F)), got {len(extra)}"
                )
            parts = [e.float().reshape(b * p, -1) for e in extra]
            if sum(x.shape[1] for x in parts) != self.extra_features:
                raise ValueError(f"per-peer inputs: expected {self.extra_features} features a peer, got "
                                 f"{[x.shape[1] for x in parts]}")  # fmt: skip
            x = self.head(torch.cat([x, *parts], dim=-1))
        return x.reshape(b, p, self.cfg.n_options)

    def forward(
        self,
        own: torch.Tensor,
        peers: torch.Tensor,
        peer_mask: torch.Tensor,
        available: torch.Tensor,
        *extra: torch.Tensor,
    ) -> torch.Tensor:
        """Logits (B, P, O); the fast form of :meth:`forward_reference` (same parameters). `extra`: the
        link features (B, P, 3) (:func:`link_features`) for a gate with ``link``, then the peers' sensor
        reports (B, P, S, F) for a gate with ``sensor_info``."""
        b, p, t, h, w = peers.shape
        if h % 4 or w % 4:  # the folded upsample needs exact x4 scaling
            return self.forward_reference(own, peers, peer_mask, available, *extra)
        w1 = torch.cat([e[0].weight for e in self.encoders])  # (T*C, 1, 4, 4): type k -> channels k*C..
        b1 = torch.cat([e[0].bias for e in self.encoders])
        w2 = torch.cat([e[2].weight for e in self.encoders])  # (T*C, C, 3, 3)
        b2 = torch.cat([e[2].bias for e in self.encoders])

        def encode(maps: torch.Tensor) -> torch.Tensor:  # (M, T, H, W) -> (M, T*C, h', w')
            first = F.relu(F.conv2d(maps.float(), w1, b1, stride=4, groups=t))
            return F.relu(F.conv2d(first, w2, b2, padding=1, groups=t))

        ego_enc, peer_enc = encode(own), encode(peers.reshape(b * p, t, h, w))  # no copy of the full maps
        d, hh, ww = ego_enc.shape[1:]
        enc = torch.cat([ego_enc.reshape(b, 1, d, hh * ww), peer_enc.reshape(b, p, d, hh * ww)], dim=1)  # (B, N, D, S)
        live = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=own.device), peer_mask.bool()], dim=1)
        ego = self._ego_attention(enc, live).reshape(b, d, hh, ww)
        kernel = upsample_conv_kernel(self.decide_ego.weight)
        e = F.conv2d(replicate_pad1(ego), kernel, self.decide_ego.bias)  # (B, hidden, h', w')
        q = self.decide_peer(peers.float().reshape(b * p, t, h, w))
        first = (q.reshape(b, p, *q.shape[1:]) + e.unsqueeze(1)).reshape(b * p, *q.shape[1:])
        return mask_logits(self._decide(first, b, p, extra), peer_mask, available, t, self.cfg.options)

    def _ego_attention(self, enc: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
        """nn.MultiheadAttention of the ego's token over all agents' tokens, at every location,
        channel-first: enc (B, N, D, S), live (B, N) -> (B, D, S).

        By linearity the keys and values are never projected per agent: a head's score is
        q_h . (W_k,h e_n + b_k,h) = (W_k,h^T q_h) . e_n + const (the constant cancels in the
        softmax over n), and its output sum_n a_n (W_v,h e_n + b_v,h) = W_v,h (sum_n a_n e_n) + b_v,h
        (the weights sum to 1)."""
        att = self.attention
        b, n, d, s = enc.shape
        heads = att.num_heads
        dh = d // heads
        wq, wk, wv = att.in_proj_weight.chunk(3)
        bq, _, bv = att.in_proj_bias.chunk(3)
        q = (torch.matmul(wq, enc[:, 0]) + bq[:, None]).reshape(b, heads, dh, s)  # (B, heads, dh, S)
        q_in = torch.einsum("hce,bhcs->bhes", wk.reshape(heads, dh, d), q) / dh**0.5  # (B, heads, D, S)
        score = torch.einsum("bhes,bnes->bnhs", q_in, enc)  # (B, N, heads, S)
        weight = torch.softmax(score.masked_fill(~live[:, :, None, None], float("-inf")), dim=1)
        mixed = torch.einsum("bnhs,bnes->bhes", weight, enc)  # (B, heads, D, S)
        out = torch.einsum("hce,bhes->bhcs", wv.reshape(heads, dh, d), mixed).reshape(b, d, s) + bv[:, None]
        return torch.matmul(att.out_proj.weight, out) + att.out_proj.bias[:, None]

    def forward_reference(
        self,
        own: torch.Tensor,
        peers: torch.Tensor,
        peer_mask: torch.Tensor,
        available: torch.Tensor,
        *extra: torch.Tensor,
    ) -> torch.Tensor:
        """The paper's structure written out: per-type encoders, attention over token sequences,
        bilinear upsample to map resolution, then the decision network."""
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
        return mask_logits(self._decide(first, b, p, extra), peer_mask, available, t, self.cfg.options)


#: the link features a gate with ``link`` reads per peer slot, and the observation keys they come from
LINK_FEATURES = 3
LINK_KEYS = ("budget", "channel", "age")


def link_features(peer_mask, budget=None, channel=None, age=None) -> torch.Tensor:
    """(..., P, 3) float32 per peer slot: [the previous frame's channel load, the age of its message
    in frames / 10, the byte budget / the most a frame can cost] from the observation tensors
    peer_mask (..., P), budget (..., 1), channel (..., 1) and age (..., P) (layout.py; a key the env
    does not have is None: load 0, age 0, budget 1). Empty slots read zeros."""
    mask = torch.as_tensor(peer_mask).float()
    ones = torch.ones_like(mask)
    load = ones * (0.0 if channel is None else torch.as_tensor(channel).float())
    frames = torch.zeros_like(mask) if age is None else torch.as_tensor(age).float() * (MAX_AGE_FRAMES / 10)
    room = ones * (1.0 if budget is None else torch.as_tensor(budget).float())
    return torch.stack([load, frames, room], dim=-1) * mask.unsqueeze(-1)


#: bilinear x4 upsampling (align_corners=False) as weights on the coarse offsets (-1, 0, +1) of each
#: of the 4 fine positions; with replicate padding this is exact at the borders too (PyTorch clamps there)
UPSAMPLE_X4 = torch.tensor(
    [[0.375, 0.625, 0.0], [0.125, 0.875, 0.0], [0.0, 0.875, 0.125], [0.0, 0.625, 0.375]], dtype=torch.float32
)


def replicate_pad1(x: torch.Tensor) -> torch.Tensor:
    """(N, C, h, w) -> (N, C, h + 2, w + 2): one border cell copied from the edge on each side, as
    ``F.pad(x, (1, 1, 1, 1), mode="replicate")`` (the same values) by concatenation, which
    ``torch.compile`` handles (its replication_pad2d_backward does not)."""
    x = torch.cat([x[..., :1], x, x[..., -1:]], dim=-1)
    return torch.cat([x[..., :1, :], x, x[..., -1:, :]], dim=-2)


def upsample_conv_kernel(weight: torch.Tensor) -> torch.Tensor:
    """(O, C, 4, 4) weight of a 4x4 stride-4 conv after a bilinear x4 upsample -> (O, C, 3, 3) weight of
    the equivalent 3x3 conv on the coarse map (replicate-padded by 1)."""
    m = UPSAMPLE_X4.to(weight.dtype)
    return torch.einsum("ocab,au,bv->ocuv", weight, m, m)


def mask_logits(
    logits: torch.Tensor, peer_mask: torch.Tensor, available: torch.Tensor, n_types: int, options: str = "types"
) -> torch.Tensor:
    """Forbid options of types a peer lacks (and late boxes from an empty slot) and everything but
    "nothing" for dead peers (:func:`decision.options.option_needs`)."""
    b, p, _ = logits.shape
    live = peer_mask.bool().unsqueeze(-1)
    peer_av = available.reshape(b, p + 1, n_types)[:, 1:].bool()  # (B, P, T)
    needs, needs_live = (torch.as_tensor(x, device=logits.device) for x in option_needs(options, n_types))
    lacking = (needs & ~peer_av.unsqueeze(-2)).any(dim=-1)  # (B, P, O): the peer lacks a type the option asks
    allowed = ~lacking & (live | ~needs_live)
    return logits.masked_fill(~allowed, NEG)


def top_k_choice(logits: torch.Tensor, k: int) -> torch.Tensor:
    """(B, P, T + 1) logits -> (B, P, T + 1) bool: exactly k choices per peer among its allowed
    options (fewer only where fewer are allowed; a dead peer gets "nothing" only)."""
    allowed = logits > NEG / 2
    kk = min(k, logits.shape[-1])
    idx = logits.topk(kk, dim=-1).indices
    pick = torch.zeros_like(logits, dtype=torch.bool).scatter(-1, idx, True)
    return pick & allowed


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
    mask, available = torch.ones(batch, c.n_peers), torch.ones(batch, (c.n_peers + 1) * c.n_types)
    link = (
        link_features(
            mask, torch.full((batch, 1), 0.5), torch.full((batch, 1), 0.5), torch.full((batch, c.n_peers), 0.01)
        ),
    )
    info = (torch.rand(batch, c.n_peers, c.sensor_info, generator=g),) if c.sensor_info else ()  # (S F) a peer
    return (own, peers, mask, available) + (link if c.link else ()) + info
