"""What happens to a message between sender and receiver: packet loss, latency, pose error.

All three are off by default (``channel.loss``, ``channel.latency_frames``, ``channel.pose_noise_m``
/ ``pose_noise_deg`` = 0) and then the exchange takes its exact path, untouched; they apply on
independent links and on the shared channel alike (config :class:`~config.ChannelConfig`).

- **Pose error.** Each sender's pose estimate per frame is off by (dx, dy, dyaw)
  (:func:`pose_errors`): a constant bias per (episode, sender) (``pose_bias_*``), plus a
  first-order Gauss-Markov drift (``pose_drift_*``: an AR(1) series over the episode's frames
  with rho = exp(-scene.frame_dt_s / tau), started from its stationary law; ``sensing/persistence.py``),
  plus a per-frame Gaussian jitter (``pose_noise_*``, seeded by the frame and
  ``sensors.noise_draw``). Bias and drift are the slowly varying part a receiver could learn a
  sender by; they stay on another noise draw. A receiver places the sender's message with it:
  its detections, hence its feature entries, are re-splatted moved by the error about the
  sender's position (:func:`outgoing`), and its late boxes O_j are moved alike (:func:`sent_boxes`).
  The confidence maps of the request round (the observation) stay the sender's true ones.
- **Latency.** With ``latency_frames = k`` the messages a receiver fuses at frame t were made
  at t - k: the senders' feature entries and O_j of then (objects have moved since). The env
  keeps the last k messages in flight; the first k frames of an episode get the oldest there is
  (frame 0's). Every message carries its capture frame and is placed with its senders' poses
  (and pose errors) of that frame.
- **Compensation** (config ``fusion``, :class:`~config.FusionConfig`). With ``compensation =
  "velocity"`` (default) each sender estimates the motion per frame of its detections (per sensor)
  and of its outputs O_j from its own previous frame (:class:`SenderMemory`; greedy closest-centre
  association, :func:`estimate_motion`, projected on each box's heading, :func:`along_heading`),
  and the receiver moves the message's detections (re-splatted: the feature entries' geometry) and
  late boxes by motion x age (:func:`arrived`), as TCLF moves late boxes. ``age_weight`` scales an
  aged message's evidence and geometry weights by :func:`age_weights`. At age 0 nothing changes.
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

import numba
import numpy as np

from ..config import SENSOR_KINDS, Config
from ..sensing.bev import Splats, splat
from ..sensing.perception import FramePerception, geometry_weights, mount_heights
from ..sensing.persistence import ar1_series
from ..sensing.sensors import Detections
from ..world.scene import Frame
from .delivery import ItemTable

POSE_SEED_TAG = 0x905E  # seeds each frame's pose jitter with (episode seed, frame)
POSE_BIAS_TAG = 0x0B1A  # seeds each episode's pose biases with (episode seed)
POSE_DRIFT_TAG = 0x0D21  # seeds the innovations of each episode's pose drift with (episode seed, frame)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


MAX_SPEED_MPS = 45.0  # the association gate: no road user moves faster between two frames (162 km/h)


@dataclass(frozen=True)
class Message:
    """What the A senders of one frame put on the air, as their receivers place it: world frame,
    with each sender's pose estimate of the capture frame (its pose error applied)."""

    splats: Splats  # the senders' feature entries
    entry_agent: np.ndarray  # (M,) sender of each entry
    entry_sensor: np.ndarray  # (M,) its sensor (index into SENSOR_KINDS)
    late: list  # A x (K, 6): each sender's O_j as sent, or None: this frame's, to be moved at the exchange
    pose_error: np.ndarray  # (A, 3) [dx, dy (m), dyaw (rad)] of each sender's pose estimate
    origin: np.ndarray  # (A, 2) each sender's position (the yaw error turns about it), world m
    capture: np.ndarray | None = None  # (A,) int frame index each sender captured it at (None: this frame)
    detections: Detections | None = (
        None  # the entries' detections as placed (kept while in flight: re-splatted on arrival)
    )
    weights: np.ndarray | None = None  # (K, 3) their geometry weights
    motion: np.ndarray | None = None  # (K, 2) each detection's motion per frame (m, world) as its sender estimates it
    late_motion: list | None = None  # A x (K, 2) the same for each sender's late boxes


@dataclass(frozen=True)
class Link:
    """The link effects of one exchange (A agents; the vector env's B scenes concatenated)."""

    frame_key: np.ndarray  # (A, 2) int64 [episode seed, frame index] of each agent's scene: seeds the losses
    message: Message | None  # the messages arriving (latency, pose error); None: this frame's own, exact


@dataclass(frozen=True)
class SenderMemory:
    """What each sender of a scene keeps of its previous frame to estimate its objects' motion."""

    detections: Detections  # its sensors' detections then (world frame, its own pose)
    outputs: list  # A x (K, 6) its outputs O_j then


def _scale(m: float, deg: float) -> np.ndarray:
    return np.array([m, m, np.radians(deg)])


def pose_errors(frame: Frame, config: Config) -> np.ndarray:
    """(A, 3) each sender's pose error [dx, dy (m), dyaw (rad)] in `frame`: bias + drift + jitter
    (each zero when off; all off: zeros)."""
    ch = config.channel
    n_a = len(frame.agent_pose)
    out = np.zeros((n_a, 3))
    if ch.pose_noise_m or ch.pose_noise_deg:
        draw = config.sensors.noise_draw
        rng = np.random.default_rng([POSE_SEED_TAG, frame.episode_seed, frame.index] + ([draw] if draw else []))
        out = rng.standard_normal((n_a, 3)) * _scale(ch.pose_noise_m, ch.pose_noise_deg)
    if ch.pose_bias_m or ch.pose_bias_deg:
        bias = np.random.default_rng([POSE_BIAS_TAG, frame.episode_seed]).standard_normal((n_a, 3))
        out = out + bias * _scale(ch.pose_bias_m, ch.pose_bias_deg)
    if ch.pose_drift_m or ch.pose_drift_deg:
        rho = float(np.exp(-config.scene.frame_dt_s / ch.pose_drift_tau_s))
        drift = ar1_series((POSE_DRIFT_TAG, int(frame.episode_seed)), (n_a, 3), rho, int(frame.index))
        out = out + drift * _scale(ch.pose_drift_m, ch.pose_drift_deg)
    return out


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


def turn(vectors: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Vectors (K, 2) turned by angles (K,) (a motion as a sender with a yaw error reports it)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * vectors[:, 0] - s * vectors[:, 1], s * vectors[:, 0] + c * vectors[:, 1]], axis=1)


def estimate_motion(
    now: np.ndarray, now_group: np.ndarray, before: np.ndarray, before_group: np.ndarray, gate_m: float
):
    """(K, 2) each box's motion over one frame (m): boxes `now` (K, >=2) associated with boxes
    `before` (K', >=2) of their own group (sender, sensor) by greedy closest-centre matching within
    `gate_m` (CenterPoint's tracker, Yin et al. CVPR 2021, without a prior velocity: the closest
    pair first, each box matched once); an unmatched box (a new object) has zero motion.
    :func:`estimate_motion_reference` is its plain loop."""
    return _greedy_motion(
        np.ascontiguousarray(now[:, :2], dtype=np.float64),
        np.ascontiguousarray(now_group, dtype=np.int64),
        np.ascontiguousarray(before[:, :2], dtype=np.float64),
        np.ascontiguousarray(before_group, dtype=np.int64),
        float(gate_m) ** 2,
    )


def estimate_motion_reference(now, now_group, before, before_group, gate_m: float) -> np.ndarray:
    """Plain-loop reference of :func:`estimate_motion`."""
    pairs = sorted(
        (float(np.sum((now[i, :2] - before[j, :2]) ** 2)), i, j)
        for i in range(len(now))
        for j in range(len(before))
        if now_group[i] == before_group[j] and np.sum((now[i, :2] - before[j, :2]) ** 2) <= gate_m**2
    )
    out, used_i, used_j = np.zeros((len(now), 2)), set(), set()
    for _, i, j in pairs:
        if i not in used_i and j not in used_j:
            used_i.add(i), used_j.add(j)
            out[i] = now[i, :2] - before[j, :2]
    return out


@numba.njit(cache=True)
def _greedy_motion(now, now_group, before, before_group, gate2):
    """Kernel of :func:`estimate_motion`: candidate pairs within the gate sorted by (distance, i, j)."""
    n, m = now.shape[0], before.shape[0]
    d2 = np.empty(n * m)
    pi = np.empty(n * m, dtype=np.int64)
    pj = np.empty(n * m, dtype=np.int64)
    c = 0
    for i in range(n):
        for j in range(m):
            if now_group[i] != before_group[j]:
                continue
            d = (now[i, 0] - before[j, 0]) ** 2 + (now[i, 1] - before[j, 1]) ** 2
            if d <= gate2:
                d2[c], pi[c], pj[c] = d, i, j
                c += 1
    order = np.argsort(d2[:c], kind="mergesort")  # stable: ties in (i, j) order, as the reference
    out = np.zeros((n, 2))
    used_i = np.zeros(n, dtype=np.bool_)
    used_j = np.zeros(m, dtype=np.bool_)
    for q in order:
        i, j = pi[q], pj[q]
        if not used_i[i] and not used_j[j]:
            used_i[i], used_j[j] = True, True
            out[i, 0], out[i, 1] = now[i, 0] - before[j, 0], now[i, 1] - before[j, 1]
    return out


def along_heading(motion: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Motions (K, 2) projected on their boxes' heading axes (yaws (K,), rad): a road vehicle moves
    along its heading up to its slip angle (the kinematic bicycle model, Rajamani, *Vehicle Dynamics
    and Control*, 2012, sec. 2.2; highway-env's vehicles follow it), so the across-heading part of a
    two-frame difference is the detections' noise. The axis's sign does not matter."""
    axis = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    return np.sum(motion * axis, axis=1, keepdims=True) * axis


def _gate_m(config: Config) -> float:
    return MAX_SPEED_MPS * config.scene.frame_dt_s


def _compensating(config: Config) -> bool:
    return config.channel.latency_frames > 0 and config.fusion.compensation == "velocity"


def outgoing(perc: FramePerception, config: Config, memory: SenderMemory | None = None) -> Message | None:
    """The message `perc`'s senders make this frame (late boxes still to come: None), or None when
    neither latency nor pose noise is on. With latency and ``fusion.compensation = "velocity"``
    each sender estimates its detections' motion from `memory` (its previous frame; None at an
    episode's start: no motion known) per sensor (:func:`estimate_motion`)."""
    ch = config.channel
    if ch.latency_frames == 0 and not ch.pose_error_on:
        return None
    frame = perc.frame
    error, origin = pose_errors(frame, config), frame.agent_pose[:, :2].copy()
    n_a = len(origin)
    capture = np.full(n_a, frame.index, dtype=np.int64)
    det = perc.detections
    kept = ch.latency_frames > 0  # the detections travel on, for the arrival to re-place them
    motion = np.zeros((len(det.boxes), 2))
    if _compensating(config) and memory is not None:
        n_s = len(SENSOR_KINDS)
        before = memory.detections
        motion = estimate_motion(
            det.boxes, det.agent * n_s + det.sensor, before.boxes, before.agent * n_s + before.sensor, _gate_m(config)
        )
        motion = along_heading(motion, det.boxes[:, 4])
    weights = geometry_weights(det, frame, config, mount_heights(config)) if (kept or error.any()) else None
    if not error.any():
        sp, agent, sensor, placed = perc.splats, perc.entry_agent, perc.entry_sensor, det
    else:
        placed = Detections(move(det.boxes, error[det.agent], origin[det.agent]), det.agent, det.sensor)
        motion = turn(motion, error[det.agent, 2])
        sp = splat(placed.boxes, config.bev.cell_m, weights)
        agent, sensor = det.agent[sp.source], det.sensor[sp.source]
    return Message(
        sp,
        agent,
        sensor,
        [None] * n_a,
        error,
        origin,
        capture,
        placed if kept else None,
        weights if kept else None,
        motion if kept else None,
    )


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


def completed(message: Message, outputs: list, config: Config, memory: SenderMemory | None = None) -> Message:
    """`message` with its late boxes: this frame's outputs O_j (A x (K, 6)) as sent, and, when
    compensating, each one's motion as its sender estimates it from its previous outputs in `memory`."""
    late_motion = [np.zeros((len(b), 2)) for b in outputs]
    if _compensating(config) and memory is not None:
        gate = _gate_m(config)
        for j, (now, before) in enumerate(zip(outputs, memory.outputs)):
            if len(now) and len(before):
                m = along_heading(
                    estimate_motion(now, np.zeros(len(now)), before, np.zeros(len(before)), gate), now[:, 4]
                )
                late_motion[j] = turn(m, np.full(len(m), message.pose_error[j, 2]))
    return dataclasses.replace(message, late=sent_boxes(message, outputs), late_motion=late_motion)


def age_weights(age_frames: np.ndarray, config: Config) -> np.ndarray:
    """Each message's weight in the receiver's fusion at its age (frames): ``1 / (1 + (a / tau) ** 2)``,
    a the age in seconds and tau ``fusion.age_weight`` (0: every weight 1; see :class:`config.FusionConfig`)."""
    tau = config.fusion.age_weight
    if tau == 0:
        return np.ones(len(age_frames))
    a = np.asarray(age_frames, dtype=np.float64) * config.scene.frame_dt_s
    return 1.0 / (1.0 + (a / tau) ** 2)


def arrived(message: Message, index: int, config: Config) -> Message:
    """`message` as its receivers fuse it at frame `index`, aged ``index - capture`` frames: with
    ``fusion.compensation = "velocity"`` its detections (hence its feature entries) and its late boxes
    moved by motion x age; with ``fusion.age_weight`` their evidence and geometry weights scaled by
    :func:`age_weights` (late boxes: score s -> 1 - (1 - s) ** w). At age 0 it is `message` itself."""
    if message.capture is None or message.detections is None:
        return message
    age = index - message.capture  # (A,) frames
    if not age.any():
        return message
    w = age_weights(age, config)
    shift = config.fusion.compensation == "velocity" and (
        message.motion.any() or any(m.any() for m in (message.late_motion or []))
    )
    if not shift and not config.fusion.age_weight:
        return message
    det = message.detections
    moved = det.boxes.copy()
    if shift:
        moved[:, :2] += message.motion * age[det.agent, None]
    sp = splat(moved, config.bev.cell_m, message.weights)
    if config.fusion.age_weight:
        sp = dataclasses.replace(sp, values=sp.values * w[det.agent[sp.source], None])
    late = []
    for j, boxes in enumerate(message.late):
        boxes = boxes.copy()
        if shift and message.late_motion is not None:
            boxes[:, :2] += message.late_motion[j] * age[j]
        if config.fusion.age_weight:
            boxes[:, 5] = 1.0 - (1.0 - boxes[:, 5]) ** w[j]
        late.append(boxes)
    return dataclasses.replace(
        message, splats=sp, entry_agent=det.agent[sp.source], entry_sensor=det.sensor[sp.source], late=late
    )


def frame_link(
    perc: FramePerception, config: Config, inflight: deque, memory: SenderMemory | None = None
) -> tuple[Link | None, Message | None]:
    """This frame's link (None when every effect is off) and the message its senders make (None
    without latency or pose noise). `inflight`: the last ``latency_frames`` completed messages,
    oldest first; the arriving one is the oldest (this frame's own without latency), as it
    arrives (:func:`arrived`). `memory`: the senders' previous frame (:func:`outgoing`)."""
    if not config.channel.impaired:
        return None, None
    made = outgoing(perc, config, memory)
    frame = perc.frame
    key = np.repeat(np.array([[frame.episode_seed, frame.index]], dtype=np.int64), len(frame.agent_pose), 0)
    arriving = inflight[0] if config.channel.latency_frames and inflight else made
    return Link(key, None if arriving is None else arrived(arriving, frame.index, config)), made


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


def lost_items(items: ItemTable, perc: FramePerception, config: Config, link: Link, n_scene: int) -> np.ndarray:
    """(N,) bool: a stage's delivered items (:func:`delivery.delivered_cells` / ``delivered_boxes``) lost
    on the way; `n_scene` agents a scene. A packet is a run of ``cells_per_packet`` world cells of one
    type along a lattice row; a late box travels in the packet of its centre's cell (type -1: the late stream)."""
    if not len(items):
        return np.zeros(0, dtype=bool)
    packet = (items.t, items.wy, items.wx // config.channel.cells_per_packet)
    return _lost(link, perc, config, items.stage, items.receiver, items.sender, packet, n_scene)


def in_flight(config: Config) -> deque:
    """An empty queue of the messages in flight (the last ``latency_frames``)."""
    return deque(maxlen=max(1, config.channel.latency_frames))
