"""Fusion geometry: precision-weighted box averages, evidence that still accumulates."""

import numpy as np
from conftest import synthetic_frame
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env import make_config
from hydracollab_env.reward.scoring import ground_truths
from hydracollab_env.sensing.bev import Grid, rasterise
from hydracollab_env.sensing.perception import decode_reference, nms, perceive

BEV = make_config("v2xr").bev
GRID = Grid.around(np.array([0.0, 0.0]), BEV)
TRUTH = np.array([10.3, 1.1, 4.6, 1.9, 0.2])


def top_box(feature: np.ndarray) -> np.ndarray:
    """The most confident decoded box (6,) of a dense feature."""
    boxes = nms(decode_reference(feature, GRID, BEV.det_threshold), BEV.nms_iou)
    assert len(boxes)
    return boxes[0]


def errors(box: np.ndarray) -> np.ndarray:
    """[centre distance m, |dl|, |dw|, |dyaw|] of a box against TRUTH."""
    return np.array(
        [np.hypot(*(box[:2] - TRUTH[:2])), abs(box[2] - TRUTH[2]), abs(box[3] - TRUTH[3]), abs(box[4] - TRUTH[4])]
    )


@settings(max_examples=80, deadline=None)
@given(
    st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-0.5, 0.5), st.floats(-0.3, 0.3)),
    st.floats(-0.3, 0.3),
    st.floats(0.3, 0.95),
    st.floats(0.3, 0.95),
    st.floats(0.02, 0.3),
    st.floats(1.0, 30.0),
)
def test_a_true_but_coarse_view_never_moves_the_box_away_from_the_truth(err, yaw_err, s_fine, s_coarse, sig, ratio):
    fine = np.array([[TRUTH[0] + err[0], TRUTH[1] + err[1], TRUTH[2] + err[2], TRUTH[3] + err[3] / 2, 0, s_fine]])
    fine[0, 4] = TRUTH[4] + yaw_err
    coarse = np.array([[*TRUTH, s_coarse]])
    w_fine = np.full((1, 3), sig**-2.0)
    w_coarse = w_fine / ratio**2  # sigma `ratio` times the fine view's
    alone = top_box(rasterise(fine, GRID, w_fine))
    both = top_box(rasterise(fine, GRID, w_fine) + rasterise(coarse, GRID, w_coarse))
    assert np.all(errors(both) <= errors(alone) + 1e-9)


def test_precision_weighting_keeps_the_precise_views_geometry_where_evidence_weighting_does_not():
    lidar = np.array([[*TRUTH[:2], 4.6, 1.9, 0.2, 0.4]])  # weak but precise
    radar = np.array([[TRUTH[0] + 0.9, TRUTH[1] - 0.5, 5.6, 2.6, 0.5, 0.7]])  # confident but coarse
    ev = lambda d: -np.log1p(-d[:, 5])  # noqa: E731
    precision = rasterise(lidar, GRID, np.array([[0.1**-2, 0.1**-2, 0.03**-2]])) + rasterise(
        radar, GRID, np.array([[0.5**-2, 0.6**-2, 0.25**-2]])
    )
    evidence = rasterise(lidar, GRID, np.repeat(ev(lidar)[:, None], 3, 1)) + rasterise(
        radar, GRID, np.repeat(0.25 * ev(radar)[:, None], 3, 1)
    )
    p, e = errors(top_box(precision)), errors(top_box(evidence))
    assert p[0] < 0.1 < e[0] and p[1] < 0.1 < e[1]
    assert np.isclose(top_box(precision)[5], top_box(evidence)[5])  # the same evidence, the same score


def test_radar_clutter_still_makes_false_positives_under_precision_weighting():
    cfg = make_config(
        "v2xr",
        agents={"n_cav": 2, "n_rsu": 0, "suites": {"cav": ["lidar", "radar"]}},
        sensors={"lidar": {"false_positive_rate": 0.0}, "radar": {"guardrail_clutter_rate": 40.0}},
    )
    assert cfg.bev.geometry == "precision"
    f = synthetic_frame([[0, 4, 5, 2, 0], [900, 4, 5, 2, 0]], [[0, 4, 0], [900, 4, 0]], [0, 1], seed=3)
    perc = perceive(f, cfg)  # lidar+radar fused locally; no other vehicle near agent 0
    assert len(ground_truths(f, perc)[0]) == 0
    assert len(perc.local_boxes[0]) > 0  # nothing there, yet boxes: the clutter's evidence decodes


def test_dropping_own_vehicles_batched_equals_its_plain_loop_and_keeps_every_other_box():
    from conftest import synthetic_frame

    from hydracollab_env.comm.fusion import drop_own_vehicles, drop_own_vehicles_reference

    rng = np.random.default_rng(7)
    for trial in range(30):
        n = 6
        cars = np.column_stack(
            [rng.uniform(0, 60, n), rng.uniform(0, 12, n), rng.uniform(4, 12, n), rng.uniform(1.8, 2.6, n),
             rng.uniform(-np.pi, np.pi, n)]
        )  # fmt: skip
        frame = synthetic_frame(cars, np.zeros((4, 3)), np.array([0, 2, -1, 5]))
        agents = rng.integers(0, 4, rng.integers(1, 7))
        boxes = []
        for a in agents:
            k = int(rng.integers(0, 5))
            b = np.column_stack([rng.uniform(0, 60, k), rng.uniform(0, 12, k), rng.uniform(0, 5, (k, 4))])
            if frame.agent_vehicle[a] >= 0 and trial % 2:  # one box right on the receiver's own car
                b = np.vstack([b, np.r_[cars[frame.agent_vehicle[a], :2] + 0.1, 4.5, 1.9, 0.0, 0.9]])
            boxes.append(b)
        got, ref = drop_own_vehicles(boxes, frame, agents), drop_own_vehicles_reference(boxes, frame, agents)
        assert len(got) == len(ref)
        for g, r in zip(got, ref):
            assert np.array_equal(g, r)
        for a, b, g in zip(agents, boxes, got):
            if frame.agent_vehicle[a] < 0:
                assert np.array_equal(g, b)  # a roadside unit keeps every box
            elif trial % 2:
                assert len(g) < len(b)  # the box on its own car is gone


def test_stacked_reads_rows_of_one_parent_without_a_copy_and_stacks_anything_else():
    from hydracollab_env.comm.fusion import stacked

    rng = np.random.default_rng(0)
    parent = rng.random((6, 2, 3, 4, 5)) > 0.5
    rows = [parent[4], parent[1], parent[1]]
    got, at = stacked(rows, parent.shape[1:])
    assert got is parent and at.tolist() == [4, 1, 1]
    loose = [rng.random((2, 3, 4, 5)) > 0.5, parent[2]]  # not all of one parent: a stack
    got, at = stacked(loose, parent.shape[1:])
    assert got is not parent and at.tolist() == [0, 1]
    for a, k in zip(loose, at):
        np.testing.assert_array_equal(got[k], a)
    strided = [parent[:, :, :, ::2][0]]  # not contiguous rows: a stack
    got, at = stacked(strided, strided[0].shape)
    np.testing.assert_array_equal(got[at[0]], strided[0])
    empty, at = stacked([], (2, 3, 4, 5))
    assert empty.shape == (0, 2, 3, 4, 5) and len(at) == 0
