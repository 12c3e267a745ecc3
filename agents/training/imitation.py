"""Imitation: the gate's network trained, supervised, on a teacher's choice per (receiver, slot).

The teacher is ``type_oracle`` (privileged: it scores every candidate request on the frame's
ground truth); the student sees only what a policy sees, or less (an input set of
:data:`INPUT_SETS`), or, as a privileged probe, more: the episode's true weather and every
agent's lidar condition (:class:`ConditionProbe`). How much of the teacher's headroom over the
fixed gates the student recovers is the part of it the inputs hold
(``scripts/headroom_study.py``).

Shapes: N samples (receiver-frames), P peer slots, T types, O = T + 1 options ("nothing" last);
labels (N, P) int64 in [0, O), -1 where the slot has no choice (dead, or no type); conditions
(N, P, C) float32 (:func:`slot_conditions`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from agents.csa_gate import NEG, CSAGate, GateConfig, top_k_choice
from agents.policy import CSAGatePolicy, batch_observations
from agents.training.modules import choosable
from hydracollab_env.config import WEATHERS
from hydracollab_env.progress import progress_bar
from hydracollab_env.sensing.sensors import lidar_conditions
from hydracollab_env.world.weather import episode_weather

INPUT_SETS = ("full", "no_peer_maps", "no_own_maps", "sensor_info", "privileged")
# full: the paper's observation; sensor_info: + the peers' self-reports (comm.sensor_info, deployable);
# privileged: + the true conditions (a probe)
N_CONDITIONS = len(WEATHERS) + 4  # weather one-hot, the peer's and the receiver's lidar range and noise factors


def labels_of(request: np.ndarray, live: np.ndarray) -> np.ndarray:
    """A teacher's request (P, T) bool (one type per slot at most) -> (P,) option labels: the type's
    index, T for "nothing"; -1 where the slot is not `live` (P,) bool."""
    request = np.asarray(request, dtype=bool)
    n_t = request.shape[1]
    if (request.sum(axis=1) > 1).any():
        raise ValueError(f"labels_of: expected at most one type per slot, got {request.astype(int).tolist()}")
    out = np.where(request.any(axis=1), request.argmax(axis=1), n_t)
    return np.where(live, out, -1).astype(np.int64)


def slot_conditions(env, agent: int) -> np.ndarray:
    """(P, C) PRIVILEGED: receiver `agent`'s episode weather (one-hot over WEATHERS), each slot's peer's
    lidar range and noise factors and its own (``sensing.sensors.lidar_conditions``), this frame."""
    u = env.unwrapped
    state, cfg = u.frame_state, u.config
    frame = state.frame
    n_a = len(u.possible_agents)
    reach, noise = lidar_conditions(frame, cfg, n_a)
    weather = np.zeros(len(WEATHERS), dtype=np.float32)
    weather[WEATHERS.index(episode_weather(cfg.scene, frame.episode_seed))] = 1.0
    slots = state.geometry.slots[agent]
    rows = []
    for j in slots:
        peer = (reach[j], noise[j]) if 0 <= j < n_a else (0.0, 0.0)
        rows.append(np.concatenate([weather, [*peer, reach[agent], noise[agent]]]))
    return np.asarray(rows, dtype=np.float32).reshape(len(slots), N_CONDITIONS)


@dataclass
class Dataset:
    """Receiver-frames: the gate's inputs, the teacher's labels and the privileged conditions."""

    own: torch.Tensor  # (N, T, H, W) float16
    peers: torch.Tensor  # (N, P, T, H, W) float16
    peer_mask: torch.Tensor  # (N, P) float32
    available: torch.Tensor  # (N, (P + 1) T) float32
    labels: torch.Tensor  # (N, P) int64, -1: no choice
    conditions: torch.Tensor  # (N, P, C) float32
    reports: torch.Tensor | None = None  # (N, P, S, F) float32: the peers' sensor reports, where observed

    def __len__(self) -> int:
        return len(self.labels)


def collect(env, teacher, episodes: list, progress: bool = True) -> Dataset:
    """Run `teacher` (a policy with ``choose(agent, obs)`` -> request (P, T)) over `episodes` of the
    env's split; every receiver-frame becomes a sample labelled with its choice per slot."""
    from baselines.protocol import peer_mask

    cols: dict = {k: [] for k in ("own", "peers", "peer_mask", "available", "labels", "conditions", "reports")}
    bar = progress_bar(total=len(episodes) * env.config.episode.max_cycles, desc="teacher labels", progress=progress)
    for k, ep in enumerate(episodes):
        teacher.reset(seed=k)
        obs, _ = env.reset(seed=k, options={"episode": ep})
        while env.agents:
            actions = {}
            names = [a for a in env.possible_agents if a in obs]
            own, peers, mask, avail = batch_observations(obs, names)
            for a in names:
                i = env.possible_agents.index(a)
                request = teacher.choose(i, obs[a])
                actions[a] = teacher.action_for(obs[a], request)
                cols["labels"].append(labels_of(request, peer_mask(obs[a])))
                cols["conditions"].append(slot_conditions(env, i))
            cols["own"].append(own.half())
            cols["peers"].append(peers.half())
            cols["peer_mask"].append(mask)
            cols["available"].append(avail)
            if "sensor_info" in obs[names[0]]:
                cols["reports"].append(torch.from_numpy(np.stack([obs[a]["sensor_info"] for a in names])))
            obs, *_ = env.step(actions)
            bar.update()
    bar.close()
    return Dataset(
        own=torch.cat(cols["own"]),
        peers=torch.cat(cols["peers"]),
        peer_mask=torch.cat(cols["peer_mask"]),
        available=torch.cat(cols["available"]),
        labels=torch.from_numpy(np.stack(cols["labels"])),
        conditions=torch.from_numpy(np.stack(cols["conditions"])),
        reports=torch.cat(cols["reports"]) if cols["reports"] else None,
    )


class ConditionProbe(nn.Module):
    """PRIVILEGED probe: the gate's logits plus a per-slot MLP of the true conditions (N, P, C) -> (N, P, O)."""

    def __init__(self, gate: CSAGate, hidden: int = 16):
        super().__init__()
        self.gate, self.cfg = gate, gate.cfg
        self.head = nn.Sequential(nn.Linear(N_CONDITIONS, hidden), nn.ReLU(), nn.Linear(hidden, gate.cfg.n_options))

    def forward(self, own, peers, peer_mask, available, conditions):
        logits = self.gate(own, peers, peer_mask, available)
        return torch.where(logits > NEG / 2, logits + self.head(conditions), logits)


class InputDrop(nn.Module):
    """The gate with some of its inputs zeroed (an input set of :data:`INPUT_SETS`), in training and acting."""

    def __init__(self, gate: CSAGate, inputs: str = "full"):
        super().__init__()
        if inputs not in INPUT_SETS or inputs == "privileged":
            raise ValueError(f"InputDrop inputs: expected one of {INPUT_SETS[:-1]}, got {inputs!r}")
        if (inputs == "sensor_info") != bool(gate.cfg.sensor_info):
            raise ValueError(f"InputDrop {inputs}: the gate reads sensor reports exactly for that input set")
        self.gate, self.cfg, self.inputs = gate, gate.cfg, inputs

    def forward(self, own, peers, peer_mask, available, *extra):
        if self.inputs == "no_own_maps":
            own = torch.zeros_like(own)
        if self.inputs == "no_peer_maps":
            peers = torch.zeros_like(peers)
        return self.gate(own, peers, peer_mask, available, *extra)


def student(cfg: GateConfig, inputs: str, sensor_info: int = 0) -> nn.Module:
    """A fresh network for an input set: the gate (reading `sensor_info` report features a peer for
    "sensor_info"), the gate with inputs zeroed, or the probe."""
    gate = CSAGate(dataclasses.replace(cfg, sensor_info=sensor_info if inputs == "sensor_info" else 0))
    return ConditionProbe(gate) if inputs == "privileged" else InputDrop(gate, inputs)


def inputs_of(model: nn.Module, data: Dataset, idx: torch.Tensor) -> list:
    """The model's inputs for samples `idx`: the maps, mask and types, then the reports or the conditions."""
    args = [data.own[idx].float(), data.peers[idx].float(), data.peer_mask[idx], data.available[idx]]
    if model.cfg.sensor_info:
        if data.reports is None:
            raise ValueError("a sensor_info student needs the peers' reports: label with comm.sensor_info on")
        args.append(data.reports[idx])
    if isinstance(model, ConditionProbe):
        args.append(data.conditions[idx])
    return args


def imitation_loss(model: nn.Module, data: Dataset, idx: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the model's logits against the labels of samples `idx`, over the slots with a choice."""
    logits = model(*inputs_of(model, data, idx))
    labels = data.labels[idx]
    has = choosable(data.peer_mask[idx], data.available[idx], model.cfg.n_types) & (labels >= 0)
    if not has.any():
        return logits.sum() * 0.0
    return F.cross_entropy(logits[has], labels[has])


def train(
    model: nn.Module, data: Dataset, epochs: int, lr: float = 3e-3, minibatch: int = 64, seed: int = 0,
    progress: bool = True,
) -> list:  # fmt: skip
    """Adam on :func:`imitation_loss` over shuffled minibatches -> the mean loss of each epoch."""
    torch.manual_seed(seed)
    optim = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    losses = []
    for _ in progress_bar(range(epochs), desc="imitation epochs", progress=progress):
        perm, total, n = torch.randperm(len(data)), 0.0, 0
        for s in range(0, len(data), minibatch):
            loss = imitation_loss(model, data, perm[s : s + minibatch])
            optim.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optim.step()
            total, n = total + loss.item(), n + 1
        losses.append(total / max(n, 1))
    model.eval()
    return losses


def accuracy(model: nn.Module, data: Dataset) -> float:
    """Share of the slots with a choice where the model's top option is the teacher's."""
    hits = total = 0
    with torch.no_grad():
        for s in range(0, len(data), 256):
            idx = torch.arange(s, min(s + 256, len(data)))
            pick = model(*inputs_of(model, data, idx)).argmax(-1)
            labels = data.labels[idx]
            has = choosable(data.peer_mask[idx], data.available[idx], model.cfg.n_types) & (labels >= 0)
            hits += int((pick[has] == labels[has]).sum())
            total += int(has.sum())
    return hits / max(total, 1)


class ProbePolicy(CSAGatePolicy):
    """PRIVILEGED: a :class:`ConditionProbe` student acting; it reads the env's true conditions."""

    name = "imitation_probe"
    privileged = True

    def __init__(self, env, model: ConditionProbe, threshold: float):
        self.env = env
        super().__init__(model=model, threshold=threshold)

    def choices(self, observations: dict) -> dict:
        agents = list(observations)
        u = self.env.unwrapped
        cond = torch.from_numpy(np.stack([slot_conditions(self.env, u.possible_agents.index(a)) for a in agents]))
        with torch.no_grad():
            logits = self.model(*batch_observations(observations, agents), cond)
            pick = top_k_choice(logits, self.model.cfg.top_k)
        return {a: pick[k].numpy() for k, a in enumerate(agents)}
