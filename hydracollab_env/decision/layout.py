"""The one owner of the observation and action layout: the spaces, the builders, the accessors.

P = peer slots (agents - 1, or ``comm.max_peers``), T = feature types (``config.feature_types``
order), H x W = the BEV grid; slot p of agent i is the frame's ``CommGeometry.slots[i][p]``
(``comm/geometry.py``: every other agent in order, or its K nearest within range; an empty slot
holds the receiver itself and is never live).

Observation of one agent (``gymnasium.spaces.Dict``), with any leading dims in a batch: the keys
of :func:`observation_keys`, each described in :data:`OBSERVATION_DOCS` (the spec page,
``docs/spec.md``, is generated from it by ``scripts/spec_page.py``; its spaces are
:func:`observation_space`'s).

Action of one agent: ``request`` MultiBinary (P T,) peer-major (index ``p T + t``), ``regions``
MultiDiscrete (P, H, W) in {0 nothing, 1 late, 2 intermediate}.

Policies, the mask rules and the credit read observations through the accessors
(:func:`own_maps`, :func:`peer_maps`, :func:`peer_mask`, :func:`available_types`,
:func:`budget`, :func:`channel_load`, :func:`message_age`, :func:`sensor_info`); the envs build them
with :func:`write_observations`.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..comm.geometry import CommGeometry, feature_bytes
from ..config import AGENT_KINDS, Config, agent_kind
from ..sensing.perception import FramePerception
from ..sensing.self_report import report_fields, report_sensors

KEYS = ("own", "peers", "peer_mask", "available", "budget")  # + channel, age, sensor_info, peer_identity, free_space
MAX_AGE_FRAMES = 100  # the ``age`` observation's scale: channel.latency_frames' largest value

#: key -> (when it is present, what it holds): the one description of each observation key
OBSERVATION_DOCS = {
    "own": ("always", "own confidence maps, (T, H, W) in [0, 1] (zeros for a type the agent lacks)"),
    "peers": (
        "always",
        "each peer slot's maps in the agent's grid, (P, T, H, W) in [0, 1] (zeros outside the peer's "
        "grid or for a peer out of comm range)",
    ),
    "peer_mask": ("always", "1 where the slot holds a peer in comm range, (P,)"),
    "available": (
        "always",
        "which types each agent has, own row first, flat ((P + 1) T,) (torchrl cannot convert a "
        "multi-dimensional MultiBinary)",
    ),
    "budget": ("always", "byte budget / most bytes a frame can cost, (1,) (1 = unlimited)"),
    "channel": (
        'channel.mode = "shared"',
        "the previous frame's channel load, air bytes / capacity, (1,) (0 after a reset)",
    ),
    "age": (
        "channel.latency_frames > 0",
        "age of the message each peer's features and boxes arrive in this frame, (P,), in frames / "
        f"{MAX_AGE_FRAMES} (min(latency_frames, frames into the episode); 0 for an empty slot)",
    ),
    "sensor_info": (
        "comm.sensor_info",
        "each live peer's report of its S sensors, (P, S, 3 + n): returns / 32, reach over the nominal range, "
        "degradation flag, then with comm.sensor_sectors = n its returns in each of n azimuth sectors around "
        "its heading over 32 / n, estimated from its own detections this frame (sensing/self_report.py; zeros "
        "for an empty slot or a sensor it lacks)",
    ),
    "peer_identity": (
        "comm.max_peers",
        "who sits in each slot this frame, (P, 2 + kinds): (agent index + 1) / A, distance / comm.range_m, "
        f"then one-hot kind {AGENT_KINDS} (zeros for an empty slot)",
    ),
    "free_space": (
        "comm.free_space",
        "where each of the agent's own S sensors sees the ground of its grid, (S, H, W): 1 seen (free or "
        "occupied), 0 unknown (beyond its reach, outside its field of view, behind a vehicle or in a blocked "
        "window sector; sensing/free_space.py)",
    ),
}


def dims(config: Config) -> tuple[int, int, int, int]:
    """(P, T, H, W) of `config`'s observations."""
    k = config.comm.max_peers
    p = len(config.agents.names) - 1 if k is None else int(k)
    return p, len(config.feature_types), config.bev.height, config.bev.width


def observation_keys(config: Config) -> tuple:
    """The observation keys of `config`, in order."""
    return (
        KEYS
        + (("channel",) if config.channel.mode == "shared" else ())
        + (("age",) if _aged(config) else ())
        + (("sensor_info",) if config.comm.sensor_info else ())
        + (("peer_identity",) if config.comm.max_peers is not None else ())
        + (("free_space",) if config.comm.free_space else ())
    )


def free_space_shape(config: Config) -> tuple:
    """(S, H, W): the ``free_space`` observation's shape."""
    _, _, h, w = dims(config)
    return (len(report_sensors(config)), h, w)


def peer_identity_shape(config: Config) -> tuple:
    """(P, 2 + kinds): the ``peer_identity`` observation's shape."""
    return (dims(config)[0], 2 + len(AGENT_KINDS))


def sensor_info_shape(config: Config) -> tuple:
    """(P, S, F): the ``sensor_info`` observation's shape (F: ``self_report.report_fields``)."""
    return (dims(config)[0], len(report_sensors(config)), len(report_fields(config)))


def _aged(config: Config) -> bool:
    return config.channel.latency_frames > 0


def observation_space(config: Config) -> spaces.Dict:
    """One agent's observation space (see the module docstring)."""
    p, t, h, w = dims(config)
    return spaces.Dict(
        {
            "own": spaces.Box(0.0, 1.0, (t, h, w), np.float32),
            "peers": spaces.Box(0.0, 1.0, (p, t, h, w), np.float32),
            "peer_mask": spaces.MultiBinary(p),
            "available": spaces.MultiBinary((p + 1) * t),
            "budget": spaces.Box(0.0, 1.0, (1,), np.float32),
            **({"channel": spaces.Box(0.0, 1.0, (1,), np.float32)} if config.channel.mode == "shared" else {}),
            **({"age": spaces.Box(0.0, 1.0, (p,), np.float32)} if _aged(config) else {}),
            **(
                {"sensor_info": spaces.Box(0.0, 1.0, sensor_info_shape(config), np.float32)}
                if config.comm.sensor_info
                else {}
            ),
            **(
                {"peer_identity": spaces.Box(0.0, 1.0, peer_identity_shape(config), np.float32)}
                if config.comm.max_peers is not None
                else {}
            ),
            **(
                {"free_space": spaces.Box(0.0, 1.0, free_space_shape(config), np.float32)}
                if config.comm.free_space
                else {}
            ),
        }
    )


def action_space(config: Config) -> spaces.Dict:
    """One agent's action space (see the module docstring)."""
    p, t, h, w = dims(config)
    return spaces.Dict(
        {
            "request": spaces.MultiBinary(p * t),
            "regions": spaces.MultiDiscrete(np.full((p, h, w), 3, dtype=np.int64)),
        }
    )


def state_space(config: Config) -> spaces.Box:
    """PettingZoo's global-state space: every agent's own maps stacked, Box[0, 1] (A * T, H, W) float32
    (PettingZoo asks for at most 3 dimensions)."""
    _, t, h, w = dims(config)
    return spaces.Box(0.0, 1.0, (len(config.agents.names) * t, h, w), np.float32)


def global_state(obs: dict) -> np.ndarray:
    """(B, A * T, H, W) float32 global states of batched observations (B, A, ...) (:func:`state_space`;
    row ``a * T + t``), a copy."""
    own = obs["own"]
    b, a, t, h, w = own.shape
    return np.array(own, dtype=np.float32).reshape(b, a * t, h, w)


def max_frame_bytes(config: Config) -> float:
    """The most intermediate bytes one receiver can get in a frame: every type of every slot in every cell."""
    p, _, h, w = dims(config)
    return float(p * h * w * feature_bytes(config).sum())


def budget_value(config: Config) -> np.ndarray:
    """(1,) float32: the ``budget`` observation (budget / :func:`max_frame_bytes`, 1 when unlimited)."""
    b = config.comm.budget_bytes
    return np.array([1.0 if b is None else min(1.0, b / max_frame_bytes(config))], dtype=np.float32)


def slot_rows(geo: CommGeometry) -> np.ndarray:
    """(A, P + 1) agent index of each agent's own row, then its peer slots (the ``available`` order)."""
    n_a = len(geo.live)
    return np.concatenate([np.arange(n_a)[:, None], np.array(geo.slots, dtype=np.int64).reshape(n_a, -1)], axis=1)


def filled_slots(geo: CommGeometry) -> np.ndarray:
    """(A, P) bool: the slot holds another agent (False: an empty slot of ``comm.max_peers``)."""
    rows = slot_rows(geo)
    return rows[:, 1:] != rows[:, :1]


def peer_identity(geo: CommGeometry, pose: np.ndarray, config: Config) -> np.ndarray:
    """(A, P, 2 + kinds) float32: the ``peer_identity`` observation from the frame's agent poses (A, >= 2)."""
    rows = slot_rows(geo)
    n_a, slots = len(rows), rows[:, 1:]
    kinds = np.array([AGENT_KINDS.index(agent_kind(n)) for n in config.agents.names], dtype=np.int64)
    dist = np.hypot(*(pose[slots, :2] - pose[:, None, :2]).transpose(2, 0, 1))
    out = np.zeros(slots.shape + (2 + len(AGENT_KINDS),), dtype=np.float32)
    out[..., 0] = (slots + 1) / n_a
    out[..., 1] = np.minimum(dist / config.comm.range_m, 1.0)
    out[..., 2:] = np.eye(len(AGENT_KINDS), dtype=np.float32)[kinds[slots]]
    return out * filled_slots(geo)[..., None]


def empty_observations(config: Config, lead: tuple, peers: np.ndarray | None = None) -> dict:
    """Fresh observation arrays with leading dims `lead` (e.g. (B, A)); `peers` an already filled
    (lead, P, T, H, W) buffer to hand out as ``peers``; ``budget`` is set, the rest unset."""
    p, t, h, w = dims(config)
    obs = {
        "own": np.empty(lead + (t, h, w), dtype=np.float32),
        "peers": np.empty(lead + (p, t, h, w), dtype=np.float32) if peers is None else peers,
        "peer_mask": np.empty(lead + (p,), dtype=np.int8),
        "available": np.empty(lead + ((p + 1) * t,), dtype=np.int8),
        "budget": np.broadcast_to(budget_value(config), lead + (1,)).copy(),
    }
    if config.channel.mode == "shared":
        obs["channel"] = np.empty(lead + (1,), dtype=np.float32)
    if _aged(config):
        obs["age"] = np.empty(lead + (p,), dtype=np.float32)
    if config.comm.sensor_info:
        obs["sensor_info"] = np.empty(lead + sensor_info_shape(config), dtype=np.float32)
    if config.comm.max_peers is not None:
        obs["peer_identity"] = np.empty(lead + peer_identity_shape(config), dtype=np.float32)
    if config.comm.free_space:
        obs["free_space"] = np.empty(lead + free_space_shape(config), dtype=np.float32)
    return obs


def write_observations(
    obs: dict,
    row: int,
    perc: FramePerception,
    geo: CommGeometry,
    load: float,
    age_frames: int = 0,
    reports: np.ndarray | None = None,
    config: Config | None = None,
    seen: np.ndarray | None = None,
) -> None:
    """Fill scene `row` of batched observations `obs` ((B, A, ...) arrays) from its frame's perception
    and comm geometry, its previous channel load, the age (frames) of the messages arriving this
    frame and the agents' sensor reports (A, S, 3) (``sensing.self_report.sensor_reports``; with
    ``sensor_info``), `config` (with ``peer_identity``) and the agents' free-space maps (A, S, H, W)
    (``sensing.free_space.seen_maps``; with ``free_space``) (peer maps and budget excepted: the frame
    source writes the peer maps into their buffer, the budget is constant)."""
    rows = slot_rows(geo)
    obs["own"][row] = perc.type_confidence
    obs["peer_mask"][row] = geo.live
    available = perc.type_available[rows]  # (A, P + 1, T)
    available[:, 1:] &= filled_slots(geo)[..., None]
    obs["available"][row] = available.reshape(len(rows), -1)
    if "channel" in obs:
        obs["channel"][row] = load
    if "age" in obs:
        obs["age"][row] = geo.live * np.float32(age_frames / MAX_AGE_FRAMES)
    if "sensor_info" in obs:
        obs["sensor_info"][row] = reports[rows[:, 1:]] * geo.live[..., None, None]
    if "peer_identity" in obs:
        obs["peer_identity"][row] = peer_identity(geo, perc.frame.agent_pose, config)
    if "free_space" in obs:
        obs["free_space"][row] = seen


def receiver_view(perc: FramePerception, geo: CommGeometry, receivers: list) -> dict:
    """The observation arrays the mask rules read (own, peers, peer_mask, available), (R, ...) for the
    listed receivers of a frame; needs the dense peer maps (``geo.peer_conf``)."""
    slots = np.array([geo.slots[i] for i in receivers], dtype=np.int64)
    avail = perc.type_available[np.concatenate([np.array(receivers)[:, None], slots], axis=1)]  # (R, P + 1, T)
    avail[:, 1:] &= filled_slots(geo)[receivers][..., None]  # an empty slot carries nothing
    return {
        "own": perc.type_confidence[receivers],
        "peers": geo.peer_conf[receivers],
        "peer_mask": geo.live[receivers],
        "available": avail.reshape(len(receivers), -1),
    }


# -- accessors: what policies read (one agent's dict or a batch with leading dims) ----------------
def shape_of(obs: dict) -> tuple[int, int, int, int]:
    """(P, T, H, W) of one agent's observation (or of each in a batch with leading dims)."""
    return tuple(np.shape(obs["peers"])[-4:])


def own_maps(obs: dict) -> np.ndarray:
    """(..., T, H, W) float32: the agent's own confidence maps."""
    return np.asarray(obs["own"])


def peer_maps(obs: dict) -> np.ndarray:
    """(..., P, T, H, W) float32: each peer slot's maps in the agent's grid."""
    return np.asarray(obs["peers"])


def peer_mask(obs: dict) -> np.ndarray:
    """(..., P) bool: the slot holds a peer in comm range."""
    return np.asarray(obs["peer_mask"], dtype=bool)


def available_types(obs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(own (..., T), peers (..., P, T)) bool: which feature types the agent and each slot carry."""
    p, t = shape_of(obs)[:2]
    return split_available(np.asarray(obs["available"], dtype=bool), p, t)


def split_available(available, n_peers: int, n_types: int) -> tuple:
    """The flat ``available`` (..., (P + 1) T) (a numpy array or a torch tensor, dtype kept) as
    (own (..., T), peers (..., P, T))."""
    av = available.reshape(*available.shape[:-1], n_peers + 1, n_types)
    return av[..., 0, :], av[..., 1:, :]


def budget(obs: dict) -> np.ndarray:
    """(...,) float64: this frame's byte budget / :func:`max_frame_bytes` (1 = unlimited)."""
    return np.asarray(obs["budget"], dtype=np.float64)[..., 0]


def channel_load(obs: dict) -> np.ndarray:
    """(...,) float64: the previous frame's channel load (shared channel only; KeyError otherwise)."""
    return np.asarray(obs["channel"], dtype=np.float64)[..., 0]


def sensor_info(obs: dict) -> np.ndarray | None:
    """(..., P, S, 3) float32: each peer's sensor report (returns, reach, flag), or None without ``sensor_info``."""
    return None if "sensor_info" not in obs else np.asarray(obs["sensor_info"], dtype=np.float32)


def message_age(obs: dict) -> np.ndarray:
    """(..., P) float64: the age in frames of each peer's message arriving this frame (0 without latency)."""
    if "age" not in obs:
        return np.zeros(np.shape(obs["peer_mask"]))
    return np.asarray(obs["age"], dtype=np.float64) * MAX_AGE_FRAMES


# -- the flat form: one Box observation and one MultiDiscrete action, for libraries without Dict spaces --
def flat_observation_space(config: Config) -> spaces.Box:
    """Box[0, 1] (N,) float32: the observation keys in :func:`observation_keys` order (own, peers,
    peer_mask, available, budget[, channel]; not the Dict space's sorted order), each flattened (C
    order) and concatenated."""
    n = sum(int(np.prod(s.shape)) for s in observation_space(config).spaces.values())
    return spaces.Box(0.0, 1.0, (n,), np.float32)


def flatten_observation(obs: dict, config: Config) -> np.ndarray:
    """(..., N) float32 of one observation or a batch (leading dims ``...``), the layout of
    :func:`flat_observation_space`."""
    lead = np.shape(obs["peers"])[:-4]
    parts = [np.asarray(obs[k], dtype=np.float32).reshape(*lead, -1) for k in observation_keys(config)]
    return np.concatenate(parts, axis=-1)


def check_flat(flat, allowed: tuple = (False, True, "action")):
    """`flat` when it is exactly one of `allowed` (the bools themselves: 1, 1.0 or ``np.True_`` are not
    True), else a ValueError naming what was given."""
    ok = any(flat is v if isinstance(v, bool) else (isinstance(flat, str) and flat == v) for v in allowed)
    if not ok:
        raise ValueError(f"flat: expected one of {allowed}, got {flat!r} ({type(flat).__name__})")
    return flat


def flat_action_space(config: Config) -> spaces.MultiDiscrete:
    """MultiDiscrete (P T + P H W,): ``request`` (P T entries in {0, 1}, peer-major) then ``regions``
    (P H W entries in {0, 1, 2}, C order over (slot, row, col))."""
    p, t, h, w = dims(config)
    return spaces.MultiDiscrete(np.concatenate([np.full(p * t, 2), np.full(p * h * w, 3)]).astype(np.int64))


def flatten_action(action: dict) -> np.ndarray:
    """A Dict action (or a batch: leading dims ``...``) -> its flat form (..., P T + P H W) int64."""
    req = np.asarray(action["request"])
    reg = np.asarray(action["regions"])
    lead = req.shape[:-1]
    return np.concatenate([req.reshape(*lead, -1), reg.reshape(*lead, -1)], axis=-1).astype(np.int64)


def unflatten_action(flat: np.ndarray, config: Config) -> dict:
    """A flat action (..., P T + P H W) -> the Dict action: request (..., P T), regions (..., P, H, W), views of
    `flat` in its own dtype (no cast: the env's action parser checks the values, then casts)."""
    p, t, h, w = dims(config)
    flat = np.asarray(flat)
    if flat.shape[-1:] != (p * t + p * h * w,):
        raise ValueError(
            f"flat action: expected a last dim of {p * t + p * h * w} (P T + P H W), got shape {flat.shape}"
        )
    lead = flat.shape[:-1]
    return {"request": flat[..., : p * t], "regions": flat[..., p * t :].reshape(*lead, p, h, w)}
