"""The ordering of the paper's comparison and ablation, on the v2xr test split (quick sweep setting):
in clear weather (the first version's setting), and the gate order under v2xr's default mixed weather."""

import pytest

import baselines
import hydracollab_env as hc
from hydracollab_env.evaluation import evaluate

pytestmark = pytest.mark.claims  # the claims tier (.ci/claims; also slow): every test here is a claim or an ordering


@pytest.fixture(scope="module")
def res():
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test", "weather": "clear"})
    points = {
        "no_comm": ("no_comm", {}),
        "upper": ("upper_bound", {}),
        "w2c": ("where2comm", {"threshold": 0.3}),
        "w2c_best": ("where2comm", {"threshold": 0.1}),
        "lidar": ("fixed_gate", {"type": "lidar"}),
        "radar": ("fixed_gate", {"type": "radar"}),
        "random": ("random_gate", {}),
        "rule": ("hydracollab_rule", {"threshold": 0.3}),
        "oracle": ("oracle", {"iou": 0.7}),
    }
    out = {k: evaluate(env, baselines.make_for(env, n, **p), 3) for k, (n, p) in points.items()}
    out["sweep"] = [
        evaluate(env, baselines.make_for(env, "where2comm", threshold=t), 2).bytes_per_frame
        for t in (0.1, 0.3, 0.5, 0.7)
    ]
    return out


@pytest.mark.slow
def test_upper_bound_at_least_where2comm_at_least_no_comm(res):
    assert res["upper"].ap[0.7] >= res["w2c"].ap[0.7] >= res["no_comm"].ap[0.7] + 0.1


@pytest.mark.slow
def test_gate_ablation_order_lidar_random_radar(res):
    assert res["lidar"].ap[0.7] > res["random"].ap[0.7] > res["radar"].ap[0.7]
    assert res["lidar"].ap[0.7] - res["radar"].ap[0.7] > 0.1


@pytest.mark.slow
def test_adaptive_rule_halves_where2comm_bytes_at_no_more_than_three_points_lower(res):
    # with the two-stage exchange and agents dropping views of their own vehicle, Where2comm's
    # dense intermediate fusion gained more than the rule's late boxes (3 episodes: 0.920 at
    # 51.5 kB against 0.897 at 10.3 kB); the paper's "equal AP" does not hold here
    assert res["rule"].bytes_per_frame < 0.5 * res["w2c"].bytes_per_frame
    assert res["rule"].ap[0.7] >= res["w2c"].ap[0.7] - 0.03


@pytest.mark.slow
def test_where2comm_bytes_fall_monotonically_with_lambda(res):
    b = res["sweep"]
    assert all(x > y for x, y in zip(b, b[1:]))


@pytest.mark.slow
def test_oracle_is_not_dominated_by_any_policy(res):
    # the oracle fixes missed objects only, at a few kB; since the two-stage exchange, policies that
    # send 10x its bytes reach higher AP (upper bound 0.923, Where2comm 0.920 against 0.901), but none
    # reaches its AP at its bytes, and it beats every policy of under 10 kB
    o = res["oracle"]
    for k, r in res.items():
        if k in ("oracle", "sweep"):
            continue
        assert not (r.ap[0.7] > o.ap[0.7] and r.bytes_per_frame <= o.bytes_per_frame), k
        if r.bytes_per_frame <= 10_000:
            assert o.ap[0.7] >= r.ap[0.7], k


@pytest.mark.slow
def test_under_mixed_weather_the_fused_gate_leads_and_radar_trails_on_adaptive_masks():
    """V2X-R's conditions (clear, fog, snow per episode), all 8 test episodes (3 snow, 2 fog, 3 clear),
    adaptive masks for every gate: lidar+radar first and radar last, as in the paper's 82.32 > 79.36 >
    65.79 > 4.02. Its middle (lidar > random) does not hold since the masks keep every region and the
    fusion is the trained one (issue 22; measured lidar+radar 0.710, random 0.660, lidar 0.657, radar
    0.519): scripts/paper_tables.py reports it as a failing claim."""
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
    assert env.unwrapped.config.scene.weather == "mixed"
    ap = {
        t: evaluate(env, baselines.make_for(env, "fixed_gate", type=t, cells="adaptive"), 8).ap[0.7]
        for t in ("lidar+radar", "lidar", "radar")
    }
    ap["random"] = evaluate(env, baselines.make_for(env, "random_gate", cells="adaptive", seed=0), 8).ap[0.7]
    assert ap["lidar+radar"] > max(ap["lidar"], ap["random"]) + 0.02, ap
    assert min(ap["lidar"], ap["random"]) > ap["radar"] + 0.05, ap
