import numpy as np
import pytest
from conftest import live_frame, synthetic_frame
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env import make_config
from hydracollab_env.comm.delivery import deliver_inter
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.fusion import fused_entries, fused_entries_reference
from hydracollab_env.comm.geometry import comm_geometry
from hydracollab_env.reward.metrics import frame_ap
from hydracollab_env.sensing.bev import rasterise_reference
from hydracollab_env.sensing.perception import (
    decode_reference,
    geometry_weights,
    mount_heights,
    nms,
    nms_keep,
    nms_reference,
    perceive,
)
from hydracollab_env.world.boxes import rotated_iou

P_ALL = {"p_detect_max": 1.0, "false_positive_rate": 0.0, "degraded_prob": 0.0}


def test_sparse_decoder_agrees_with_dense_plain_loop_on_real_frames():
    cfg = make_config("v2xr")
    perc = perceive(live_frame(cfg, 1_000_001, 3), cfg)
    weights = geometry_weights(perc.detections, perc.frame, cfg, mount_heights(cfg))
    for a, grid in enumerate(perc.grids):
        mine = perc.detections.agent == a
        dense = rasterise_reference(perc.detections.boxes[mine], grid, weights[mine])
        assert np.allclose(perc.features(a, ["lidar", "radar"], grid), dense, rtol=1e-12, atol=1e-9)
        ref = nms(decode_reference(dense, grid, cfg.bev.det_threshold), cfg.bev.nms_iou)
        got = perc.local_boxes[a]
        assert len(got) == len(ref)
        assert np.allclose(np.sort(got, axis=0), np.sort(ref, axis=0), atol=1e-9)


box = st.tuples(
    st.floats(-5, 5),
    st.floats(-3, 3),
    st.floats(0.5, 6),
    st.floats(0.5, 3),
    st.floats(-np.pi, np.pi),
    st.floats(0.01, 0.99),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(box, min_size=0, max_size=14), st.sampled_from([0.1, 0.3, 0.5]))
def test_compiled_nms_agrees_with_plain_loop(boxes, thr):
    b = np.array(boxes, dtype=np.float64).reshape(-1, 6)
    assert np.array_equal(nms(b, thr), nms_reference(b, thr))


def test_grouped_nms_equals_nms_of_each_group_alone():
    rng = np.random.default_rng(3)
    b = np.c_[
        rng.uniform(-6, 6, (60, 2)),
        rng.uniform(3, 5, 60),
        rng.uniform(1.5, 2, 60),
        rng.normal(0, 0.3, 60),
        rng.random(60),
    ]
    group = rng.integers(0, 3, 60)
    order = np.lexsort((-b[:, 5], group))
    b, group = b[order], group[order]
    keep = nms_keep(b, group, 0.2)
    assert 0 < keep.sum() < len(b)
    for g in range(3):
        assert np.array_equal(b[keep & (group == g)], nms_reference(b[group == g], 0.2))


def _pair_config(**sensors):
    return make_config(
        "v2xr",
        scene={"weather": "clear"},
        agents={"n_cav": 2, "n_rsu": 0, "suites": {"cav": ["lidar"], "rsu": ["lidar"]}},
        sensors={"lidar": {**P_ALL, **sensors}},
    )


def _fused(cfg, perc, regions_value: int) -> list:
    """Every agent's final detections when each asks every peer for everything, in cells `regions_value`."""
    h, w = cfg.bev.height, cfg.bev.width
    n_a, n_t = len(perc.grids), len(cfg.feature_types)
    req = np.ones((n_a, n_a - 1, n_t), dtype=bool)
    return exchange(
        make_round(perc, comm_geometry(perc, cfg), cfg), req, np.full((n_a, n_a - 1, h, w), regions_value)
    ).fused


def test_occluded_object_is_found_only_with_collaboration():
    cfg = _pair_config()
    boxes = [[0, 0, 5, 2, 0], [10, 0, 5, 2, 0], [20, 0, 5, 2, 0], [20, 8, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, 0, 0], [20, 8, 0]], [0, 3])
    perc = perceive(f, cfg)
    hidden = f.boxes[2:3]
    assert frame_ap(perc.local_boxes[0], hidden, 0.5) == 0.0  # agent 0 alone misses it
    for mode in (2, 1):  # intermediate features or late boxes from the peer
        fused = _fused(cfg, perc, mode)
        assert rotated_iou(fused[0][:, :5], hidden).max() >= 0.5


def test_two_weak_views_make_a_detection_that_late_fusion_misses():
    # far, dim target: each view's score ~0.17 stays below the 0.25 detection threshold
    cfg = _pair_config(score_max=0.2, pos_noise_m=0.0, pos_noise_per_m=0.0)
    boxes = [[0, 0, 5, 2, 0], [0, 8, 5, 2, 0], [30, 4, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, 0, 0], [0, 8, 0]], [0, 1])
    perc = perceive(f, cfg)
    target = f.boxes[2]
    near = lambda bs: [b for b in bs if np.hypot(b[0] - target[0], b[1] - target[1]) < 1.0]  # noqa: E731
    assert not near(perc.local_boxes[0]) and not near(perc.local_boxes[1])
    late = _fused(cfg, perc, 1)
    inter = _fused(cfg, perc, 2)
    assert not near(late[0])
    found = near(inter[0])
    assert len(found) == 1 and found[0][5] >= cfg.bev.det_threshold


def test_late_boxes_are_the_senders_output_after_its_intermediate_fusion():
    # agents 1 and 2 see a far, dim target weakly (score ~0.17 each, below the 0.25 threshold);
    # agent 0 senses nothing and asks agent 1 for its late boxes everywhere
    cfg = make_config(
        "v2xr",
        scene={"weather": "clear"},
        agents={
            "n_cav": 3,
            "n_rsu": 0,
            "suites": {"cav": ["lidar"], "rsu": ["lidar"]},
            "per_agent_suites": {"cav_0": []},
        },
        sensors={"lidar": {**P_ALL, "score_max": 0.2, "pos_noise_m": 0.0, "pos_noise_per_m": 0.0}},
    )
    boxes = [[0, -8, 5, 2, 0], [0, 0, 5, 2, 0], [0, 8, 5, 2, 0], [30, 4, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, -8, 0], [0, 0, 0], [0, 8, 0]], [0, 1, 2], seed=1)  # a seed where both detect it
    perc = perceive(f, cfg)
    assert sorted(perc.detections.agent[np.abs(perc.detections.boxes[:, 0] - 30) < 1]) == [1, 2]
    geo = comm_geometry(perc, cfg)
    near = lambda bs: [b for b in bs if np.hypot(b[0] - 30, b[1] - 4) < 1.0]  # noqa: E731
    assert not near(perc.local_boxes[1]) and not near(perc.local_boxes[2])
    h, w, n_t = cfg.bev.height, cfg.bev.width, len(cfg.feature_types)
    req = np.zeros((3, 2, n_t), dtype=bool)
    reg = np.zeros((3, 2, h, w), dtype=np.int64)
    reg[0, 0] = 1  # agent 0: agent 1's (slot 0) late boxes in every cell
    alone = exchange(make_round(perc, geo, cfg), req, reg)
    assert not near(alone.deliveries[0].late[0]) and not near(alone.fused[0])
    req[1, 1, cfg.feature_types.index("lidar")] = True  # agent 1: agent 2's (slot 1) lidar features ...
    reg[1, 1] = 2  # ... in every cell
    both = exchange(make_round(perc, geo, cfg), req, reg)
    assert len(near(both.outputs[1])) == 1  # O_1 holds the target
    got = near(both.deliveries[0].late[0])
    assert len(got) == 1 and got[0][5] >= cfg.bev.det_threshold
    assert len(near(both.fused[0])) == 1
    late_bytes = sum(len(b) for b in both.deliveries[0].late) * cfg.comm.box_dim * 4
    assert both.deliveries[0].bytes_late == late_bytes and both.deliveries[0].bytes_inter == 0


@pytest.mark.parametrize("regions_value", [1, 2])
def test_an_agent_drops_peers_views_of_its_own_vehicle(regions_value):
    cfg = _pair_config()
    f = synthetic_frame([[0, 0, 5, 2, 0.3], [15, 3, 5, 2, 0]], [[0, 0, 0.3], [15, 3, 0]], [0, 1], seed=0)
    perc = perceive(f, cfg)
    on_ego = lambda bs: [b for b in bs if np.hypot(b[0], b[1]) < 1.0]  # noqa: E731
    assert len(on_ego(perc.local_boxes[1])) == 1  # agent 1 sees agent 0's car (a true object for it) ...
    fused = _fused(cfg, perc, regions_value)
    assert not on_ego(fused[0])  # ... which agent 0 receives and drops, late or intermediate
    assert len(on_ego(fused[1])) == 1


def test_max_fusion_does_not_accumulate_evidence():
    cfg = make_config(
        "v2xr",
        scene={"weather": "clear"},
        agents={"n_cav": 2, "n_rsu": 0, "suites": {"cav": ["lidar"], "rsu": ["lidar"]}},
        sensors={"lidar": {**P_ALL, "score_max": 0.2, "pos_noise_m": 0.0, "pos_noise_per_m": 0.0}},
        comm={"fusion": "max"},
    )
    boxes = [[0, 0, 5, 2, 0], [0, 8, 5, 2, 0], [30, 4, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, 0, 0], [0, 8, 0]], [0, 1])
    perc = perceive(f, cfg)
    inter = _fused(cfg, perc, 2)
    assert not [b for b in inter[0] if np.hypot(b[0] - 30, b[1] - 4) < 1.0]


@pytest.mark.parametrize("budget", [None, 3e4])
def test_compiled_entry_selection_agrees_with_plain_loop(budget):
    cfg = make_config("v2xr", comm={"budget_bytes": budget})
    perc = perceive(live_frame(cfg, 1_000_002, 2), cfg)
    geo = comm_geometry(perc, cfg)
    rng = np.random.default_rng(5)
    n_a, n_t = len(perc.grids), len(cfg.feature_types)
    req = rng.random((n_a, n_a - 1, n_t)) < 0.5
    reg = rng.integers(0, 3, (n_a, n_a - 1, cfg.bev.height, cfg.bev.width))
    ds = deliver_inter(perc, geo, req, reg, cfg)
    assert (budget is None) == all(d.trimmed is None for d in ds)
    receivers = [0, 2, 3, 4]
    got = fused_entries(perc, geo, receivers, [ds[i] for i in receivers])
    want = fused_entries_reference(perc, geo, receivers, [ds[i] for i in receivers])
    assert len(got[0]) > len(perc.entry_agent) // 2
    for g, w in zip(got, want):
        assert np.array_equal(g, w)
