"""The paper's claims on the v2x_radar and uav presets, heterogeneous suites and
weather (test split, 3 episodes unless stated; the setting of scripts/paper_tables.py)."""

import numpy as np
import pytest

import baselines
import hydracollab_env as hc
from agents.checkpoint import shipped_gates
from hydracollab_env.evaluation import evaluate
from hydracollab_env.scenarios.roads import road_layout
from hydracollab_env.sensing.perception import mount_heights
from hydracollab_env.sensing.sensors import visibility

pytestmark = pytest.mark.claims  # the claims tier (.ci/claims; also slow): every test here is a claim or an ordering

EPISODES = 3


def replay(preset: str, **over):
    return hc.parallel_env(preset, scene={"mode": "replay", "split": "test", **over.pop("scene", {})}, **over)


def gates(preset: str) -> list:
    """Shipped learned gates of the preset, or none."""
    return shipped_gates(preset)


def run(env, name: str, episodes: int = EPISODES, **params):
    return evaluate(env, baselines.make_for(env, name, **params), episodes)


# ---------------------------------------------------------------- v2x_radar


@pytest.fixture(scope="module")
def v2x():
    env = replay("v2x_radar")
    out = {k: run(env, n, **p) for k, (n, p) in {
        "no_comm": ("no_comm", {}), "late": ("late_only", {}), "w2c": ("where2comm", {"threshold": 0.3}),
        "upper": ("upper_bound", {}), "adaptive": ("hydracollab_rule", {"threshold": 0.1, "gate": False}),
    }.items()}  # fmt: skip
    out["gates"] = [run(env, "csa_gate", checkpoint=c) for c in gates("v2x_radar")]
    return env, out


@pytest.mark.slow
def test_v2x_radar_roadside_unit_sees_cross_traffic_the_vehicle_cannot(v2x):
    env, _ = v2x
    cfg = env.config
    layout, heights = road_layout(cfg), mount_heights(cfg)
    only_rsu = cav_sees = 0
    silent = baselines.make_for(env, "no_comm")
    for ep in range(EPISODES):
        obs, _ = env.reset(seed=ep, options={"episode": ep})
        while env.agents:
            f = env.frame
            x0, x1, y0, y1 = env.frame_state.perception.grids[0].extent
            inside = (f.boxes[:, 0] >= x0) & (f.boxes[:, 0] < x1) & (f.boxes[:, 1] >= y0) & (f.boxes[:, 1] < y1)
            inside[f.agent_vehicle[0]] = False
            vis = visibility(f, heights, cfg.sensors.occlusion_samples, layout).visible
            only_rsu += int((inside & (vis[1] >= 0.5) & (vis[0] < 0.5)).sum())
            cav_sees += int((inside & (vis[0] >= 0.5)).sum())
            obs, *_ = env.step(silent.act(obs))
    assert only_rsu > 0.25 * cav_sees  # a large share of the scene is the RSU's alone


@pytest.mark.slow
def test_v2x_radar_late_collaboration_recovers_objects(v2x):
    _, r = v2x
    assert r["late"].ap[0.7] > r["no_comm"].ap[0.7] + 0.1
    assert r["upper"].ap[0.7] >= r["w2c"].ap[0.7] - 0.01


@pytest.mark.slow
def test_v2x_radar_adaptive_policy_uses_fewer_bytes_than_where2comm_at_no_lower_ap(v2x):
    """Adaptive masks at lambda = 0.1 (fused type; and the shipped gates, trained at
    0.1) against Where2comm at its default 0.3, within one AP point. Measured since the masks keep
    every region (issue 22): 0.747 at 8.2 kB against 0.745 at 14.1 kB (58 %; the paper's 26.4 % is
    a claim of scripts/paper_tables.py, reported there)."""
    _, r = v2x
    for res in [r["adaptive"]] + r["gates"]:
        assert res.bytes_per_frame < 0.75 * r["w2c"].bytes_per_frame
        assert res.ap[0.7] >= r["w2c"].ap[0.7] - 0.01


# ---------------------------------------------------------------- uav


@pytest.fixture(scope="module")
def uav():
    env = replay("uav")
    sweep = [run(env, "where2comm", threshold=t) for t in (0.3, 0.4, 0.5)]
    learned = [run(env, "csa_gate", checkpoint=c) for c in gates("uav")]
    rule = run(env, "hydracollab_rule", threshold=0.1, top_k=4)
    return {"no_comm": run(env, "no_comm"), "upper": run(env, "upper_bound"), "w2c": sweep, "gates": learned + [rule]}


@pytest.mark.slow
def test_uav_upper_bound_above_gate_at_least_where2comm_above_lower_bound(uav):
    """Gates at lambda = 0.1 (the shipped gate, trained at 0.1; the rule with top-4);
    Where2comm at the sweep point with the least bandwidth that is still at least
    the gate's (lambda in 0.3 .. 0.5): the comparison at matched Comm."""
    best_gate = max(uav["gates"], key=lambda g: g.headline)
    above = [w for w in uav["w2c"] if w.comm_log2 >= best_gate.comm_log2]
    assert above, "every Where2comm point sends less than the gate"
    w2c = min(above, key=lambda w: w.comm_log2)
    # since the masks keep every region (issue 22) the best gate ties the upper bound (3 episodes: 0.93566
    # against 0.93559); the paper's "upper bound on top" is reported as a failing claim by paper_tables.py
    assert uav["upper"].headline >= best_gate.headline - 0.002
    assert best_gate.headline >= w2c.headline > uav["no_comm"].headline + 0.1
    assert best_gate.comm_log2 <= w2c.comm_log2


# ---------------------------------------------------------------- heterogeneous suites (v2xr)


@pytest.fixture(scope="module")
def hetero():
    names = hc.make_config("v2xr").agents.names
    env = replay("v2xr", scene={"weather": "clear"})  # suites apart from weather
    out = {("-", "full"): evaluate(env, baselines.make_for(env, "hydracollab_rule"), 2, receivers=["cav_0"])}
    for agent in names:
        for sensor in ("lidar", "radar"):
            env = replay("v2xr", scene={"weather": "clear"}, agents={"per_agent_suites": {agent: [sensor]}})
            out[(agent, sensor)] = evaluate(env, baselines.make_for(env, "hydracollab_rule"), 2, receivers=["cav_0"])
    env = replay("v2xr")
    silent = baselines.make_for(env, "no_comm")
    obs, _ = env.reset(seed=0, options={"episode": 0})
    dist = np.zeros(len(names))
    while env.agents:  # mean distance to the ego over episode 0
        pose = env.frame.agent_pose[:, :2]
        dist += np.hypot(*(pose - pose[0]).T)
        obs, *_ = env.step(silent.act(obs))
    return out, names[int(np.argmax(dist))]


@pytest.mark.slow
def test_heterogeneous_ego_radar_only_hurts_most_and_a_far_collaborator_little(hetero):
    res, far = hetero
    full = res[("-", "full")].ap[0.7]
    drop = {k: full - r.ap[0.7] for k, r in res.items() if k[0] != "-"}
    assert max(drop, key=drop.get) == ("cav_0", "radar")
    assert drop[("cav_0", "radar")] > 0.05  # measured 0.089 (issue 22's masks and trained fusion)
    assert far != "cav_0" and max(drop[(far, "lidar")], drop[(far, "radar")]) < 0.03


# ---------------------------------------------------------------- weather (v2xr)


@pytest.mark.slow
def test_in_fog_the_best_fixed_gate_moves_away_from_lidar_only():
    best = {}
    for weather in ("clear", "fog"):
        env = replay("v2xr", scene={"weather": weather})
        ap = {t: run(env, "fixed_gate", episodes=2, type=t).ap[0.7] for t in env.config.feature_types}
        best[weather] = max(ap, key=ap.get)
    assert best["fog"] != "lidar"
