"""Sensor models: what each agent's lidar, 4D radar and cameras report in one frame.

Geometry first (:func:`visibility`): every target's range, bearing and the
fraction of its angular extent not hidden behind a nearer vehicle or building,
with the sensor's mount height (a drone's altitude) deciding whether a ray clears
an occluder's roof. Then each sensor (:func:`sense`) turns visibility into
detections: a detection probability falling with range and hidden fraction,
position / size / yaw noise growing with range, misses, false positives and, for
radar, multipath clutter along the road edges and around large vehicles. Cameras
see inside a pinhole frustum from the drone (azimuth, depression, fields of view)
and their error lies mostly along the viewing ray (monocular depth), growing with
slant range. Weather shortens lidar and camera range and adds their noise; radar
ignores it.

Detections are ``(K, 6)`` float64 ``[x, y, length, width, yaw, score]`` in the
world frame. All noise of a frame comes from one generator seeded by (episode
seed, frame index) (and ``sensors.noise_draw`` when it is not 0: an independent
draw of the same frames), drawn in a fixed order, so live and replayed frames give
identical detections. The errors that persist (fidelity III: AR(1) centre offsets,
blocked window sectors; :mod:`persistence`) have generators of their own, and are
off at their knobs' zeros.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from ..config import CAMERAS, SENSOR_KINDS, Config
from ..scenarios.roads import RoadLayout, road_layout
from ..world.boxes import corners_into
from ..world.scene import Frame
from ..world.weather import episode_weather
from .persistence import (
    OFFSET_SEED_TAG,
    SURVIVAL_SEED_TAG,
    ar1_series,
    blocked_sectors,
    ghost_draws,
    outside_blockage,
)


@dataclass(frozen=True)
class Visibility:
    """Geometry of every box as seen from every agent."""

    distance: np.ndarray  # (A, N) centre distance, m
    bearing: np.ndarray  # (A, N) world bearing of the centre, rad
    visible: np.ndarray  # (A, N) visible fraction in [0, 1]; 0 for an agent's own box


@dataclass(frozen=True)
class Detections:
    """All detections of all agents' sensors in one frame."""

    boxes: np.ndarray  # (K, 6) [x, y, length, width, yaw, score], world frame
    agent: np.ndarray  # (K,) int agent index
    sensor: np.ndarray  # (K,) int index into SENSOR_KINDS

    def of(self, agent: int, sensor: str) -> np.ndarray:
        return self.boxes[(self.agent == agent) & (self.sensor == SENSOR_KINDS.index(sensor))]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _angular_extent(boxes: np.ndarray, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (N, >=5) seen from origins (A, >=2) -> distance, bearing, lo, hi, each (A, N):
    centre distance (m) and world bearing (rad), and the corners' bearings relative to it."""
    return _extent_kernel(
        np.ascontiguousarray(boxes, dtype=np.float64), np.ascontiguousarray(origins[:, :2], dtype=np.float64)
    )


@numba.njit(cache=True)
def _extent_kernel(boxes, origins):
    n_a, n = origins.shape[0], boxes.shape[0]
    dist, bearing = np.empty((n_a, n)), np.empty((n_a, n))
    lo, hi = np.empty((n_a, n)), np.empty((n_a, n))
    corners = np.empty((4, 2))
    for a in range(n_a):
        for t in range(n):
            rx, ry = boxes[t, 0] - origins[a, 0], boxes[t, 1] - origins[a, 1]
            dist[a, t], bearing[a, t] = np.hypot(rx, ry), np.arctan2(ry, rx)
            corners_into(boxes[t], origins[a, 0], origins[a, 1], corners)
            lo[a, t], hi[a, t] = np.inf, -np.inf
            for k in range(4):
                delta = (np.arctan2(corners[k, 1], corners[k, 0]) - bearing[a, t] + np.pi) % (2 * np.pi) - np.pi
                lo[a, t], hi[a, t] = min(lo[a, t], delta), max(hi[a, t], delta)
    return dist, bearing, lo, hi


def _with_buildings(frame: Frame, layout: RoadLayout | None) -> tuple[np.ndarray, np.ndarray]:
    """Vehicles then buildings: boxes (N + B, 5), heights (N + B,)."""
    if layout is None or len(layout.buildings) == 0:
        return frame.boxes, frame.heights
    return np.concatenate([frame.boxes, layout.buildings]), np.concatenate([frame.heights, layout.building_heights])


def visibility(frame: Frame, mount_heights: np.ndarray, samples: int, layout: RoadLayout | None = None) -> Visibility:
    """Visible fraction of each vehicle from each agent, mount heights (A,) in m.

    A box is hidden along a ray where a nearer vehicle (or a building of `layout`)
    covers that bearing and is tall enough that the ray from the sensor to the
    target's mid-height passes below its roof; `samples` rays spread over the
    target's angular extent (a compiled loop over agent, target, the occluders that
    can overlap it in angle, and rays). Arrays are (A, N) over the frame's vehicles.
    """
    n_vehicles = len(frame.boxes)
    boxes, h = _with_buildings(frame, layout)
    dist, bearing, lo, hi = _angular_extent(boxes, frame.agent_pose)
    visible = _visible_fraction(
        dist,
        bearing,
        lo,
        hi,
        h,
        np.asarray(mount_heights, dtype=np.float64),
        frame.agent_vehicle.astype(np.int64),
        n_vehicles,
        samples,
    )
    return Visibility(dist[:, :n_vehicles], bearing[:, :n_vehicles], visible)


@numba.njit(cache=True)
def _visible_fraction(dist, bearing, lo, hi, heights, mount, own, n_targets, samples):
    """(A, n_targets) visible fraction; arrays (A, N) over targets then other occluders, heights (N,)."""
    n_a, n = dist.shape
    out = np.zeros((n_a, n_targets))
    occluders = np.empty(n, dtype=np.int64)
    gaps = np.empty(n)
    for a in range(n_a):
        for t in range(n_targets):
            if t == own[a]:
                continue
            n_occ = 0
            for o in range(n):  # nearer, tall enough for the ray to the target's mid-height, overlapping in angle
                ratio = dist[a, o] / max(dist[a, t], 1e-9)
                if o == own[a] or not ratio < 1.0 or not mount[a] - (mount[a] - heights[t] / 2) * ratio < heights[o]:
                    continue
                gap = (bearing[a, t] - bearing[a, o] + np.pi) % (2 * np.pi) - np.pi  # bearing of t relative to o
                if gap + hi[a, t] >= lo[a, o] and gap + lo[a, t] <= hi[a, o]:
                    occluders[n_occ], gaps[n_occ] = o, gap
                    n_occ += 1
            hidden = 0
            for k in range(samples):
                frac = (k + 0.5) / samples
                for m in range(n_occ):
                    ray = gaps[m] + lo[a, t] + frac * (hi[a, t] - lo[a, t])
                    if lo[a, occluders[m]] <= ray <= hi[a, occluders[m]]:
                        hidden += 1
                        break
            out[a, t] = 1.0 - hidden / samples
    return out


def visibility_reference(
    frame: Frame, agent: int, mount_height: float, samples: int, layout: RoadLayout | None = None
) -> np.ndarray:
    """Plain-loop reference of :func:`visibility` for one agent (visible fractions (N,))."""
    boxes, heights = _with_buildings(frame, layout)
    dist, bearing, lo, hi = (x[0] for x in _angular_extent(boxes, frame.agent_pose[agent : agent + 1]))
    own = int(frame.agent_vehicle[agent])
    out = np.zeros(len(frame.boxes))
    for t in range(len(frame.boxes)):
        if t == own:
            continue
        hidden = 0
        for k in range(samples):
            ray = bearing[t] + lo[t] + (k + 0.5) / samples * (hi[t] - lo[t])
            for o in range(len(dist)):
                if o in (t, own) or dist[o] >= dist[t]:
                    continue
                r = float(_wrap(np.array(ray - bearing[o])))
                h_ray = mount_height - (mount_height - heights[t] / 2) * dist[o] / dist[t]
                if lo[o] <= r <= hi[o] and h_ray < heights[o]:
                    hidden += 1
                    break
        out[t] = 1.0 - hidden / samples
    return out


def frame_rng(frame: Frame, draw: int = 0) -> np.random.Generator:
    """The frame's sensor-noise generator: a function of (episode seed, frame index) and the
    noise draw (``sensors.noise_draw``; 0: v1's generator) only."""
    key = [frame.episode_seed, frame.index, 0x5E5] + ([draw] if draw else [])
    return np.random.default_rng(key)


def draw_key(frame: Frame, tag: int, draw: int, *rest: int) -> list:
    """A seed of a frame's own draws of one kind (`tag`) under noise draw `draw`."""
    return [int(frame.episode_seed), int(frame.index), tag, int(draw), *map(int, rest)]


def centre_offsets(frame: Frame, config: Config, sensor: int, n_agents: int) -> np.ndarray | None:
    """(A, N, 2) standard normal centre offsets of `sensor`'s detections of each (agent, target) in
    `frame`: AR(1) across the episode's frames with ``sensors.offset_correlation`` (the targets
    keep their index within an episode), or None when off (each frame's own draws, v1)."""
    rho = config.sensors.offset_correlation
    if rho == 0:
        return None
    key = (int(frame.episode_seed), OFFSET_SEED_TAG, int(config.sensors.noise_draw), int(sensor))
    return ar1_series(key, (n_agents, len(frame.boxes), 2), rho, int(frame.index))


def _clutter_boxes(rng: np.random.Generator, xy: np.ndarray, score_range: tuple) -> np.ndarray:
    k = len(xy)
    out = np.empty((k, 6))
    out[:, :2] = xy
    out[:, 2] = 4.6 + rng.normal(0, 0.5, k)
    out[:, 3] = 1.9 + rng.normal(0, 0.2, k)
    out[:, 4] = rng.normal(0, 0.3, k)
    out[:, 5] = rng.uniform(score_range[0], score_range[1], k)
    return out


def _pick(rng: np.random.Generator, weights: np.ndarray) -> np.ndarray:
    """One index per row of weights (K, M) (rows sum > 0), drawn with one uniform per row."""
    if weights.shape[1] == 1:
        return np.zeros(len(weights), dtype=np.int64)
    cdf = np.cumsum(weights, axis=1)
    u = rng.random(len(weights)) * cdf[:, -1]
    return np.minimum((cdf <= u[:, None]).sum(axis=1), weights.shape[1] - 1)


def road_points(
    rng: np.random.Generator, layout: RoadLayout, centres: np.ndarray, reach: np.ndarray, counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform points on the drivable area within the square of half-side reach (A,)
    around each agent's centre (A, >=2), counts (A,) per agent -> xy (K, 2), agent (K,)."""
    lo, hi, area = _area_windows(
        np.ascontiguousarray(layout.areas, dtype=np.float64),
        np.ascontiguousarray(centres[:, :2], dtype=np.float64),
        np.asarray(reach, dtype=np.float64),
    )
    counts = np.where(area.sum(axis=1) > 0, counts, 0)
    src = np.repeat(np.arange(len(counts)), counts)
    which = _pick(rng, area[src])
    u = rng.random(len(src))
    v = rng.random(len(src))
    return _window_points(lo, hi, src, which, u, v), src


@numba.njit(cache=True)
def _area_windows(areas, centres, reach):
    """Each drivable rectangle [x0, x1, y0, y1] (K,) clipped to each agent's square (A,) ->
    lo, hi (A, K, 2) corners and areas (A, K), m^2 (0 where they miss)."""
    n_a, n_k = centres.shape[0], areas.shape[0]
    lo, hi, area = np.empty((n_a, n_k, 2)), np.empty((n_a, n_k, 2)), np.empty((n_a, n_k))
    for a in range(n_a):
        for k in range(n_k):
            for ax in range(2):
                lo[a, k, ax] = max(areas[k, 2 * ax], centres[a, ax] - reach[a])
                hi[a, k, ax] = min(areas[k, 2 * ax + 1], centres[a, ax] + reach[a])
            area[a, k] = max(hi[a, k, 0] - lo[a, k, 0], 0.0) * max(hi[a, k, 1] - lo[a, k, 1], 0.0)
    return lo, hi, area


@numba.njit(cache=True)
def _window_points(lo, hi, src, which, u, v):
    """(K, 2) points at fractions (u, v) (K,) across window which[k] of agent src[k]."""
    xy = np.empty((src.shape[0], 2))
    for k in range(src.shape[0]):
        a, w = src[k], which[k]
        xy[k, 0] = lo[a, w, 0] + u[k] * (hi[a, w, 0] - lo[a, w, 0])
        xy[k, 1] = lo[a, w, 1] + v[k] * (hi[a, w, 1] - lo[a, w, 1])
    return xy


def edge_points(
    rng: np.random.Generator,
    layout: RoadLayout,
    centres: np.ndarray,
    reach: np.ndarray,
    counts: np.ndarray,
    offset: float,
    spread: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Points along the road edges within the square of half-side reach around each agent,
    `offset` m outside the edge, spread N(0, spread) across it -> xy (K, 2), agent (K,)."""
    edges = np.ascontiguousarray(layout.edges, dtype=np.float64)
    t0, t1, length = _edge_windows(
        edges, np.ascontiguousarray(centres[:, :2], dtype=np.float64), np.asarray(reach, dtype=np.float64)
    )
    counts = np.where(length.sum(axis=1) > 0, counts, 0)
    src = np.repeat(np.arange(len(counts)), counts)
    which = _pick(rng, length[src])
    across = rng.normal(0.0, spread, len(src))
    t = t0[src, which] + rng.random(len(src)) * (t1 - t0)[src, which]
    return _edge_offset_points(edges, which, t, across, offset), src


@numba.njit(cache=True)
def _edge_windows(edges, centres, reach):
    """Liang-Barsky clip of every edge segment [x0, y0, x1, y1, ...] (E,) to every agent's
    square (A,) -> t0, t1 (A, E) in [0, 1] and the clipped lengths (A, E), m."""
    n_a, n_e = centres.shape[0], edges.shape[0]
    t0, t1, length = np.empty((n_a, n_e)), np.empty((n_a, n_e)), np.empty((n_a, n_e))
    for a in range(n_a):
        for e in range(n_e):
            lo, hi = -np.inf, np.inf
            for ax in range(2):
                p0, d = edges[e, ax], edges[e, 2 + ax] - edges[e, ax]
                box_lo, box_hi = centres[a, ax] - reach[a], centres[a, ax] + reach[a]
                if d == 0:
                    inside = p0 >= box_lo and p0 <= box_hi
                    lo, hi = max(lo, 0.0 if inside else 1.0), min(hi, 1.0 if inside else 0.0)
                else:
                    ta, tb = (box_lo - p0) / d, (box_hi - p0) / d
                    lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
            t0[a, e], t1[a, e] = min(max(lo, 0.0), 1.0), min(max(hi, 0.0), 1.0)
            length[a, e] = max(t1[a, e] - t0[a, e], 0.0) * np.hypot(
                edges[e, 2] - edges[e, 0], edges[e, 3] - edges[e, 1]
            )
    return t0, t1, length


@numba.njit(cache=True)
def _edge_offset_points(edges, which, t, across, offset):
    """(K, 2) points at parameter t (K,) along edges[which] (K,), moved out of the road by
    `offset` (the edge's outward side, column 4) plus `across` (K,) m."""
    xy = np.empty((which.shape[0], 2))
    for k in range(which.shape[0]):
        e = which[k]
        dx, dy = edges[e, 2] - edges[e, 0], edges[e, 3] - edges[e, 1]
        norm = np.hypot(dx, dy)
        shift = edges[e, 4] * offset + across[k]
        xy[k, 0] = edges[e, 0] + t[k] * dx + (-(dy / norm)) * shift
        xy[k, 1] = edges[e, 1] + t[k] * dy + (dx / norm) * shift
    return xy


def camera_view(
    frame: Frame,
    mount_heights: np.ndarray,
    target_z: np.ndarray,
    azimuth: float,
    depression: float,
    hfov: float,
    vfov: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A pinhole camera on every agent, at `azimuth` from its heading and `depression`
    below the horizon (rad), looking at points (N, 2) world xy at heights target_z (N,).

    Returns in_view (A, N) bool, slant range (A, N) m, the unit viewing ray's ground
    components (A, N, 2) and the camera's horizontal right axis (A, 2).
    """
    return _camera_view(frame.agent_pose, mount_heights, frame.boxes[:, :2], target_z, azimuth, depression, hfov, vfov)


def _camera_view(
    pose: np.ndarray,
    mount_heights: np.ndarray,
    xy: np.ndarray,
    target_z: np.ndarray,
    azimuth: float,
    depression: float,
    hfov: float,
    vfov: float,
):
    return _camera_kernel(
        np.ascontiguousarray(pose, dtype=np.float64),
        np.ascontiguousarray(mount_heights, dtype=np.float64),
        np.ascontiguousarray(xy[:, :2], dtype=np.float64),
        np.ascontiguousarray(target_z, dtype=np.float64),
        float(azimuth),
        float(depression),
        float(np.tan(hfov / 2)),
        float(np.tan(vfov / 2)),
    )


@numba.njit(cache=True)
def _camera_kernel(pose, mount, xy, target_z, azimuth, depression, tan_h, tan_v):
    """Kernel of :func:`camera_view`: camera axes forward f, right r, up u = r x f per agent;
    a point is in view when in front and within both half-angles (tan_h, tan_v)."""
    n_a, n = pose.shape[0], xy.shape[0]
    in_view = np.empty((n_a, n), dtype=np.bool_)
    slant = np.empty((n_a, n))
    ray = np.empty((n_a, n, 2))
    right = np.empty((n_a, 2))
    cd, sd = np.cos(depression), np.sin(depression)
    for a in range(n_a):
        psi = pose[a, 2] + azimuth
        cp, sp = np.cos(psi), np.sin(psi)
        f0, f1, f2 = cd * cp, cd * sp, -sd
        r0, r1 = sp, -cp
        u0, u1, u2 = cp * sd, sp * sd, cd
        right[a, 0], right[a, 1] = r0, r1
        for t in range(n):
            v0, v1, v2 = xy[t, 0] - pose[a, 0], xy[t, 1] - pose[a, 1], target_z[t] - mount[a]
            fwd = v0 * f0 + v1 * f1 + v2 * f2
            side = v0 * r0 + v1 * r1 + v2 * 0.0
            up = v0 * u0 + v1 * u1 + v2 * u2
            in_view[a, t] = fwd > 0 and abs(side) <= fwd * tan_h and abs(up) <= fwd * tan_v
            slant[a, t] = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            ray[a, t, 0] = v0 / max(slant[a, t], 1e-9)
            ray[a, t, 1] = v1 / max(slant[a, t], 1e-9)
    return in_view, slant, ray, right


def _detect(
    rng: np.random.Generator,
    frame: Frame,
    p_det: np.ndarray,
    sigma_xy: tuple,
    size_sigma: np.ndarray,
    yaw_sigma: np.ndarray,
    score: np.ndarray,
    offsets: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy copies of the GT boxes an agent detects. p_det (A, N); sigma_xy: either one
    isotropic sigma (A, N) or ((A, N), (A, N, 2), (A, N), (A, N, 2)) = two sigmas with their
    ground directions; size / yaw sigmas one or (A,); score (A, N) before noise; `offsets`
    (A, N, 2) standard normal centre offsets replacing the frame's own draws (persistent ones:
    :func:`centre_offsets`) -> detections (K, 6), agent (K,), target (K,)."""
    n_a, n = p_det.shape
    u = rng.random((n_a, n))
    z = rng.normal(size=(n_a, n, 6))
    if offsets is not None:
        z[..., :2] = offsets
    if len(sigma_xy) == 1:
        along = np.broadcast_to(np.array([1.0, 0.0]), (n_a, n, 2))
        sigma_xy = (sigma_xy[0], along, sigma_xy[0], along[..., ::-1])
    s1, d1, s2, d2 = (np.ascontiguousarray(x, dtype=np.float64) for x in sigma_xy)
    size_sigma = np.ascontiguousarray(np.broadcast_to(size_sigma, (n_a,)), dtype=np.float64)
    yaw_sigma = np.ascontiguousarray(np.broadcast_to(yaw_sigma, (n_a,)), dtype=np.float64)
    return _noisy_copies(
        frame.boxes, u, z, p_det, s1, d1, s2, d2, size_sigma, yaw_sigma, np.ascontiguousarray(score, dtype=np.float64)
    )


@numba.njit(cache=True)
def _noisy_copies(gt, u, z, p_det, s1, d1, s2, d2, size_sigma, yaw_sigma, score):
    """Kernel of :func:`_detect`: target t is detected by agent a when u[a, t] < p_det[a, t];
    its centre moves by s1·z0 along d1 plus s2·z1 along d2, size, yaw and score get noise."""
    n_a, n = p_det.shape
    k_n = 0
    for a in range(n_a):
        for t in range(n):
            k_n += u[a, t] < p_det[a, t]
    det = np.empty((k_n, 6))
    agent = np.empty(k_n, dtype=np.int64)
    target = np.empty(k_n, dtype=np.int64)
    k = 0
    for a in range(n_a):
        for t in range(n):
            if not u[a, t] < p_det[a, t]:
                continue
            zz = z[a, t]
            det[k, 0] = gt[t, 0] + ((s1[a, t] * zz[0]) * d1[a, t, 0] + (s2[a, t] * zz[1]) * d2[a, t, 0])
            det[k, 1] = gt[t, 1] + ((s1[a, t] * zz[0]) * d1[a, t, 1] + (s2[a, t] * zz[1]) * d2[a, t, 1])
            det[k, 2] = max(gt[t, 2] + size_sigma[a] * zz[2], 0.5)
            det[k, 3] = max(gt[t, 3] + 0.5 * size_sigma[a] * zz[3], 0.4)
            det[k, 4] = gt[t, 4] + yaw_sigma[a] * zz[4]
            det[k, 5] = min(max(score[a, t] * np.exp(0.15 * zz[5]), 0.02), 0.98)
            agent[k], target[k] = a, t
            k += 1
    return det, agent, target


@numba.vectorize(["float64(float64, float64)"], cache=True)
def visible_term(visible: float, min_visible: float) -> float:
    """Detection weight of a visible fraction: 0 at `min_visible` or less, rising linearly to 1 fully visible."""
    return min(max((visible - min_visible) / (1.0 - min_visible), 0.0), 1.0)


def sense(
    frame: Frame, vis: Visibility, has_sensor: np.ndarray, config: Config, mount_heights: np.ndarray | None = None
) -> Detections:
    """Detections of every agent's sensors. has_sensor (A, S) bool over SENSOR_KINDS;
    mount_heights (A,) m (needed by cameras). Sensors nobody carries draw nothing."""
    rng = frame_rng(frame, config.sensors.noise_draw)
    n_a, n = vis.distance.shape
    weather = episode_weather(config.scene, frame.episode_seed)
    layout = road_layout(config)
    boxes, agents, sensors = [], [], []
    for s_idx, name in enumerate(SENSOR_KINDS):
        if not has_sensor[:, s_idx].any():
            continue
        carried = has_sensor[:, s_idx]
        if name in CAMERAS:
            parts = _camera_detections(rng, frame, vis, carried, name, weather, mount_heights, layout, config)
        else:
            parts = _ranging_detections(rng, frame, vis, carried, name, weather, layout, config)
        for b, src in parts:
            boxes.append(b)
            agents.append(src)
            sensors.append(np.full(len(b), s_idx))
    if not boxes:
        return Detections(np.zeros((0, 6)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    return Detections(
        np.concatenate(boxes), np.concatenate(agents).astype(np.int64), np.concatenate(sensors).astype(np.int64)
    )


@numba.njit(cache=True)
def _ranging_terms(
    dist,
    bearing,
    visible,
    yaw,
    carried,
    reach,
    min_visible,
    p_max,
    half_fov,
    score_max,
):
    """Per (agent, target) (A, N) of a lidar or radar with per-agent reach (A,): detection
    probability (falls with range and hidden fraction, 0 outside the field of view or for agents
    without the sensor) and score before noise (its position noise: :func:`ranging_sigma`)."""
    n_a, n = dist.shape
    p_det, score = np.empty((n_a, n)), np.empty((n_a, n))
    for a in range(n_a):
        for t in range(n):
            r = dist[a, t] / reach[a]
            v = visible_term(visible[a, t], min_visible)
            pd = p_max * np.sqrt(v) * min(max(1.0 - r**2, 0.0), 1.0)
            if half_fov < np.inf and not abs((bearing[a, t] - yaw[a] + np.pi) % (2 * np.pi) - np.pi) <= half_fov:
                pd = 0.0
            p_det[a, t] = pd if carried[a] else 0.0
            score[a, t] = score_max * (0.35 + 0.65 * v) * (1.0 - 0.6 * r**2)
    return p_det, score


def ranging_sigma(p, distance: np.ndarray) -> np.ndarray:
    """A lidar's or radar's position noise sigma (m) at `distance` (m), before its noise factor: the one
    formula the simulation draws with and the fusion's calibration model (:mod:`calibration`) assumes."""
    return p.pos_noise_m + p.pos_noise_per_m * distance


def camera_sigmas(p, slant: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A camera's depth and lateral noise sigmas (m) at slant range `slant` (m), before its noise factor."""
    return p.depth_noise_m + p.depth_noise_per_m * slant, p.lateral_noise_m + p.lateral_noise_per_m * slant


@functools.lru_cache(maxsize=4096)
def _condition_draws(episode_seed: int, n_agents: int) -> np.ndarray:
    """(A,) uniforms of the episode's per-agent conditions (cached; read only)."""
    u = np.random.default_rng([episode_seed, 0xD15]).random(n_agents)
    u.flags.writeable = False
    return u


def lidar_conditions(frame: Frame, config: Config, n_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """Per agent (A,): the lidar's range factor and noise factor this episode: the weather's,
    times the degraded cover's for the agents drawn degraded (by episode seed and agent)."""
    p = config.sensors.lidar
    weather = episode_weather(config.scene, frame.episode_seed)
    degraded = _condition_draws(int(frame.episode_seed), n_agents) < p.degraded_prob
    reach = p.weather_range_factor[weather] * np.where(degraded, p.degraded_range_factor, 1.0)
    noise = p.weather_noise_factor[weather] * np.where(degraded, p.degraded_noise_factor, 1.0)
    return reach, noise


def _ranging_detections(
    rng, frame: Frame, vis: Visibility, carried: np.ndarray, name: str, weather: str, layout: RoadLayout, config: Config
) -> list:
    """Lidar or radar: detections, false positives (lidar: snow returns near the sensor), radar
    multipath clutter (guardrails, ghosts behind trucks, mirror ghosts behind walls)."""
    p = getattr(config.sensors, name)
    n_a = len(carried)
    lidar = name == "lidar"
    range_factor, noise_factor = lidar_conditions(frame, config, n_a) if lidar else (np.ones(n_a), np.ones(n_a))
    reach = p.range_m * range_factor
    half_fov = np.deg2rad(p.fov_deg) / 2 if p.fov_deg < 360 else np.inf
    args = (
        vis.distance,
        vis.bearing,
        vis.visible,
        frame.agent_pose[:, 2].copy(),
        carried,
        reach,
        p.min_visible_fraction,
        p.p_detect_max,
        half_fov,
    )
    p_det, score = _ranging_terms(*args, p.score_max)
    sigma = ranging_sigma(p, vis.distance) * noise_factor[:, None]
    s_idx = SENSOR_KINDS.index(name)
    det, det_agent, det_target = _detect(
        rng,
        frame,
        p_det,
        (sigma,),
        p.size_noise_m * noise_factor,
        p.yaw_noise_rad * noise_factor,
        score,
        centre_offsets(frame, config, s_idx, n_a),
    )
    parts = _false_returns(rng, frame, vis, carried, lidar, weather, layout, p, reach, (det, det_agent, det_target))
    return _through_window(frame, config, s_idx, p, parts) if p.blockage_prob > 0 else parts


def _through_window(frame: Frame, config: Config, s_idx: int, p, parts: list) -> list:
    """The returns of `parts` [(boxes (K, 6), agent (K,)), ...] that get through each agent's blocked
    window sector (``blockage_*`` of sensor config `p`; :mod:`persistence`)."""
    sectors = blocked_sectors(frame.episode_seed, s_idx, len(frame.agent_pose), p.blockage_prob, p.blockage_width_deg)
    rng = np.random.default_rng(draw_key(frame, SURVIVAL_SEED_TAG, config.sensors.noise_draw, s_idx))
    out = []
    for boxes, src in parts:
        keep = outside_blockage(rng, frame.agent_pose, boxes[:, :2], src, sectors, p.blockage_transmission)
        out.append((boxes[keep], src[keep]))
    return out


def _false_returns(
    rng, frame: Frame, vis: Visibility, carried, lidar: bool, weather: str, layout: RoadLayout, p, reach, detected
) -> list:
    """A lidar's or radar's parts [(boxes (K, 6), agent (K,)), ...]: its `detected` (boxes, agent,
    target) first, then its false returns, drawn after them in v1's order."""
    n_a = len(carried)
    det, det_agent, det_target = detected
    parts = [(det, det_agent)]
    counts = rng.poisson(p.false_positive_rate if lidar else p.guardrail_clutter_rate, n_a) * carried
    if lidar:  # spurious returns anywhere on the road ...
        xy, src = road_points(rng, layout, frame.agent_pose, reach, counts)
        parts.append((_clutter_boxes(rng, xy, (0.05, 0.3)), src))
        if weather == "snow":  # ... and from snowflakes near the sensor
            n_snow = rng.poisson(p.snow_clutter_rate, n_a) * carried
            src = np.repeat(np.arange(n_a), n_snow)
            # uniform on the disc of the clutter range, off the car (r >= 0.2 range)
            r = p.snow_clutter_range_m * np.sqrt(rng.uniform(0.04, 1.0, len(src)))
            phi = rng.uniform(-np.pi, np.pi, len(src))
            xy = frame.agent_pose[src, :2] + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
            parts.append((_clutter_boxes(rng, xy, (0.1, 0.45)), src))
        return parts
    # multipath along the road edges ...
    xy, src = edge_points(rng, layout, frame.agent_pose, reach, counts, offset=0.3, spread=0.4)
    parts.append((_clutter_boxes(rng, xy, p.clutter_score), src))
    # ... ghosts beyond each detected large vehicle, along the line of sight ...
    truck = frame.is_truck[det_target]
    ga, gi = det_agent[truck], det_target[truck]
    kept = None
    if p.persistent_ghosts:  # drawn once per (episode, agent, vehicle[, wall]): sensing/persistence.py
        kept = ghost_draws(int(frame.episode_seed), n_a, len(frame.boxes), len(layout.walls), p.truck_clutter_rate)
        n_ghost = kept[1][ga, gi]
        ga, gi = np.repeat(ga, n_ghost), np.repeat(gi, n_ghost)
        k = np.arange(len(ga)) - np.repeat(np.cumsum(n_ghost) - n_ghost, n_ghost)  # each truck's ghost 0, 1, ..
        dist = vis.distance[ga, gi] + kept[2][ga, gi, k]
        bearing = vis.bearing[ga, gi] + kept[3][ga, gi, k]
    else:
        n_ghost = rng.poisson(p.truck_clutter_rate, len(ga))
        ga, gi = np.repeat(ga, n_ghost), np.repeat(gi, n_ghost)
        dist = vis.distance[ga, gi] + rng.uniform(3.0, 8.0, len(ga))
        bearing = vis.bearing[ga, gi] + rng.normal(0, 0.05, len(ga))
    pose = frame.agent_pose[ga]
    xy = np.stack([pose[:, 0] + dist * np.cos(bearing), pose[:, 1] + dist * np.sin(bearing)], axis=1)
    parts.append((_clutter_boxes(rng, xy, p.clutter_score), ga))
    # ... and mirror images of detected vehicles behind walls
    u = None if kept is None else kept[0][det_agent, det_target]
    xy, src = wall_ghosts(
        rng, layout.walls, frame.agent_pose[det_agent, :2], det[:, :2], det_agent, reach, p.wall_ghost_prob, u
    )
    parts.append((_clutter_boxes(rng, xy, p.clutter_score), src))
    return parts


def wall_ghosts(
    rng: np.random.Generator,
    walls: np.ndarray,
    sensor_xy: np.ndarray,
    target_xy: np.ndarray,
    agent: np.ndarray,
    reach: np.ndarray,
    prob: float,
    u: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Multipath ghosts: each detection k (target_xy (K, 2), seen from sensor_xy (K, 2) by agent (K,))
    is mirrored across each wall (W, 5) [x0, y0, x1, y1, outward] with probability `prob`, where
    sensor and target are on the wall's open side, the specular point lies on the wall and the
    ghost within the agent's reach (A,) -> ghost xy (G, 2), agent (G,). One uniform per (k, wall):
    drawn from `rng`, or `u` (K, W) where given (persistent ghosts)."""
    u = rng.random((len(target_xy), len(walls))) if u is None else np.ascontiguousarray(u, dtype=np.float64)
    if not len(walls) or not len(target_xy):
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return _mirror_ghosts(
        np.ascontiguousarray(walls, dtype=np.float64),
        np.ascontiguousarray(sensor_xy, dtype=np.float64),
        np.ascontiguousarray(target_xy, dtype=np.float64),
        np.ascontiguousarray(agent, dtype=np.int64),
        np.ascontiguousarray(reach, dtype=np.float64),
        u,
        float(prob),
    )


@numba.njit(cache=True)
def _mirror_ghosts(walls, sensor_xy, target_xy, agent, reach, u, prob):
    """Kernel of :func:`wall_ghosts`: ghosts (G, 2) and their agents (G,) in (detection, wall) order."""
    n_k, n_w = target_xy.shape[0], walls.shape[0]
    ghosts = np.empty((n_k * n_w, 2))
    who = np.empty(n_k * n_w, dtype=np.int64)
    n = 0
    for k in range(n_k):
        for w in range(n_w):
            if not u[k, w] < prob:
                continue
            dx, dy = walls[w, 2] - walls[w, 0], walls[w, 3] - walls[w, 1]
            length = np.hypot(dx, dy)
            dx, dy = dx / length, dy / length
            nx, ny = -dy, dx  # the wall line's left normal
            s_a = (sensor_xy[k, 0] - walls[w, 0]) * nx + (sensor_xy[k, 1] - walls[w, 1]) * ny
            s_t = (target_xy[k, 0] - walls[w, 0]) * nx + (target_xy[k, 1] - walls[w, 1]) * ny
            if not (s_a * walls[w, 4] < 0 and s_t * walls[w, 4] < 0):  # both on the open (road) side
                continue
            gx, gy = target_xy[k, 0] - 2.0 * s_t * nx, target_xy[k, 1] - 2.0 * s_t * ny
            lam = s_a / (s_a + s_t)  # the ray sensor -> ghost crosses the wall line here
            hx = sensor_xy[k, 0] + lam * (gx - sensor_xy[k, 0])
            hy = sensor_xy[k, 1] + lam * (gy - sensor_xy[k, 1])
            tau = (hx - walls[w, 0]) * dx + (hy - walls[w, 1]) * dy
            if tau < 0 or tau > length or np.hypot(gx - sensor_xy[k, 0], gy - sensor_xy[k, 1]) > reach[agent[k]]:
                continue
            ghosts[n, 0], ghosts[n, 1] = gx, gy
            who[n] = agent[k]
            n += 1
    return ghosts[:n], who[:n]


def _camera_detections(
    rng,
    frame: Frame,
    vis: Visibility,
    carried: np.ndarray,
    name: str,
    weather: str,
    mount_heights: np.ndarray,
    layout: RoadLayout,
    config: Config,
) -> list:
    """One drone camera: detections in its frustum (depth error along the ray), false positives."""
    p = config.sensors.camera
    if mount_heights is None:
        raise ValueError(f"sense: camera {name!r} needs the agents' mount heights")
    az, dep = (np.deg2rad(a) for a in p.mounts[name])
    hfov, vfov = np.deg2rad(p.hfov_deg), np.deg2rad(p.vfov_deg)
    reach = p.range_m * p.weather_range_factor[weather]
    nf = p.weather_noise_factor[weather]
    in_view, slant, ray, right = camera_view(frame, mount_heights, frame.heights / 2, az, dep, hfov, vfov)
    r = slant / reach
    vis_term = visible_term(vis.visible, p.min_visible_fraction)
    p_det = p.p_detect_max * np.sqrt(vis_term) * np.clip(1.0 - r**2, 0.0, 1.0) * in_view * carried[:, None]
    depth, lateral = camera_sigmas(p, slant)
    depth_sigma, lateral_sigma = depth * nf, lateral * nf
    right_n = np.broadcast_to(right[:, None, :], ray.shape)
    score = p.score_max * (0.35 + 0.65 * vis_term) * (1.0 - 0.6 * np.clip(r, 0, 1) ** 2)
    det, det_agent, _ = _detect(
        rng,
        frame,
        p_det,
        (depth_sigma, ray, lateral_sigma, right_n),
        p.size_noise_m * nf,
        p.yaw_noise_rad * nf,
        score,
        centre_offsets(frame, config, SENSOR_KINDS.index(name), len(carried)),
    )
    counts = rng.poisson(p.false_positive_rate, len(carried)) * carried
    ground_reach = np.full(len(carried), reach)
    xy, src = road_points(rng, layout, frame.agent_pose, ground_reach, counts)
    seen, fp_slant, _, _ = _camera_view(frame.agent_pose, mount_heights, xy, np.zeros(len(xy)), az, dep, hfov, vfov)
    k = np.arange(len(xy))
    keep = seen[src, k] & (fp_slant[src, k] <= reach)
    fp = _clutter_boxes(rng, xy, (0.05, 0.35))
    return [(det, det_agent), (fp[keep], src[keep])]
