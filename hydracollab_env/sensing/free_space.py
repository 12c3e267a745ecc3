"""Where each agent's own sensors see the ground (fidelity III; ``comm.free_space``).

A lidar's beams that reach the ground, or an object, tell it that the space along them is seen:
free where they pass, occupied where they stop; behind an object, outside the sensor's reach or
field of view, or inside a blocked window sector (``sensors.<name>.blockage_*``) it knows nothing
(ray casting gives free space for free: Hu et al., "What You See Is What You Get", CVPR 2020).
:func:`seen_maps` marks, per agent and sensor (``self_report.report_sensors``), each cell of the
agent's own grid seen (1) or unknown (0): the cell's centre is within the sensor's reach this
episode (its weather and cover: what its own returns show), within its field of view, outside its
blocked sector, and the ray from the sensor to the cell's ground point passes below no nearer
vehicle (or building) that covers its bearing, the same occlusion test as the sensors'
(:func:`sensors.visibility`). With the confidence maps it tells "the peer sees a car where I see
nothing" (a peer's false positive, or a miss of mine) from "where I cannot see" (my occlusion).
"""

from __future__ import annotations

import numba
import numpy as np

from ..config import SENSOR_KINDS, Config
from ..scenarios.roads import road_layout
from .perception import FramePerception, mount_heights
from .persistence import blocked_sectors
from .self_report import report_sensors
from .sensors import _angular_extent, _with_buildings, lidar_conditions


def sensor_reach(perc: FramePerception, config: Config, sensor: str) -> np.ndarray:
    """(A,) the sensor's reach for each agent this episode, m (0 for an agent without it)."""
    n_a = len(perc.grids)
    p = getattr(config.sensors, sensor)
    factor = lidar_conditions(perc.frame, config, n_a)[0] if sensor == "lidar" else np.ones(n_a)
    return p.range_m * factor * perc.has_sensor[:, SENSOR_KINDS.index(sensor)]


def seen_maps(perc: FramePerception, config: Config) -> np.ndarray:
    """(A, S, H, W) float32: 1 where agent a's sensor s sees the ground of its grid's cell, else 0."""
    frame = perc.frame
    boxes, heights = _with_buildings(frame, road_layout(config))
    pose = frame.agent_pose
    dist, bearing, lo, hi = _angular_extent(boxes, pose)
    grids = perc.grids
    h, w = grids[0].height, grids[0].width
    origin = np.array([[g.ix0, g.iy0] for g in grids], dtype=np.float64) * grids[0].cell
    sensors = report_sensors(config)
    out = np.zeros((len(grids), len(sensors), h, w), dtype=np.float32)
    for k, s in enumerate(sensors):
        p = getattr(config.sensors, s, None)
        if p is None:  # cameras: no ground returns modelled
            continue
        sectors = blocked_sectors(frame.episode_seed, SENSOR_KINDS.index(s), len(grids), p.blockage_prob,
                                  p.blockage_width_deg)  # fmt: skip
        half_fov = np.radians(p.fov_deg) / 2 if p.fov_deg < 360 else np.inf
        out[:, k] = _seen_kernel(
            np.ascontiguousarray(pose, dtype=np.float64),
            origin,
            float(grids[0].cell),
            h,
            w,
            sensor_reach(perc, config, s),
            float(half_fov),
            sectors,
            dist,
            bearing,
            lo,
            hi,
            np.asarray(heights, dtype=np.float64),
            mount_heights(config),
            frame.agent_vehicle.astype(np.int64),
        )
    return out


N_BEARING_BINS = 720  # the occluder index's bins over the full circle (0.5 degree each)


@numba.njit(cache=True)
def _seen_kernel(pose, origin, cell, h, w, reach, half_fov, sectors, dist, bearing, lo, hi, heights, mount, own):
    """(A, H, W) of :func:`seen_maps` for one sensor: occluders (A, N) from ``sensors._angular_extent``.
    Each agent's occluders within its reach are indexed by the bearing bins their angular extent
    overlaps (nearest first within a bin), so a cell tests only those of its own bin."""
    n_a, n = dist.shape
    nb = N_BEARING_BINS
    width = 2 * np.pi / nb
    out = np.zeros((n_a, h, w), dtype=np.float32)
    start = np.zeros(nb + 1, dtype=np.int64)
    members = np.empty(nb * (n + 1), dtype=np.int64)
    for a in range(n_a):
        counts = np.zeros(nb, dtype=np.int64)
        order = np.argsort(dist[a])
        first = np.empty(n, dtype=np.int64)
        span = np.empty(n, dtype=np.int64)
        for o in range(n):  # the bins [first, first + span) (mod nb) each occluder's extent overlaps
            a0 = bearing[a, o] + lo[a, o] + np.pi
            k0 = int(np.floor(a0 / width))
            k1 = int(np.floor((bearing[a, o] + hi[a, o] + np.pi) / width))
            first[o], span[o] = k0 % nb, min(k1 - k0 + 1, nb)
            if o != own[a] and dist[a, o] <= reach[a]:
                for k in range(span[o]):
                    counts[(first[o] + k) % nb] += 1
        start[0] = 0
        for k in range(nb):
            start[k + 1] = start[k] + counts[k]
        fill = start[:nb].copy()
        for q in range(n):  # nearest first, so each bin's list is sorted by distance
            o = order[q]
            if o == own[a] or dist[a, o] > reach[a]:
                continue
            for k in range(span[o]):
                kk = (first[o] + k) % nb
                members[fill[kk]] = o
                fill[kk] += 1
        for r in range(h):
            for c in range(w):
                dx = origin[a, 0] + (c + 0.5) * cell - pose[a, 0]
                dy = origin[a, 1] + (r + 0.5) * cell - pose[a, 1]
                d = np.hypot(dx, dy)
                if d > reach[a]:
                    continue
                b = np.arctan2(dy, dx)
                rel = (b - pose[a, 2] + np.pi) % (2 * np.pi) - np.pi
                if half_fov < np.inf and abs(rel) > half_fov:
                    continue
                off = (rel - sectors[a, 0] + np.pi) % (2 * np.pi) - np.pi
                if abs(off) < sectors[a, 1]:
                    continue
                kb = min(int(np.floor((b + np.pi) / width)), nb - 1)
                hidden = False
                for m in range(start[kb], start[kb + 1]):
                    o = members[m]
                    if not dist[a, o] < d:
                        break
                    if not mount[a] - mount[a] * dist[a, o] / max(d, 1e-9) < heights[o]:
                        continue  # the ray to the ground point passes over it
                    gap = (b - bearing[a, o] + np.pi) % (2 * np.pi) - np.pi
                    if lo[a, o] <= gap <= hi[a, o]:
                        hidden = True
                        break
                if not hidden:
                    out[a, r, c] = 1.0
    return out


def seen_maps_reference(perc: FramePerception, config: Config, agent: int, sensor: str) -> np.ndarray:
    """Plain-loop reference of one agent's and sensor's map (H, W): every occluder's angular extent
    from its corners, every cell tested against every occluder."""
    from ..world.boxes import box_corners

    frame = perc.frame
    boxes, heights = _with_buildings(frame, road_layout(config))
    g = perc.grids[agent]
    p = getattr(config.sensors, sensor)
    reach = sensor_reach(perc, config, sensor)[agent]
    sector = blocked_sectors(frame.episode_seed, SENSOR_KINDS.index(sensor), len(perc.grids), p.blockage_prob,
                             p.blockage_width_deg)[agent]  # fmt: skip
    mount = mount_heights(config)[agent]
    x0, y0, yaw = frame.agent_pose[agent]
    corners = box_corners(np.asarray(boxes, dtype=np.float64))

    def wrap(x: float) -> float:
        return float(np.angle(np.exp(1j * x)))

    out = np.zeros((g.height, g.width), dtype=np.float32)
    for r in range(g.height):
        for c in range(g.width):
            cx, cy = (g.ix0 + c + 0.5) * g.cell, (g.iy0 + r + 0.5) * g.cell
            d = np.hypot(cx - x0, cy - y0)
            b = np.arctan2(cy - y0, cx - x0)
            if d > reach or (p.fov_deg < 360 and abs(wrap(b - yaw)) > np.radians(p.fov_deg) / 2):
                continue
            if abs(wrap(b - yaw - sector[0])) < sector[1]:
                continue
            hidden = False
            for o in range(len(boxes)):
                od = np.hypot(boxes[o, 0] - x0, boxes[o, 1] - y0)
                if o == frame.agent_vehicle[agent] or od >= d or not mount - mount * od / max(d, 1e-9) < heights[o]:
                    continue
                centre = np.arctan2(boxes[o, 1] - y0, boxes[o, 0] - x0)
                rel = [wrap(np.arctan2(y - y0, x - x0) - centre) for x, y in corners[o]]
                if min(rel) <= wrap(b - centre) <= max(rel):
                    hidden = True
                    break
            out[r, c] = 0.0 if hidden else 1.0
    return out
