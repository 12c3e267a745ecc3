"""Sensor models: what each agent's lidar and 4D radar report in one frame.

Geometry first (:func:`visibility`): every target's range, bearing and the
fraction of its angular extent not hidden behind a nearer vehicle, with the
sensor's mount height deciding whether a ray clears an occluder's roof. Then
each sensor (:func:`sense`) turns visibility into detections: a detection
probability falling with range and hidden fraction, position / size / yaw noise
growing with range, misses, false positives and, for radar, multipath clutter
along the guardrails and around large vehicles. Weather shortens lidar range and
adds lidar noise; radar ignores it.

Detections are ``(K, 6)`` float64 ``[x, y, length, width, yaw, score]`` in the
world frame. All noise of a frame comes from one generator seeded by (episode
seed, frame index), drawn in a fixed order, so live and replayed frames give
identical detections.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SENSOR_KINDS, Config
from .metrics import box_corners
from .scene import Frame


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
    """Boxes (N, 5) seen from origins (A, >=2) -> distance, bearing, lo, hi, each (A, N)."""
    rel = boxes[None, :, :2] - origins[:, None, :2]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    bearing = np.arctan2(rel[..., 1], rel[..., 0])
    corners = box_corners(boxes)[None] - origins[:, None, None, :2]  # (A, N, 4, 2)
    delta = _wrap(np.arctan2(corners[..., 1], corners[..., 0]) - bearing[..., None])
    return dist, bearing, delta.min(axis=-1), delta.max(axis=-1)


def visibility(frame: Frame, mount_heights: np.ndarray, samples: int) -> Visibility:
    """Visible fraction of each box from each agent, mount heights (A,) in m.

    A box is hidden along a ray where a nearer vehicle covers that bearing and is
    tall enough that the ray from the sensor to the target's mid-height passes
    below its roof. Vectorised over the (agent, target, occluder) triples that can
    overlap in angle, times `samples` rays spread over the target's extent.
    """
    dist, bearing, lo, hi = _angular_extent(frame.boxes, frame.agent_pose)
    n_a, n = dist.shape
    h = frame.heights
    ratio = dist[:, None, :] / np.maximum(dist[:, :, None], 1e-9)  # (a, t, o): d_o / d_t
    ray_height = mount_heights[:, None, None] - (mount_heights[:, None, None] - h[None, :, None] / 2) * ratio
    gap = _wrap(bearing[:, :, None] - bearing[:, None, :])  # bearing of t relative to o
    may = (ratio < 1.0) & (ray_height < h[None, None, :])
    may &= (gap + hi[:, :, None] >= lo[:, None, :]) & (gap + lo[:, :, None] <= hi[:, None, :])
    own = frame.agent_vehicle
    has_own = np.nonzero(own >= 0)[0]
    may[has_own, :, own[has_own]] = False
    may[has_own, own[has_own], :] = False
    aa, tt, oo = np.nonzero(may)
    frac = (np.arange(samples) + 0.5) / samples
    rays = (gap[aa, tt, oo] + lo[aa, tt])[:, None] + frac[None, :] * (hi - lo)[aa, tt][:, None]  # (M, K)
    hit = (rays >= lo[aa, oo][:, None]) & (rays <= hi[aa, oo][:, None])
    flat = ((aa * n + tt)[:, None] * samples + np.arange(samples)[None, :])[hit]
    covered = np.bincount(flat, minlength=n_a * n * samples).reshape(n_a, n, samples) > 0
    visible = 1.0 - covered.mean(axis=2)
    visible[has_own, own[has_own]] = 0.0
    return Visibility(dist, bearing, visible)


def visibility_reference(frame: Frame, agent: int, mount_height: float, samples: int) -> np.ndarray:
    """Plain-loop reference of :func:`visibility` for one agent (visible fractions (N,))."""
    dist, bearing, lo, hi = (x[0] for x in _angular_extent(frame.boxes, frame.agent_pose[agent : agent + 1]))
    own = int(frame.agent_vehicle[agent])
    out = np.zeros(len(dist))
    for t in range(len(dist)):
        if t == own:
            continue
        hidden = 0
        for k in range(samples):
            ray = bearing[t] + lo[t] + (k + 0.5) / samples * (hi[t] - lo[t])
            for o in range(len(dist)):
                if o in (t, own) or dist[o] >= dist[t]:
                    continue
                r = float(_wrap(np.array(ray - bearing[o])))
                h_ray = mount_height - (mount_height - frame.heights[t] / 2) * dist[o] / dist[t]
                if lo[o] <= r <= hi[o] and h_ray < frame.heights[o]:
                    hidden += 1
                    break
        out[t] = 1.0 - hidden / samples
    return out


def frame_rng(frame: Frame) -> np.random.Generator:
    """The frame's sensor-noise generator: a function of (episode seed, frame index) only."""
    return np.random.default_rng([frame.episode_seed, frame.index, 0x5E5])


def _road_edges(config: Config) -> tuple[float, float]:
    return -2.0, 4.0 * config.scene.lanes_count - 2.0  # highway-env lanes: 4 m wide, centres y = 0, 4, ...


def _clutter_boxes(rng: np.random.Generator, xy: np.ndarray, score_range: tuple) -> np.ndarray:
    k = len(xy)
    out = np.empty((k, 6))
    out[:, :2] = xy
    out[:, 2] = 4.6 + rng.normal(0, 0.5, k)
    out[:, 3] = 1.9 + rng.normal(0, 0.2, k)
    out[:, 4] = rng.normal(0, 0.3, k)
    out[:, 5] = rng.uniform(score_range[0], score_range[1], k)
    return out


def _uniform_road_points(rng: np.random.Generator, centres: np.ndarray, reach: np.ndarray, counts: np.ndarray, y: np.ndarray | None, config: Config) -> np.ndarray:
    """Points along the road around each agent: counts (A,) per agent, x within +-reach."""
    src = np.repeat(np.arange(len(counts)), counts)
    k = len(src)
    x = centres[src, 0] + rng.uniform(-1.0, 1.0, k) * reach[src]
    if y is None:
        lo, hi = _road_edges(config)
        y = rng.uniform(lo, hi, k)
    return np.stack([x, y], axis=1), src


def sense(frame: Frame, vis: Visibility, has_sensor: np.ndarray, config: Config) -> Detections:
    """Detections of every agent's sensors. has_sensor (A, S) bool over SENSOR_KINDS."""
    rng = frame_rng(frame)
    n_a, n = vis.distance.shape
    weather = config.scene.weather_of(frame.episode_seed)
    boxes, agents, sensors = [], [], []
    for s_idx, name in enumerate(SENSOR_KINDS):
        p = getattr(config.sensors, name)
        lidar = name == "lidar"
        reach_1 = p.range_m * (p.weather_range_factor[weather] if lidar else 1.0)
        noise_factor = p.weather_noise_factor[weather] if lidar else 1.0
        reach = np.full(n_a, reach_1)
        r = vis.distance / reach_1
        vis_term = np.clip((vis.visible - p.min_visible_fraction) / (1.0 - p.min_visible_fraction), 0.0, 1.0)
        p_det = p.p_detect_max * np.sqrt(vis_term) * np.clip(1.0 - r**2, 0.0, 1.0)
        if p.fov_deg < 360:
            p_det *= np.abs(_wrap(vis.bearing - frame.agent_pose[:, 2:3])) <= np.deg2rad(p.fov_deg) / 2
        p_det *= has_sensor[:, s_idx : s_idx + 1]
        u = rng.random((n_a, n))
        z = rng.normal(size=(n_a, n, 6))
        hit = u < p_det
        sigma = (p.pos_noise_m + p.pos_noise_per_m * vis.distance) * noise_factor
        gt = frame.boxes[None]
        det = np.empty((n_a, n, 6))
        det[..., 0] = gt[..., 0] + sigma * z[..., 0]
        det[..., 1] = gt[..., 1] + sigma * z[..., 1]
        det[..., 2] = np.maximum(gt[..., 2] + p.size_noise_m * noise_factor * z[..., 2], 0.5)
        det[..., 3] = np.maximum(gt[..., 3] + 0.5 * p.size_noise_m * noise_factor * z[..., 3], 0.4)
        det[..., 4] = gt[..., 4] + p.yaw_noise_rad * noise_factor * z[..., 4]
        score = p.score_max * (0.35 + 0.65 * vis_term) * (1.0 - 0.6 * r**2) * np.exp(0.15 * z[..., 5])
        det[..., 5] = np.clip(score, 0.02, 0.98)
        aa, tt = np.nonzero(hit)
        parts = [(det[aa, tt], aa)]
        counts = rng.poisson(p.false_positive_rate if lidar else p.guardrail_clutter_rate, n_a) * has_sensor[:, s_idx]
        if lidar:  # spurious returns anywhere on the road
            xy, src = _uniform_road_points(rng, frame.agent_pose, reach, counts, None, config)
            parts.append((_clutter_boxes(rng, xy, (0.05, 0.3)), src))
        else:  # multipath along the guardrails ...
            lo, hi = _road_edges(config)
            k = int(counts.sum())
            rail = np.where(rng.random(k) < 0.5, lo - 0.3, hi + 0.3) + rng.normal(0, 0.4, k)
            xy, src = _uniform_road_points(rng, frame.agent_pose, reach, counts, rail, config)
            parts.append((_clutter_boxes(rng, xy, p.clutter_score), src))
            # ... and ghosts beyond each detected large vehicle, along the line of sight
            ga, gi = np.nonzero(hit & frame.is_truck[None, :])
            n_ghost = rng.poisson(p.truck_clutter_rate, len(ga))
            ga, gi = np.repeat(ga, n_ghost), np.repeat(gi, n_ghost)
            dist = vis.distance[ga, gi] + rng.uniform(3.0, 8.0, len(ga))
            bearing = vis.bearing[ga, gi] + rng.normal(0, 0.05, len(ga))
            pose = frame.agent_pose[ga]
            xy = np.stack([pose[:, 0] + dist * np.cos(bearing), pose[:, 1] + dist * np.sin(bearing)], axis=1)
            parts.append((_clutter_boxes(rng, xy, p.clutter_score), ga))
        for b, src in parts:
            boxes.append(b)
            agents.append(src)
            sensors.append(np.full(len(b), s_idx))
    return Detections(np.concatenate(boxes), np.concatenate(agents).astype(np.int64), np.concatenate(sensors).astype(np.int64))
