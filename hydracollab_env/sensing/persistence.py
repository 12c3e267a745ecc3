"""Errors that persist (fidelity III): what a frame's sensor errors keep from the frames before it.

Real sensing errors are not drawn fresh every frame; these processes give them memory, each off
at its knob's zero (v1: every error i.i.d. per frame):

- **First-order autoregression** (:func:`ar1_series`): ``z_0 = e_0``, ``z_k = rho z_(k-1) +
  sqrt(1 - rho^2) e_k`` with e i.i.d. N(0, 1): stationary N(0, 1) at every frame, lag-1
  correlation rho. A detection's centre offset (``sensors.offset_correlation``) and a sender's
  Gauss-Markov pose drift (``channel.pose_drift_*``, rho = exp(-scene.frame_dt_s / tau): the discrete
  first-order Gauss-Markov process; :mod:`comm.link`) are such series. Innovations come from a
  generator seeded by the series' key and the frame, so any frame is computed from the episode's
  start and the same key gives the same series, live, replayed or batched.
- **Window blockage** (:func:`blocked_sectors`, :func:`outside_blockage`): per (episode, agent,
  sensor) a lidar window or radome is blocked over one azimuth sector (relative to the agent's
  heading) with probability ``blockage_prob``; inside it a return survives with
  ``blockage_transmission``: a target there stays missed, frame after frame, and the sector's
  return counts show it (``comm.sensor_sectors``, :mod:`self_report`).
- **Radar ghosts that persist** (:func:`ghost_draws`, ``sensors.radar.persistent_ghosts``): a
  multipath ghost exists because of geometry (a reflecting wall, a truck's body), so whether a
  detected vehicle casts one, and where behind a truck it lies, is drawn once per (episode, agent,
  vehicle[, wall]): the ghost is there frame after frame while the geometry holds, and gone when
  the vehicle is not detected or the specular point leaves the wall.
"""

from __future__ import annotations

import functools
from collections import OrderedDict

import numpy as np

BLOCKAGE_SEED_TAG = 0xB10C  # seeds the episode's blocked sectors with (episode seed, sensor)
SURVIVAL_SEED_TAG = 0x5A7E  # seeds a frame's survival draws inside blocked sectors
OFFSET_SEED_TAG = 0x0FF5  # seeds the innovations of the detections' AR(1) centre offsets
GHOST_SEED_TAG = 0x6057  # seeds the episode's persistent radar ghosts with (episode seed)
MAX_TRUCK_GHOSTS = 8  # ghosts one detected truck casts at most (persistent ghosts; Poisson means are ~1.5)
MAX_CACHED_SERIES = 512  # episodes x sensors whose series stay in memory

_series: OrderedDict = OrderedDict()  # key -> list of per-frame arrays, frames 0.. computed so far


def ar1_series(key: tuple, shape: tuple, rho: float, frame: int) -> np.ndarray:
    """The AR(1) series of `key` (a tuple of ints seeding its innovations) at `frame` (>= 0): an
    array of `shape`, each element stationary N(0, 1) with lag-1 correlation `rho` (see the module
    docstring). Frames are computed forward from 0 and cached per key (read-only arrays)."""
    if frame < 0:
        raise ValueError(f"ar1_series frame: expected >= 0, got {frame}")
    k = (tuple(int(x) for x in key), tuple(shape), float(rho))
    done = _series.pop(k, None) or []
    _series[k] = done
    if len(_series) > MAX_CACHED_SERIES:
        _series.popitem(last=False)
    c = np.sqrt(1.0 - rho * rho)
    while len(done) <= frame:
        e = np.random.default_rng([*k[0], len(done)]).standard_normal(shape)
        z = e if not done else rho * done[-1] + c * e
        z.flags.writeable = False
        done.append(z)
    return done[frame]


def ar1_reference(innovations: np.ndarray, rho: float) -> np.ndarray:
    """Plain-loop reference of the recursion: innovations (F, ...) -> series (F, ...)."""
    out = np.empty_like(innovations, dtype=np.float64)
    for k in range(len(innovations)):
        out[k] = innovations[k] if k == 0 else rho * out[k - 1] + np.sqrt(1 - rho * rho) * innovations[k]
    return out


@functools.lru_cache(maxsize=4096)
def _sector_draws(episode_seed: int, sensor: int, n_agents: int) -> np.ndarray:
    """(A, 2) uniforms of the episode's blockage per agent: [is blocked, sector centre] (read only)."""
    u = np.random.default_rng([episode_seed, BLOCKAGE_SEED_TAG, sensor]).random((n_agents, 2))
    u.flags.writeable = False
    return u


def blocked_sectors(episode_seed: int, sensor: int, n_agents: int, prob: float, width_deg: float) -> np.ndarray:
    """(A, 2) each agent's blocked sector of `sensor` (index into SENSOR_KINDS) this episode:
    [centre, half width], rad, the centre relative to the agent's heading; half width 0: not blocked."""
    u = _sector_draws(int(episode_seed), int(sensor), int(n_agents))
    out = np.zeros((n_agents, 2))
    blocked = u[:, 0] < prob
    out[:, 0] = (2.0 * u[:, 1] - 1.0) * np.pi
    out[:, 1] = np.where(blocked, np.radians(width_deg) / 2, 0.0)
    return out


@functools.lru_cache(maxsize=256)
def ghost_draws(episode_seed: int, n_agents: int, n_targets: int, n_walls: int, truck_rate: float) -> tuple:
    """The episode's persistent ghost draws (read only): wall uniforms (A, N, W) (a ghost of target t
    behind wall w for agent a where < ``wall_ghost_prob``), truck ghost counts (A, N) ~ Poisson(truck_rate)
    (at most :data:`MAX_TRUCK_GHOSTS`), and each truck ghost's extra range (A, N, G) U(3, 8) m and bearing
    offset (A, N, G) N(0, 0.05) rad."""
    rng = np.random.default_rng([episode_seed, GHOST_SEED_TAG])
    out = (
        rng.random((n_agents, n_targets, n_walls)),
        np.minimum(rng.poisson(truck_rate, (n_agents, n_targets)), MAX_TRUCK_GHOSTS),
        rng.uniform(3.0, 8.0, (n_agents, n_targets, MAX_TRUCK_GHOSTS)),
        rng.normal(0.0, 0.05, (n_agents, n_targets, MAX_TRUCK_GHOSTS)),
    )
    for x in out:
        x.flags.writeable = False
    return out


def in_sector(pose: np.ndarray, xy: np.ndarray, agent: np.ndarray, sectors: np.ndarray) -> np.ndarray:
    """(K,) bool: point xy (K, 2) (world m) lies in the blocked sector (A, 2) of its agent (K,) with
    pose (A, 3) [x, y, yaw]; a point at the sensor itself is not."""
    p = pose[agent]
    bearing = np.arctan2(xy[:, 1] - p[:, 1], xy[:, 0] - p[:, 0]) - p[:, 2] - sectors[agent, 0]
    off = np.abs((bearing + np.pi) % (2 * np.pi) - np.pi)
    return off < sectors[agent, 1]


def in_sector_reference(pose: np.ndarray, xy: np.ndarray, agent: np.ndarray, sectors: np.ndarray) -> np.ndarray:
    """Plain-loop reference of :func:`in_sector` (angles compared on the unit circle)."""
    out = np.zeros(len(xy), dtype=bool)
    for k in range(len(xy)):
        a = agent[k]
        bearing = np.arctan2(xy[k, 1] - pose[a, 1], xy[k, 0] - pose[a, 0])
        centre = pose[a, 2] + sectors[a, 0]
        cos_off = np.cos(bearing) * np.cos(centre) + np.sin(bearing) * np.sin(centre)
        out[k] = sectors[a, 1] > 0 and cos_off > np.cos(sectors[a, 1])
    return out


def outside_blockage(
    rng: np.random.Generator,
    pose: np.ndarray,
    xy: np.ndarray,
    agent: np.ndarray,
    sectors: np.ndarray,
    transmission: float,
) -> np.ndarray:
    """(K,) bool keep mask of returns at xy (K, 2) of agents (K,): outside the agent's blocked
    sector, or inside it and surviving (one uniform of `rng` per return < `transmission`)."""
    u = rng.random(len(xy))
    return ~in_sector(pose, xy, agent, sectors) | (u < transmission)
