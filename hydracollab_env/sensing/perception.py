"""Per-frame perception of every agent: sensor features, confidence maps, own boxes.

Each agent rasterises each of its sensors' detections into a BEV feature
(:mod:`bev`); a feature type ``l`` (e.g. ``lidar+radar``) is the sum of the
features of the sensors it is built from (local fusion); the decoder ``Phi_gen``
maps evidence to confidence ``c^l in [0, 1]^(H x W)`` and confidence peaks to
boxes (:func:`decode`). Everything is batched over agents.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config import SENSOR_KINDS, Config, agent_kind
from ..scenarios.roads import road_layout
from ..world.boxes import box_pair_iou, rotated_iou_reference
from ..world.scene import Frame
from .bev import GC, GL, GS, GW, GX, GY, GZ, CellSums, E, G, Grid, Splats, accumulate, cell_sums, confidence, splat
from .calibration import noise_sigmas
from .sensors import Detections, sense, visibility


@dataclass
class FramePerception:
    """What each agent knows from its own sensors in one frame (A agents, S sensors, T types)."""

    frame: Frame
    grids: list  # A x Grid
    detections: Detections  # raw sensor detections of all agents
    splats: Splats  # feature entries of every detection (global lattice cells)
    entry_agent: np.ndarray  # (M,) agent of each splat entry
    entry_sensor: np.ndarray  # (M,) sensor (index into SENSOR_KINDS) of each entry
    has_sensor: np.ndarray  # (A, S) bool over SENSOR_KINDS
    type_available: np.ndarray  # (A, T) bool: agent has every sensor of type t
    type_confidence: np.ndarray  # (A, T, H, W) float32 in [0, 1]; zeros where unavailable
    local_boxes: list  # A x (K_a, 6) own detections [x, y, l, w, yaw, score], world frame
    sent_offset: int = 0  # peer j's entries as its receivers get them: entry agent j + sent_offset (link.with_message)

    @functools.cached_property
    def extents(self) -> np.ndarray:
        """(A, 4) each agent's grid extent [x0, x1, y0, y1], world metres."""
        return np.array([g.extent for g in self.grids], dtype=np.float64)

    def features(self, agent: int, sensors: list, grid: Grid) -> np.ndarray:
        """Dense feature (N_CHANNELS, H, W) of `agent`'s `sensors` (names) on `grid`."""
        idx = [SENSOR_KINDS.index(s) for s in sensors]
        m = (self.entry_agent == agent) & np.isin(self.entry_sensor, idx)
        return accumulate(self.splats.select(m), np.zeros(int(m.sum()), dtype=np.int64), [grid])[0]


def nms(boxes: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Rotated NMS: boxes (K, 6) -> kept boxes in falling score order."""
    boxes = boxes[np.argsort(-boxes[:, 5], kind="stable")]
    return boxes[nms_keep(boxes, np.zeros(len(boxes), dtype=np.int64), iou_threshold)]


def nms_reference(boxes: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Plain-loop reference of :func:`nms` over the full (Sutherland-Hodgman) IoU matrix."""
    boxes = boxes[np.argsort(-boxes[:, 5], kind="stable")]
    iou = rotated_iou_reference(boxes, boxes)
    kept: list = []
    for i in range(len(boxes)):
        if all(iou[k, i] <= iou_threshold for k in kept):
            kept.append(i)
    return boxes[kept]


def nms_keep(boxes: np.ndarray, group: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Rotated NMS within each group at once: boxes (K, 6) of contiguous groups, sorted by falling
    score within every group, group (K,) int -> keep mask (K,)."""
    group = np.ascontiguousarray(group, dtype=np.int64)
    if len(group) > 1 and np.count_nonzero(group[1:] != group[:-1]) + 1 != len(np.unique(group)):
        raise ValueError("nms_keep: each group's boxes must be contiguous (sort by group, then falling score)")
    return _greedy_suppress(np.ascontiguousarray(boxes, dtype=np.float64), group, float(iou_threshold))


@numba.njit(cache=True)
def _greedy_suppress(boxes: np.ndarray, group: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Keep mask (K,) of greedy NMS: in index order, each kept box i suppresses every
    later box j of its (contiguous) group whose IoU with it exceeds the threshold (pairs whose
    bounding circles do not touch have IoU 0; settled pairs are not measured)."""
    n = boxes.shape[0]
    keep = np.ones(n, dtype=np.bool_)
    radius = np.empty(n)
    for i in range(n):
        radius[i] = 0.5 * math.hypot(boxes[i, 2], boxes[i, 3])
    pa, pb = np.empty((4, 2)), np.empty((4, 2))
    for i in range(n):
        if not keep[i]:
            continue
        for j in range(i + 1, n):
            if group[j] != group[i]:
                break
            if not keep[j]:
                continue
            if (boxes[i, 0] - boxes[j, 0]) ** 2 + (boxes[i, 1] - boxes[j, 1]) ** 2 >= (radius[i] + radius[j]) ** 2:
                continue
            if box_pair_iou(boxes[i], boxes[j], pa, pb) > iou_threshold:
                keep[j] = False
    return keep


def decode(cs: CellSums, grids: list, threshold: float, nms_iou: float) -> list:
    """Sparse feature maps -> per map boxes (K, 6): confidence peaks >= threshold
    (a cell at least as confident as its 8 neighbours), then rotated NMS per map. The occupied
    cells come map by map (``cs.slot`` ascending, as :func:`bev.cell_sums` gives them)."""
    if len(cs.slot) > 1 and (np.diff(cs.slot) < 0).any():
        raise ValueError("decode: the cell sums must come map by map (slot ascending)")
    ix0 = np.array([gr.ix0 for gr in grids], dtype=np.int64)
    iy0 = np.array([gr.iy0 for gr in grids], dtype=np.int64)
    boxes, a = _peak_boxes(
        cs.slot,
        cs.row,
        cs.col,
        np.ascontiguousarray(cs.values),
        cs.height,
        cs.width,
        ix0,
        iy0,
        grids[0].cell,
        threshold,
    )
    return nms_by_group(boxes, a, cs.n_slots, nms_iou)


def nms_by_group(boxes: np.ndarray, group: np.ndarray, n_groups: int, iou_threshold: float) -> list:
    """Boxes (K, 6) of groups (K,) in 0..n_groups-1 -> per group its boxes after rotated NMS, in
    falling score (the sort, the batched NMS and the split in one place)."""
    order = np.lexsort((-boxes[:, 5], group))  # by group, then falling score
    boxes, group = boxes[order], group[order]
    keep = nms_keep(boxes, group, iou_threshold)
    boxes, group = boxes[keep], group[keep]
    bounds = np.searchsorted(group, np.arange(n_groups + 1))
    return [boxes[bounds[k] : bounds[k + 1]] for k in range(n_groups)]


@numba.njit(cache=True)
def _peak_boxes(slot, row, col, values, height, width, ix0, iy0, cell, threshold):
    """Kernel of :func:`decode` before NMS: boxes (K, 6) world frame and their map (K,) of the
    occupied cells (U,), map by map, whose confidence reaches `threshold`, with geometry weight,
    and at least the evidence of each of their 8 neighbours (map k's grid origin: ix0[k], iy0[k]).
    One padded evidence map serves every map in turn: filled with a map's cells, then cleared."""
    pad = np.zeros((height + 2, width + 2))
    boxes = np.empty((slot.shape[0], 6))
    owner = np.empty(slot.shape[0], dtype=np.int64)
    n = 0
    start = 0
    while start < slot.shape[0]:
        end = start
        while end < slot.shape[0] and slot[end] == slot[start]:
            end += 1
        for u in range(start, end):
            pad[row[u] + 1, col[u] + 1] = values[u, E]
        for u in range(start, end):
            ev, g = values[u, E], values[u, G]
            c = confidence(ev)
            if (
                c < threshold
                or g <= 0
                or values[u, GZ] <= 0
                or ev < pad[row[u] : row[u] + 3, col[u] : col[u] + 3].max()
            ):
                continue
            f = values[u]
            boxes[n, 0] = (ix0[slot[u]] + col[u] + 0.5) * cell + f[GX] / g
            boxes[n, 1] = (iy0[slot[u]] + row[u] + 0.5) * cell + f[GY] / g
            boxes[n, 2] = f[GL] / f[GZ]
            boxes[n, 3] = f[GW] / f[GZ]
            boxes[n, 4] = 0.5 * np.arctan2(f[GS], f[GC])
            boxes[n, 5] = c
            owner[n] = slot[u]
            n += 1
        for u in range(start, end):
            pad[row[u] + 1, col[u] + 1] = 0.0
        start = end
    return boxes[:n], owner[:n]


def decode_reference(feature: np.ndarray, grid: Grid, threshold: float) -> np.ndarray:
    """Plain-loop reference of :func:`decode` on one dense feature (N_CHANNELS, H, W), before NMS."""
    h, w = feature.shape[1:]
    out = []
    for r in range(h):
        for col in range(w):
            e, g = feature[E, r, col], feature[G, r, col]
            if g <= 0 or feature[GZ, r, col] <= 0 or 1.0 - np.exp(-e) < threshold:
                continue
            nb = feature[E, max(r - 1, 0) : r + 2, max(col - 1, 0) : col + 2]
            if e < nb.max():
                continue
            f = feature[:, r, col]
            out.append(
                [
                    (grid.ix0 + col + 0.5) * grid.cell + f[GX] / g,
                    (grid.iy0 + r + 0.5) * grid.cell + f[GY] / g,
                    f[GL] / f[GZ],
                    f[GW] / f[GZ],
                    0.5 * np.arctan2(f[GS], f[GC]),
                    1.0 - np.exp(-e),
                ]
            )
    return np.array(out).reshape(-1, 6)


def agent_grids(frame: Frame, config: Config) -> list:
    """Each agent's grid: around its pose (RSUs: shifted to look over the road; CAVs:
    `cav_grid_ahead_m` ahead along their heading; drones: centred below them)."""
    ag = config.agents
    grids = []
    for a, name in enumerate(ag.names):
        centre = frame.agent_pose[a, :2].copy()
        if agent_kind(name) == "rsu":
            centre += np.asarray(ag.rsu_grid_offset_m, dtype=np.float64)
        elif agent_kind(name) == "cav" and ag.cav_grid_ahead_m:
            yaw = frame.agent_pose[a, 2]
            centre += ag.cav_grid_ahead_m * np.array([np.cos(yaw), np.sin(yaw)])
        grids.append(Grid.around(centre, config.bev))
    return grids


def mount_heights(config: Config) -> np.ndarray:
    """(A,) sensor height of each agent above the road, m (a drone's altitude)."""
    ag = config.agents
    return np.array([ag.mount_height_m[agent_kind(n)] for n in ag.names], dtype=np.float64)


def sensor_table(config: Config) -> np.ndarray:
    """(A, S) bool: which of SENSOR_KINDS each agent carries."""
    return np.array([[s in config.agents.suite(n) for s in SENSOR_KINDS] for n in config.agents.names])


def type_table(config: Config) -> np.ndarray:
    """(A, T) bool: agent carries every sensor of feature type t."""
    suites = [config.agents.suite(n) for n in config.agents.names]
    return np.array(
        [[all(s in suite for s in config.type_sensors[t]) for t in config.feature_types] for suite in suites]
    )


def perceive(frame: Frame, config: Config) -> FramePerception:
    """Every agent's perception of `frame`: its sensors' detections (:func:`sensors.sense`), then
    :func:`perception_of` them."""
    heights = mount_heights(config)
    vis = visibility(frame, heights, config.sensors.occlusion_samples, road_layout(config))
    return perception_of(frame, sense(frame, vis, sensor_table(config), config, heights), config)


@dataclass(frozen=True)
class SensingTables:
    """What a configuration fixes about every frame's perception (A agents, S sensors, T types)."""

    has_sensor: np.ndarray  # (A, S) bool: :func:`sensor_table`
    type_available: np.ndarray  # (A, T) bool: :func:`type_table`
    mount_heights: np.ndarray  # (A,) m: :func:`mount_heights`
    members: np.ndarray  # (S, T) bool: :func:`type_members`


def sensing_tables(config: Config) -> SensingTables:
    """The config's :class:`SensingTables` (read-only arrays: every frame's perception shares them)."""
    out = SensingTables(sensor_table(config), type_table(config), mount_heights(config), type_members(config))
    for a in (out.has_sensor, out.type_available, out.mount_heights, out.members):
        a.flags.writeable = False
    return out


def perception_of(
    frame: Frame,
    det: Detections,
    config: Config,
    confidence_maps: np.ndarray | None = None,
    local_boxes: list | None = None,
    weights: np.ndarray | None = None,
    tables: SensingTables | None = None,
) -> FramePerception:
    """The perception of `frame` from its detections: their splat entries (geometry `weights` (K, 3),
    :func:`geometry_weights`), each available type's confidence map (A, T, H, W) and each agent's
    decoded boxes A x (K, 6); weights, maps and boxes are computed unless given (a frame's stored
    perception, :mod:`perception_store`, gives them), as are the config's `tables`."""
    bev = config.bev
    tables = sensing_tables(config) if tables is None else tables
    grids = agent_grids(frame, config)
    n_a, n_t = len(grids), len(config.feature_types)
    if weights is None:
        weights = geometry_weights(det, frame, config, tables.mount_heights)
    sp = splat(det.boxes, bev.cell_m, weights)
    e_agent, e_sensor = det.agent[sp.source], det.sensor[sp.source]
    avail = tables.type_available
    if confidence_maps is None:
        # evidence of each available (agent, type): the entries of the type's sensors, summed per cell
        e_idx, t_idx = np.nonzero(tables.members[e_sensor] & avail[e_agent])
        cs = cell_sums(sp, e_agent[e_idx] * n_t + t_idx, [g for g in grids for _ in range(n_t)], 1, e_idx)
        conf = np.zeros((n_a * n_t, bev.height, bev.width), dtype=np.float32)
        conf[cs.slot, cs.row, cs.col] = confidence(cs.values[:, 0])
        confidence_maps = conf.reshape(n_a, n_t, bev.height, bev.width)
    if local_boxes is None:
        local_boxes = decode(cell_sums(sp, e_agent, grids), grids, bev.det_threshold, bev.nms_iou)
    return FramePerception(
        frame, grids, det, sp, e_agent, e_sensor, tables.has_sensor, avail, confidence_maps, local_boxes
    )


def geometry_weights(det: Detections, frame: Frame, config: Config, mount_heights: np.ndarray) -> np.ndarray:
    """(K, 3) geometry weights [position, size, yaw] of each detection (see ``bev.geometry``):
    inverse variances of its sensor's noise model as ``bev.calibration`` knows it (sigmas floored
    at 1e-3 m / rad, so a noise-free configuration stays finite), or evidence times the sensor's
    geometry_weight."""
    if config.bev.geometry == "precision":
        return np.maximum(noise_sigmas(det, frame, config, mount_heights), 1e-3) ** -2.0
    factor = np.where(det.sensor == SENSOR_KINDS.index("radar"), config.sensors.radar.geometry_weight, 1.0)
    return np.repeat((-np.log1p(-det.boxes[:, 5]) * factor)[:, None], 3, axis=1)


def type_members(config: Config) -> np.ndarray:
    """(S, T) bool: sensor s (SENSOR_KINDS order) is part of feature type t."""
    return np.array([[s in config.type_sensors[t] for t in config.feature_types] for s in SENSOR_KINDS])
