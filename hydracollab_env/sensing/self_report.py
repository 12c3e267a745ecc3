"""What a sender can tell of its own sensors this frame, from its own data alone.

A V2X Collective Perception Message carries the sender's description of its sensors (ETSI TS
103 324, the Sensor Information Container: sensor type, detection area, quality). With
``comm.sensor_info`` each peer's pre-round message carries, per sensor of :func:`report_sensors`,
three numbers it estimates from its own detections of this frame, never the true weather or
sensor condition:

- ``returns``: its detections this frame / :data:`RETURNS_SCALE` (clipped to 1);
- ``reach``: the :data:`REACH_QUANTILE` quantile of its detections' distances from it over the
  sensor's nominal range (``sensors.<name>.range_m``; clipped to 1; 0 with no detection): the
  detection area it demonstrably covers now;
- ``flag``: self-diagnosed degradation, 1 when ``reach`` < :data:`FLAG_REACH` (a shortened
  reach is what fog, snow or a soiled cover do: ``sensors.lidar.weather_range_factor`` and
  ``degraded_range_factor``). Against the truth "the lidar's effective range factor (weather x
  cover) is at most :data:`DEGRADED_FACTOR`", measured on the v2xr train split's first 25 frames
  of its 32 episodes (4,000 agent-frames, 30 % degraded): false alarms 20 %, misses 8 %
  (``scripts/headroom_study.py`` measures them again on the test split). It fires in an empty
  stretch of road, and misses a degraded sensor that still sees a near car.

With ``comm.sensor_sectors = n`` (fidelity III) the report also carries, per sensor, its returns
in each of n equal azimuth sectors around the sender's heading (sector k spans
[-pi + 2 pi k / n, -pi + 2 pi (k + 1) / n) from the heading), each over ``RETURNS_SCALE / n`` and
clipped to 1: a window blocked over a sector (``sensors.<name>.blockage_*``) shows as a sector with
no returns, frame after frame, where its neighbours have them (point density is how blockage is
seen: Heinzler et al., IV 2019).

Each report is :func:`report_fields` float32 numbers per sensor, 4 bytes each, counted in the
pre-round bytes (``bytes_premap``) of every live peer.
"""

from __future__ import annotations

import numpy as np

from ..config import CAMERAS, SENSOR_KINDS, Config
from .perception import FramePerception

REPORT_FIELDS = ("returns", "reach", "flag")
RETURNS_SCALE = 32.0  # detections that read as a full report (a crowded frame's count)
REACH_QUANTILE = 0.9  # the far end of what it sees, robust to one distant false alarm
FLAG_REACH = 0.35  # reach below this share of the nominal range: the sender flags its sensor degraded
DEGRADED_FACTOR = 0.5  # the truth the flag is measured against: effective range factor <= this


def report_fields(config: Config) -> tuple:
    """The report's fields per sensor: :data:`REPORT_FIELDS`, then ``sector_k`` for each of the
    ``comm.sensor_sectors`` azimuth sectors."""
    return REPORT_FIELDS + tuple(f"sector_{k}" for k in range(config.comm.sensor_sectors))


def sector_of(bearing: np.ndarray, n_sectors: int) -> np.ndarray:
    """(K,) int sector in 0..n_sectors-1 of bearings (K,) relative to the heading, rad."""
    wrapped = (np.asarray(bearing, dtype=np.float64) + np.pi) % (2 * np.pi)
    return np.minimum((wrapped / (2 * np.pi) * n_sectors).astype(np.int64), n_sectors - 1)


def report_sensors(config: Config) -> tuple:
    """The sensors reported (SENSOR_KINDS order): those of the config's feature types."""
    used = {s for t in config.feature_types for s in t.split("+")}
    return tuple(s for s in SENSOR_KINDS if s in used)


def nominal_range(config: Config, sensor: str) -> float:
    """The sensor's nominal range, m (a camera's slant range)."""
    return float((config.sensors.camera if sensor in CAMERAS else getattr(config.sensors, sensor)).range_m)


def report_bytes(config: Config) -> float:
    """Bytes of one peer's report: S sensors x :func:`report_fields` float32 (0 with ``comm.sensor_info`` off)."""
    return float(len(report_sensors(config)) * len(report_fields(config)) * 4) if config.comm.sensor_info else 0.0


def sensor_reports(perc: FramePerception, config: Config) -> np.ndarray:
    """(A, S, F) float32 each agent's report of each of its sensors (zeros for a sensor it lacks), F the
    :func:`report_fields`."""
    sensors = report_sensors(config)
    n_a = len(perc.grids)
    n_sec = config.comm.sensor_sectors
    out = np.zeros((n_a, len(sensors), len(report_fields(config))), dtype=np.float32)
    det = perc.detections
    pose = perc.frame.agent_pose
    for k, s in enumerate(sensors):
        idx = SENSOR_KINDS.index(s)
        mine = det.sensor == idx
        dist = np.hypot(det.boxes[mine, 0] - pose[det.agent[mine], 0], det.boxes[mine, 1] - pose[det.agent[mine], 1])
        owner = det.agent[mine]
        scale = nominal_range(config, s)
        if n_sec:
            rel = np.arctan2(det.boxes[mine, 1] - pose[owner, 1], det.boxes[mine, 0] - pose[owner, 0]) - pose[owner, 2]
            counts = np.zeros((n_a, n_sec))
            np.add.at(counts, (owner, sector_of(rel, n_sec)), 1.0)
        for a in range(n_a):
            if not perc.has_sensor[a, idx]:
                continue
            d = dist[owner == a]
            reach = min(1.0, float(np.quantile(d, REACH_QUANTILE)) / scale) if len(d) else 0.0
            out[a, k, :3] = (min(1.0, len(d) / RETURNS_SCALE), reach, float(reach < FLAG_REACH))
            if n_sec:
                out[a, k, 3:] = np.minimum(1.0, counts[a] / (RETURNS_SCALE / n_sec))
    return out
