"""Scoring of one frame: what each agent is scored on, its per-frame AP, its reward terms and info.

Agent i is scored on the ground-truth boxes centred in its grid (every vehicle but its
own), against its fused detections centred there. Reward of agent i (named terms, all
in ``info``): ``reward_ap = ap`` (per-frame AP at ``reward.iou``, or with ``config.metric
== "distance"`` the per-frame mean AP at 0.5 / 1 / 2 / 4 m centre distance; see
:mod:`metrics` for the no-ground-truth rule), ``reward_baseline = -ap_local`` when
``reward.baseline == "local"`` else 0, ``reward_bytes = -gamma * bytes / byte_scale``;
reward = their sum.

With ``reward.peer_credit`` the info also holds, per agent, two (P,) arrays (:data:`PEER_KEYS`):
``peer_bytes`` (bytes received from each peer slot, both stages; they sum to ``bytes``) and
``peer_gain`` (the reward's frame AP with everything received minus without slot p's messages:
the exchange re-run without p's request and cells, see :func:`credit.leave_one_out`; 0 for a
slot that sent nothing). With ``reward.team`` (cooperative) every agent of a scene gets the
scene's mean of ``reward_ap`` and ``reward_baseline`` and ``reward_bytes = -gamma * total /
byte_scale``, total = the scene's air bytes on a shared channel, else the bytes all its
receivers got (each sent once: unicast). With ``reward.option_credit``, two (P, O) arrays
(:data:`OPTION_KEYS`) give every option of every slot (``reward.option_set``: "types", O = T + 1, a
type with its adaptive-mask cells at ``reward.option_threshold`` or T: nothing; "modes", O = 2T + 2,
also dense Where2comm cells and late boxes only), the other slots as the action had them
(:func:`credit.option_outcomes`): ``option_gain`` (the frame AP with the option minus with
nothing from that slot) and ``option_bytes`` (what the slot would send). Both are privileged
training signals (they read the ground truth, like the reward). The reward itself is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..decision.options import n_options
from ..sensing.perception import FramePerception
from ..world.scene import Frame
from .credit import LeaveOneOut, OptionOutcomes, byte_cost
from .dataset_value import MarginalTable, frame_values
from .metrics import DISTANCE_THRESHOLDS, comm_log2, frame_ap_batch
from .terms import counterfactual_values, term_keys, user_terms

INFO_KEYS = (
    "ap",
    "ap_local",
    "bytes",
    "bytes_inter",
    "bytes_late",
    "bytes_requested",
    "bytes_premap",
    "comm_log2",
    "n_gt",
    "n_det",
    "reward_ap",
    "reward_baseline",
    "reward_bytes",
    "frame",
)
PEER_KEYS = ("peer_gain", "peer_bytes")  # (P,) per agent, with reward.peer_credit
OPTION_KEYS = ("option_gain", "option_bytes")  # (P, O) per agent, with reward.option_credit (O options)
OPTION_AIR_KEYS = ("option_air",)  # (P, O): each option's added air bytes, option credit on a shared channel
CHANNEL_KEYS = ("air_bytes", "channel_load")  # floats per agent, with channel.mode = "shared"
LOSS_KEYS = ("bytes_lost",)  # float per agent: sent to it but lost on the way, with channel.loss > 0

#: key -> what it holds, per agent (reset included, zeros there): the one description of each info key
INFO_DOCS = {
    "ap": "per-frame AP at reward.iou (metric 'distance': mean AP at 0.5 / 1 / 2 / 4 m centre distance)",
    "ap_local": "the same AP of the agent's own sensors alone, no communication",
    "bytes": "bytes delivered to the agent this frame, both stages (intermediate + late)",
    "bytes_inter": "delivered intermediate-feature bytes: cells x D_l channels x 4 bytes per requested type",
    "bytes_late": "delivered late-box bytes: boxes x D_b values x 4 bytes",
    "bytes_requested": "bytes the action asked for, before the budget and the channel's cut",
    "bytes_premap": "the request round's confidence-map exchange (reported apart, never charged)",
    "comm_log2": "the paper's Comm (log2): log2(bytes), 0 for no communication",
    "n_gt": "ground-truth boxes the agent is scored on (every vehicle centred in its grid but its own)",
    "n_det": "the agent's fused detections centred in its grid",
    "reward_ap": "= ap; with reward.ap_value = 'dataset' the frame's value to the dataset AP (reward/dataset_value.py) "
    "(reward.team: the scene's mean)",
    "reward_baseline": "-ap_local with reward.baseline = 'local', else 0 (reward.team: the scene's mean)",
    "reward_bytes": "-gamma bytes / byte_scale (reward.team: the scene's air bytes, or all bytes received)",
    "frame": "the index of the frame acted on",
    "air_bytes": "what the agent put on the air as a sender this frame",
    "channel_load": "the frame's air bytes / the channel's capacity",
    "bytes_lost": "bytes sent to the agent but lost on the way (bytes counts what arrived)",
    "peer_gain": "leave-one-out gain of each peer slot: reward_ap's score with everything minus without slot p",
    "peer_bytes": "bytes received from each peer slot, both stages (they sum to bytes)",
    "option_gain": "every option of every slot: reward_ap's score with the option minus with nothing from that slot",
    "option_bytes": "what the slot would send with each option",
    "option_air": "each option's added air bytes (what no other receiver gets from that sender anyway)",
}
#: key -> (when it is present, its per-agent shape)
INFO_WHEN = {
    **{k: ("always", "()") for k in INFO_KEYS},
    **{k: ('channel.mode = "shared"', "()") for k in CHANNEL_KEYS},
    **{k: ("channel.loss > 0", "()") for k in LOSS_KEYS},
    **{k: ("reward.peer_credit", "(P,)") for k in PEER_KEYS},
    **{k: ("reward.option_credit", "(P, O)") for k in OPTION_KEYS},
    **{k: ('reward.option_credit and channel.mode = "shared"', "(P, O)") for k in OPTION_AIR_KEYS},
}


def info_keys(config: Config) -> tuple:
    """The info keys of `config`'s env: :data:`INFO_KEYS` (floats), :data:`CHANNEL_KEYS` on a shared
    channel, :data:`LOSS_KEYS` with packet loss, then :data:`PEER_KEYS` ((P,) arrays) with
    ``reward.peer_credit`` and :data:`OPTION_KEYS` ((P, O), O options of ``reward.option_set``:
    T + 1 for "types", 2T + 2 for "modes") with ``reward.option_credit``; described in :data:`INFO_DOCS`."""
    r = config.reward
    shared = CHANNEL_KEYS if config.channel.mode == "shared" else ()
    lost = LOSS_KEYS if config.channel.loss > 0 else ()
    options = (OPTION_KEYS + (OPTION_AIR_KEYS if shared else ())) if r.option_credit else ()
    return INFO_KEYS + term_keys(config) + shared + lost + (PEER_KEYS if r.peer_credit else ()) + options


def info_shape(config: Config, key: str, n_peers: int) -> tuple:
    """The per-agent shape of info `key`: () for :data:`INFO_KEYS`, (P,) or (P, O)."""
    if key in PEER_KEYS:
        return (n_peers,)
    if key in OPTION_KEYS + OPTION_AIR_KEYS:
        return (n_peers, n_options(config.reward.option_set, len(config.feature_types)))
    return ()


def zero_infos(config: Config, lead: tuple, n_peers: int) -> dict:
    """The info of a reset: zeros (lead + :func:`info_shape`) for each key of :func:`info_keys`."""
    return {k: np.zeros(lead + info_shape(config, k, n_peers)) for k in info_keys(config)}


def reward_thresholds(config: Config) -> float | tuple:
    """Threshold(s) of the reward's per-frame AP: one IoU, or the four distances."""
    return config.reward.iou if config.metric == "iou" else DISTANCE_THRESHOLDS


def ground_truths(frame: Frame, perc: FramePerception) -> list:
    """Per agent, the GT boxes (M_a, 5) it is scored on: every other vehicle centred in its grid."""
    e = perc.extents
    x, y = frame.boxes[None, :, 0], frame.boxes[None, :, 1]
    scored = (x >= e[:, 0:1]) & (x < e[:, 1:2]) & (y >= e[:, 2:3]) & (y < e[:, 3:4])  # (A, N)
    own = frame.agent_vehicle
    scored[np.nonzero(own >= 0)[0], own[own >= 0]] = False
    return [frame.boxes[m] for m in scored]


def in_rois(boxes: list, perc: FramePerception, agents: list | None = None) -> list:
    """The boxes of each list entry (K_k, >=2) centred in the grid of agents[k] (default: agent k)."""
    agents = list(range(len(boxes))) if agents is None else agents
    return in_extents(boxes, perc.extents[np.asarray(agents, dtype=np.int64)])


def in_extents(boxes: list, extents: np.ndarray) -> list:
    """The boxes of each list entry (K_k, >=2) centred in extents[k] (x0, x1, y0, y1), world frame."""
    n = [len(b) for b in boxes]
    if sum(n) == 0:
        return list(boxes)
    every = np.concatenate(boxes)
    e = extents[np.repeat(np.arange(len(boxes)), n)]
    keep = (every[:, 0] >= e[:, 0]) & (every[:, 0] < e[:, 1]) & (every[:, 1] >= e[:, 2]) & (every[:, 1] < e[:, 3])
    cuts = np.cumsum([0] + n)
    return [b[keep[cuts[k] : cuts[k + 1]]] for k, b in enumerate(boxes)]


def ground_truth(frame: Frame, perc: FramePerception, agent: int) -> np.ndarray:
    """GT boxes (M, 5) agent `agent` is scored on (see :func:`ground_truths`)."""
    return ground_truths(frame, perc)[agent]


def in_roi(boxes: np.ndarray, perc: FramePerception, agent: int) -> np.ndarray:
    """The boxes (K, >=2) centred in `agent`'s grid."""
    return in_rois([boxes], perc, [agent])[0]


def frame_aps(boxes: list, gts: list, config: Config) -> np.ndarray:
    """(A,) per-frame AP of the reward (see :func:`reward_thresholds`) of each agent's boxes."""
    return frame_ap_batch(boxes, gts, reward_thresholds(config), config.metric)


@dataclass(frozen=True)
class BatchScores:
    """The outcome of one step of B scenes x A agents."""

    rewards: np.ndarray  # (B, A) float64
    infos: dict  # INFO_KEYS -> (B, A) float64
    detections: list  # B x A x (K, 6) fused boxes centred in each agent's grid, world frame


def score_batch(
    states: list,
    fused: list,
    deliveries: list,
    config: Config,
    without: LeaveOneOut | None = None,
    options: OptionOutcomes | None = None,
    channel: tuple | None = None,
    table: MarginalTable | None = None,
) -> BatchScores:
    """Rewards, infos and scored detections of B scenes at once (one AP pass over all B x A frames):
    states B x FrameState, fused B x A x (K, 6) boxes (world frame), deliveries B x A x Delivery;
    `without`: the exchange's leave-one-out counterfactuals, receivers numbered b A + a (needed
    with ``reward.peer_credit``); `options`: its option outcomes, numbered alike (``reward.option_credit``);
    `channel`: (air bytes (B A,) per sender, load (B,) per scene) on a shared channel; `table`: the
    reference pool of ``reward.ap_value = "dataset"`` (then the AP term, the baseline and the credit
    score each frame by its dataset value, ``info["ap"]`` stays the per-frame AP)."""
    boxes = [in_rois(f, s.perception) for s, f in zip(states, fused)]
    gts = [g for s in states for g in s.ground_truth]
    n_b, n_a = len(states), len(states[0].ground_truth)
    flat, flat_gts = [b for env in boxes for b in env], list(gts)
    n_loo = 0
    extents = np.concatenate([s.perception.extents for s in states])  # (B A, 4): receiver b A + a's grid
    if config.reward.peer_credit:
        if without is None:
            raise ValueError("score_batch: reward.peer_credit needs the exchange's leave-one-out (peer_credit=True)")
        flat += in_extents(without.fused, extents[without.receiver])
        flat_gts += [gts[r] for r in without.receiver]
        n_loo = len(without.receiver)
    if config.reward.option_credit:
        if options is None:
            raise ValueError("score_batch: reward.option_credit needs the exchange's option outcomes")
        flat += in_extents(options.fused, extents[options.receiver])
        flat_gts += [gts[r] for r in options.receiver]
    dataset = config.reward.ap_value == "dataset"
    if dataset and table is None:
        raise ValueError('score_batch: reward.ap_value = "dataset" needs the reference pool\'s table')
    aps = frame_values(flat, flat_gts, table) if dataset else frame_aps(flat, flat_gts, config)
    ap = frame_aps(flat[: n_b * n_a], flat_gts[: n_b * n_a], config) if dataset else aps[: n_b * n_a]
    ap = ap.reshape(n_b, n_a)
    credited = aps[: n_b * n_a].reshape(n_b, n_a)  # what the reward's AP term scores
    ap_local = np.stack([s.ap_local for s in states]).astype(np.float64)
    local = ap_local
    if dataset and config.reward.baseline == "local":
        own = [b for s in states for b in in_rois(s.perception.local_boxes, s.perception)]
        local = frame_values(own, gts, table).reshape(n_b, n_a)
    d = [dv for env in deliveries for dv in env]

    def per_agent(values) -> np.ndarray:
        return np.array(list(values), dtype=np.float64).reshape(n_b, n_a)

    bytes_ = per_agent(x.bytes for x in d)
    measured = {  # the info's per-agent quantities, what a user's reward term reads (reward/terms.py)
        "ap": ap,
        "ap_local": ap_local,
        "bytes": bytes_,
        "bytes_inter": per_agent(x.bytes_inter for x in d),
        "bytes_late": per_agent(x.bytes_late for x in d),
        "bytes_requested": per_agent(x.bytes_requested for x in d),
        "bytes_premap": per_agent(x.bytes_premap for x in d),
        "comm_log2": per_agent(comm_log2(x.bytes) for x in d),
        "n_gt": per_agent(len(g) for g in gts),
        "n_det": per_agent(len(b) for env in boxes for b in env),
    }
    frame = _frames(states, n_a)
    on_air = {}
    if config.channel.mode == "shared":
        if channel is None:
            raise ValueError("score_batch: a shared channel needs the exchange's air bytes and load")
        on_air["air_bytes"] = np.asarray(channel[0], dtype=np.float64).reshape(n_b, n_a)
        on_air["channel_load"] = np.repeat(np.asarray(channel[1], dtype=np.float64)[:, None], n_a, axis=1)
    terms = {
        "reward_ap": credited,
        "reward_baseline": -local if config.reward.baseline == "local" else np.zeros((n_b, n_a)),
        "reward_bytes": -byte_cost(bytes_, config.reward.gamma, config.reward.byte_scale),
    }
    own_terms = user_terms(config) if config.reward.terms else ()
    quantities = {"reward_ap": credited, "frame": frame, **measured, **on_air}
    for term in own_terms:
        terms[term.key] = term(quantities, (n_b, n_a))
    if config.reward.team:  # cooperative: every agent of a scene gets the scene's terms
        sent = bytes_ if channel is None else np.asarray(channel[0], dtype=np.float64).reshape(n_b, n_a)
        team = {k: np.repeat(v.mean(axis=1, keepdims=True), n_a, axis=1) for k, v in terms.items()}
        scene_cost = byte_cost(sent.sum(axis=1, keepdims=True), config.reward.gamma, config.reward.byte_scale)
        team["reward_bytes"] = np.repeat(-scene_cost, n_a, axis=1)
        terms = team
    rewards = 0.0 + terms["reward_ap"] + terms["reward_baseline"] + terms["reward_bytes"]  # the order of sum()
    for term in own_terms:
        rewards = rewards + terms[term.key]
    infos = {**measured, **terms, "frame": frame, **on_air}
    if config.channel.loss > 0:
        infos["bytes_lost"] = per_agent(x.bytes_lost for x in d)
    if config.reward.peer_credit:
        n_p = len(d[0].peer_bytes)
        gain = np.zeros((n_b * n_a, n_p))
        with_all = counterfactual_values(own_terms, credited.ravel()[without.receiver])
        gain[without.receiver, without.slot] = with_all - counterfactual_values(
            own_terms, aps[n_b * n_a : n_b * n_a + n_loo]
        )
        infos["peer_gain"] = gain.reshape(n_b, n_a, n_p)
        infos["peer_bytes"] = np.stack([x.peer_bytes for x in d]).reshape(n_b, n_a, n_p)
    if config.reward.option_credit:
        n_p, n_o = len(d[0].peer_bytes), n_options(config.reward.option_set, len(config.feature_types))
        ap_o = np.zeros((n_b * n_a, n_p, n_o))
        bytes_o = np.zeros((n_b * n_a, n_p, n_o))
        ap_o[options.receiver, options.slot, options.option] = counterfactual_values(
            own_terms, aps[n_b * n_a + n_loo :]
        )
        bytes_o[options.receiver, options.slot, options.option] = options.slot_bytes
        infos["option_gain"] = (ap_o - ap_o[..., -1:]).reshape(n_b, n_a, n_p, n_o)
        infos["option_bytes"] = bytes_o.reshape(n_b, n_a, n_p, n_o)
        if config.channel.mode == "shared":
            air_o = np.zeros((n_b * n_a, n_p, n_o))
            air_o[options.receiver, options.slot, options.option] = options.slot_air
            infos["option_air"] = air_o.reshape(n_b, n_a, n_p, n_o)
    return BatchScores(rewards, infos, boxes)


def _frames(states: list, n_a: int) -> np.ndarray:
    """(B, A) the index of each scene's frame, per agent."""
    return np.repeat(np.array([float(s.frame.index) for s in states])[:, None], n_a, axis=1)


def one_info(infos: dict, index: tuple) -> dict:
    """One agent's info (or one scene's ego's) from batched infos: ``infos[k][index]`` for every key, a
    float where that is a scalar, else a copy of the array."""
    out = {}
    for k, v in infos.items():
        x = np.asarray(v)[index]
        out[k] = float(x) if np.ndim(x) == 0 else np.array(x)
    return out
