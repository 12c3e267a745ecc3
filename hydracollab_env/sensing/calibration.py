"""The fusion's calibration model: what a receiver's fusion knows of each view's noise, for its
precision weights (``bev.calibration``): the sensors' own noise formulas (:func:`sensors.ranging_sigma`,
:func:`sensors.camera_sigmas`) with the noise factor a deployed detector learned ("trained") or the
episode's true one ("matched", an oracle)."""

from __future__ import annotations

import numpy as np

from ..config import CAMERAS, SENSOR_KINDS, Config
from ..world.scene import Frame
from ..world.weather import episode_weather
from .sensors import Detections, camera_sigmas, lidar_conditions, ranging_sigma


def noise_sigmas(det: Detections, frame: Frame, config: Config, mount_heights: np.ndarray) -> np.ndarray:
    """(K, 3) each detection's sigmas [position m, size m, yaw rad] from its sensor's noise model at
    the detection's range from its agent (cameras: slant range from the mount height, position the
    RMS of the depth and lateral sigmas), with the noise factor ``bev.calibration`` says the fusion
    knows: "matched", the episode's weather and the agent's lidar condition (an oracle);
    "trained", :func:`trained_noise_factor` (the training mix, a healthy sensor)."""
    matched = config.bev.calibration == "matched"
    weather = episode_weather(config.scene, frame.episode_seed)
    pose = frame.agent_pose[det.agent]
    ground = np.hypot(det.boxes[:, 0] - pose[:, 0], det.boxes[:, 1] - pose[:, 1])
    out = np.empty((len(det.boxes), 3))
    for s_idx, name in enumerate(SENSOR_KINDS):
        m = det.sensor == s_idx
        if not m.any():
            continue
        r = ground[m]
        if name in CAMERAS:
            p = config.sensors.camera
            slant = np.hypot(r, np.asarray(mount_heights, dtype=np.float64)[det.agent[m]])
            nf = p.weather_noise_factor[weather] if matched else trained_noise_factor(p, slant, config)
            depth, lateral = camera_sigmas(p, slant)
            out[m, 0] = np.sqrt(0.5 * (depth**2 + lateral**2)) * nf
        else:
            p = getattr(config.sensors, name)
            if name != "lidar":
                nf = 1.0  # radar: weather-proof
            elif matched:
                nf = lidar_conditions(frame, config, len(frame.agent_pose))[1][det.agent[m]]
            else:
                nf = trained_noise_factor(p, r, config)
            out[m, 0] = ranging_sigma(p, r) * nf
        out[m, 1], out[m, 2] = p.size_noise_m * nf, p.yaw_noise_rad * nf
    return out


def trained_noise_factor(p, reach_range: np.ndarray, config: Config) -> np.ndarray:
    """(K,) the noise factor a detector trained on ``bev.calibration_weather`` has learned for a
    healthy sensor `p` (lidar or camera config) at each range (m; cameras: slant): the root of
    the mean squared weather noise factor over the training weathers whose reach covers that
    range, weighted by their shares (a detector learns only from detections that exist: at 50 m
    a lidar trained on clear / fog / snow has seen clear-weather returns alone). A range no
    training weather reaches takes the whole mix."""
    shares = config.bev.calibration_weather
    r = np.asarray(reach_range, dtype=np.float64)
    num, den = np.zeros_like(r), np.zeros_like(r)
    total_num = total_den = 0.0
    for w, share in shares.items():
        if share <= 0:
            continue
        nf2 = p.weather_noise_factor[w] ** 2
        covered = r <= p.range_m * p.weather_range_factor[w]
        num += share * nf2 * covered
        den += share * covered
        total_num, total_den = total_num + share * nf2, total_den + share
    return np.sqrt(np.where(den > 0, num / np.maximum(den, 1e-300), total_num / total_den))
