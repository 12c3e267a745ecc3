"""The built-in scenarios: the paper's three datasets' analogs and the crowded highway (docs/model.md,
"Presets"). Each is a :class:`~.registry.Scenario`; ``v2xr_dense`` is a variant of ``v2xr``."""

from __future__ import annotations

from ..config import CAMERAS, V2X_TYPES, AgentsConfig, BevConfig, CommConfig, Config, SceneConfig
from .registry import Scenario, register

LIDAR_RADAR = {
    "feature_types": V2X_TYPES,
    "type_sensors": {"lidar": ("lidar",), "radar": ("radar",), "lidar+radar": ("lidar", "radar")},
}


class V2XR(Scenario):
    """V2X-R analog: dense highway, 4 CAVs + 1 RSU, lidar / radar / lidar+radar."""

    name, gym_name = "v2xr", "V2XR"

    def config(self) -> Config:
        scene = SceneConfig(weather="mixed")
        bev = BevConfig(calibration_weather=dict(scene.weather_shares))  # trained on the mixed train split
        return Config(scenario=self.name, gate_top_k=1, **LIDAR_RADAR, scene=scene, bev=bev)


# Crowded V2X-R highway: 16 CAVs + 2 RSUs, 6 peer slots, one shared channel.
# Traffic: 60 vehicles at highway-env's spacing factor 3.0 on 4 lanes measure 37 vehicles / km / lane
# over the middle 80 % of the scene (v2xr: 25); the Highway Capacity Manual (6th ed., 2016, exhibit
# 12-15) puts a basic freeway segment above 28 pc / km / lane (45 pc / mi / ln) in LOS F, congested.
# 16 of the 60 connected (27 % penetration) spanning ~100 m; WHALES (Chen et al., 2024), a V2X
# dataset built for communication studies, averages 8.4 agents a scene, so K = 6 slots keep each
# receiver's nearest ~6 of its ~7 usual peers.
# Channel: one 802.11p / ITS-G5 channel of 10 MHz at 6 Mbps (QPSK 1/2), the default rate of ETSI
# EN 302 663 and the lowest of IEEE 802.11-2016 clause 17's 10 MHz rates (6-27 Mbps), shared by all.
V2XR_DENSE = Scenario(
    "v2xr_dense",
    base="v2xr",
    overrides={
        "scene": {"vehicles_count": 60, "vehicles_density": 3.0},
        "agents": {"n_cav": 16, "n_rsu": 2},
        "comm": {"max_peers": 6},
        "channel": {"mode": "shared", "rate_mbps": 6.0},
    },
    gym_name="V2XRDense",
)


class V2XRadar(Scenario):
    """V2X-Radar analog: one CAV approaching an intersection, one RSU at the corner."""

    name, gym_name = "v2x_radar", "V2XRadar"

    def config(self) -> Config:
        return Config(
            scenario=self.name,
            gate_top_k=1,
            **LIDAR_RADAR,
            scene=SceneConfig(road="intersection", vehicles_count=20, truck_fraction=0.15),
            agents=AgentsConfig(
                n_cav=1, n_rsu=1, rsu_offset_m=(6.0, 6.0), rsu_grid_offset_m=(-6.0, -6.0), cav_grid_ahead_m=30.0
            ),
            bev=BevConfig(x_range_m=51.2, y_range_m=51.2, cell_m=0.8),
        )


class UAV(Scenario):
    """UAV3D analog: 5 drones in a cross formation, 5 cameras each."""

    name, gym_name = "uav", "UAV"

    def config(self) -> Config:
        return Config(
            scenario=self.name,
            feature_types=CAMERAS,
            type_sensors={c: (c,) for c in CAMERAS},
            gate_top_k=4,
            metric="distance",
            agents=AgentsConfig(n_cav=0, n_rsu=0, n_uav=5),
            bev=BevConfig(x_range_m=48.0, y_range_m=48.0, cell_m=1.5, nms_iou=0.1),
            comm=CommConfig(feature_channels={c: 64 for c in CAMERAS}),
        )


PAPER_PRESETS = ("v2xr", "v2x_radar", "uav")  # the paper's three datasets' analogs (its tables)
PRESETS = PAPER_PRESETS + ("v2xr_dense",)  # the built-in scenarios, in the order tables list them

for _scenario in (V2XR, V2XRadar, UAV, V2XR_DENSE):
    register(_scenario)
