"""What happens to a message between sender and receiver: packet loss, latency, pose error.

All three are off by default (``channel.loss``, ``channel.latency_frames``, ``channel.pose_noise_m``
/ ``pose_noise_deg`` = 0) and then the exchange takes its exact path, untouched; they apply on
independent links and on the shared channel alike (config :class:`~config.ChannelConfig`).

- **Pose error.** Each sender's pose estimate per frame is off by (dx, dy, dyaw), Gaussian
  (:func:`pose_errors`, seeded by the frame). A receiver places the sender's message with it:
  its detections, hence its feature entries, are re-splatted moved by the error about the
  sender's position (:func:`outgoing`), and its late boxes O_j are moved alike (:func:`sent_boxes`).
  The confidence maps of the request round (the observation) stay the sender's true ones.
- **Latency.** With ``latency_frames = k`` the messages a receiver fuses at frame t were made
  at t - k: the senders' feature entries and O_j of then (objects have moved since). The env
  keeps the last k messages in flight; the first k frames of an episode get the oldest there is
  (frame 0's).
- **Loss.** After the budget and the channel's scheduler, every delivered packet reaches its
  receiver with probability ``1 - per(d)`` (:func:`packet_loss`, d the sender-receiver
  distance). A packet is a run of up to ``cells_per_packet`` world cells of one feature type
  along one lattice row (late boxes: by the cell of their centre), so a broadcast packet is
  the same for every receiver, and each gets it or not on its own. Draws are a hash of
  (episode seed, frame, stage, sender, receiver, packet): the same seed gives the same losses
  whatever the actions and however many scenes are batched. Lost bytes are on the air but not
  received: ``bytes_lost``; ``bytes`` counts what arrived.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..sensing.bev import Splats, splat
from ..sensing.perception import FramePerception, geometry_weights, mount_heights
from ..world.scene import Frame

POSE_SEED_TAG = 0x905E  # seeds each frame's pose errors with (episode seed, frame)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@dataclass(frozen=True)
class Message:
    """What the A senders of one frame put on the air, as their receivers will place it (world frame,
    each sender's pose error applied)."""

    splats: Splats  # the senders' feature entries
    entry_agent: np.ndarray  # (M,) sender of each entry
    entry_sensor: np.ndarray  # (M,) its sensor (index into SENSOR_KINDS)
    late: list  # A x (K, 6): each sender's O_j as sent, or None: this frame's, to be moved at the exchange
    pose_error: np.ndarray  # (A, 3) [dx, dy (m), dyaw (rad)] of each sender's pose estimate
    origin: np.ndarray  # (A, 2) each sender's position (the yaw error turns about it), world m


@dataclass(frozen=True)
class Link:
    """The link effects of one exchange (A agents; the vector env's B scenes concatenated)."""

    frame_key: np.ndarray  # (A, 2) int64 [episode seed, frame index] of each agent's scene: seeds the losses
    message: Message | None  # the messages arriving (latency, pose error); None: this frame's own, exact


def pose_errors(frame: Frame, config: Config) -> np.ndarray:
    """(A, 3) each sender's pose error [dx, dy (m), dyaw (rad)] in `frame` (zeros when off)."""
    ch = config.channel
    n_a = len(frame.agent_pose)
    if ch.pose_noise_m == 0 and ch.pose_noise_deg == 0:
        return np.zeros((n_a, 3))
    rng = np.random.default_rng([POSE_SEED_TAG, frame.episode_seed, frame.index])
    return rng.standard_normal((n_a, 3)) * np.array([ch.pose_noise_m, ch.pose_noise_m, np.radians(ch.pose_noise_deg)])


def move(boxes: np.ndarray, error: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Boxes (K, >=5) [x, y, l, w, yaw, ...] world frame placed with pose errors (K, 3) about origins
    (K, 2): centres turned by dyaw about the origin and shifted by (dx, dy), yaws turned by dyaw."""
    out = np.array(boxes, dtype=np.float64, copy=True)
    c, s = np.cos(error[:, 2]), np.sin(error[:, 2])
    dx, dy = boxes[:, 0] - origin[:, 0], boxes[:, 1] - origin[:, 1]
    out[:, 0] = origin[:, 0] + c * dx - s * dy + error[:, 0]
    out[:, 1] = origin[:, 1] + s * dx + c * dy + error[:, 1]
    out[:, 4] = boxes[:, 4] + error[:, 2]
    return out


def outgoing(perc: FramePerception, config: Config) -> Message | None:
    """The message `perc`'s senders make this frame (late boxes still to come: None), or None when
    neither latency nor pose noise is on."""
    ch = config.channel
    if ch.latency_frames == 0 and ch.pose_noise_m == 0 and ch.pose_noise_deg == 0:
        return None
    frame = perc.frame
    error, origin = pose_errors(frame, config), frame.agent_pose[:, :2].copy()
    n_a = len(origin)
    if not error.any():
        return Message(perc.splats, perc.entry_agent, perc.entry_sensor, [None] * n_a, error, origin)
    det = perc.detections
    moved = move(det.boxes, error[det.agent], origin[det.agent])
    sp = splat(moved, config.bev.cell_m, geometry_weights(det, frame, config, mount_heights(config)))
    return Message(sp, det.agent[sp.source], det.sensor[sp.source], [None] * n_a, error, origin)


def sent_boxes(message: Message, outputs: list) -> list:
    """The late boxes each sender's message carries (A x (K, 6)): its kept O_j, or this frame's
    `outputs` (A x (K, 6)) moved by its pose error."""
    out = []
    for j, (late, boxes) in enumerate(zip(message.late, outputs)):
        if late is None and not message.pose_error[j].any():
            late = boxes
        elif late is None:
            n = len(boxes)
            late = move(
                boxes, np.repeat(message.pose_error[j : j + 1], n, 0), np.repeat(message.origin[j : j + 1], n, 0)
            )
        out.append(late)
    return out


def completed(message: Message, outputs: list) -> Message:
    """`message` with its late boxes: this frame's outputs O_j (A x (K, 6)) as sent."""
    return dataclasses.replace(message, late=sent_boxes(message, outputs))


def frame_link(perc: FramePerception, config: Config, inflight: deque) -> tuple[Link | None, Message | None]:
    """This frame's link (None when every effect is off) and the message its senders make (None
    without latency or pose noise). `inflight`: the last ``latency_frames`` completed messages,
    oldest first; the arriving one is the oldest (this frame's own without latency)."""
    if not config.channel.impaired:
        return None, None
    made = outgoing(perc, config)
    frame = perc.frame
    key = np.repeat(np.array([[frame.episode_seed, frame.index]], dtype=np.int64), len(frame.agent_pose), 0)
    arriving = inflight[0] if config.channel.latency_frames and inflight else made
    return Link(key, arriving), made


def merge_links(links: list, n_a: int) -> Link | None:
    """B scenes' links (each of `n_a` agents) as one for the merged exchange (agent b n_a + a)."""
    if links[0] is None or len(links) == 1:
        return links[0]
    key = np.concatenate([lk.frame_key for lk in links])
    msgs = [lk.message for lk in links]
    if msgs[0] is None:
        return Link(key, None)
    merged = Message(
        Splats.concat([m.splats for m in msgs]),
        np.concatenate([m.entry_agent + b * n_a for b, m in enumerate(msgs)]),
        np.concatenate([m.entry_sensor for m in msgs]),
        [x for m in msgs for x in m.late],
        np.concatenate([m.pose_error for m in msgs]),
        np.concatenate([m.origin for m in msgs]),
    )
    return Link(key, merged)


def with_message(perc: FramePerception, message: Message) -> FramePerception:
    """`perc` whose peers' entries are the message's (the receivers' own stay): the message's entries
    appended as agents A + j (``sent_offset = A``), which fusion reads for peer j."""
    n_a = len(perc.grids)
    return dataclasses.replace(
        perc,
        splats=Splats.concat([perc.splats, message.splats]),
        entry_agent=np.concatenate([perc.entry_agent, message.entry_agent + n_a]),
        entry_sensor=np.concatenate([perc.entry_sensor, message.entry_sensor]),
        sent_offset=n_a,
    )


def packet_loss(distance: np.ndarray, config: Config) -> np.ndarray:
    """Packet loss probability at sender-receiver distances (m): ``1 - (1 - loss) ** ((d / d_ref) ** n)``."""
    ch = config.channel
    return 1.0 - (1.0 - ch.loss) ** ((np.asarray(distance, dtype=np.float64) / ch.loss_ref_m) ** ch.loss_exponent)


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser (uint64, wrapping)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def uniform_hash(*keys: np.ndarray) -> np.ndarray:
    """Uniforms in [0, 1), one per row of the integer keys (each (N,)), a deterministic hash of them."""
    cols = np.broadcast_arrays(*[np.asarray(k, dtype=np.int64) for k in keys])
    h = np.zeros(cols[0].shape, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for k in cols:
            h = _mix(h ^ np.ascontiguousarray(k).view(np.uint64))
    return (h >> np.uint64(11)).astype(np.float64) / float(2**53)


def _lost(link: Link, perc: FramePerception, config: Config, stage: int, rec, sender, packet, n_scene: int):
    """(N,) bool: the packet items (receiver, sender agents; packet key columns) are lost."""
    pose = perc.frame.agent_pose
    d = np.hypot(*(pose[rec, :2] - pose[sender, :2]).T)
    key = link.frame_key[rec]
    u = uniform_hash(key[:, 0], key[:, 1], np.full(len(rec), stage), sender % n_scene, rec % n_scene, *packet)
    return u < packet_loss(d, config)


def lost_features(items: dict, perc: FramePerception, config: Config, link: Link, n_scene: int) -> np.ndarray:
    """(N,) bool: stage 1's items (:func:`delivery.delivered_cells`) lost on the way; `n_scene` agents a scene."""
    if not len(items["k"]):
        return np.zeros(0, dtype=bool)
    packet = (items["t"], items["wy"], items["wx"] // config.channel.cells_per_packet)
    return _lost(link, perc, config, 1, items["receiver"], items["sender"], packet, n_scene)


def lost_late(items: dict, perc: FramePerception, config: Config, link: Link, n_scene: int) -> np.ndarray:
    """(N,) bool: stage 2's late boxes (:func:`delivery.delivered_boxes`) lost on the way (a box
    travels in the packet of its centre's cell)."""
    if not len(items["k"]):
        return np.zeros(0, dtype=bool)
    cell, n = config.bev.cell_m, config.channel.cells_per_packet
    wy = np.floor(items["boxes"][:, 1] / cell).astype(np.int64)
    wx = np.floor(items["boxes"][:, 0] / cell).astype(np.int64)
    packet = (np.full(len(wy), -1), wy, wx // n)  # type -1: the late stream
    return _lost(link, perc, config, 2, items["receiver"], items["sender"], packet, n_scene)


def in_flight(config: Config) -> deque:
    """An empty queue of the messages in flight (the last ``latency_frames``)."""
    return deque(maxlen=max(1, config.channel.latency_frames))
