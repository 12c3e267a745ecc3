"""The properties that make the environment meaningful, on the v2xr test split."""

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env.reward.metrics import APAccumulator


def evaluate(env, make_action, episodes=3):
    acc = APAccumulator()
    n_bytes = []
    for k in range(episodes):
        env.reset(options={"episode": k})
        while env.agents:
            _, _, _, _, info = env.step({a: make_action(env) for a in env.agents})
            for a in info:
                acc.add(env.last_detections[a], env.last_gt[a])
                n_bytes.append(info[a]["bytes"])
    return acc.ap(), float(np.mean(n_bytes))


def constant(types=None, region=2):
    def act(env):
        req = np.zeros((env.n_peers, env.n_types), dtype=np.int8)
        if types is not None:
            req[:, [env.config.feature_types.index(t) for t in types]] = 1
        return {"request": req.ravel(), "regions": np.full((env.n_peers,) + env.grid_shape, region, dtype=np.int64)}

    return act


@pytest.fixture(scope="module")
def results():
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
    runs = {
        "none": constant(None, 0),
        "all": constant(["lidar", "radar", "lidar+radar"]),
        "lidar": constant(["lidar"]),
        "radar": constant(["radar"]),
    }
    return {k: evaluate(env, fn) for k, fn in runs.items()}


@pytest.mark.slow
def test_asking_for_everything_beats_asking_for_nothing(results):
    (none, b0), (full, b1) = results["none"], results["all"]
    assert b0 == 0 and b1 > 0
    assert full[0.5] > none[0.5] + 0.05
    assert full[0.7] > none[0.7] + 0.1


@pytest.mark.slow
def test_lidar_requests_beat_radar_requests_by_a_wide_margin(results):
    lidar, radar = results["lidar"][0], results["radar"][0]
    assert lidar[0.7] > radar[0.7] + 0.1
    assert results["lidar"][1] == results["radar"][1]  # same bytes: same cells, same channel width
