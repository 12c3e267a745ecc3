import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env.reward.metrics import (
    APAccumulator,
    comm_log2,
    frame_ap,
    frame_ap_batch,
    match_frame,
    match_frame_reference,
    thresholds_of,
    voc_ap,
)

# copy of ../shared/testdata/bev_ap_cases.json (shapely reference values), kept in-repo for CI
CASES = json.loads((Path(__file__).resolve().parents[2] / "data" / "bev_ap_cases.json").read_text())


@pytest.mark.parametrize("case", range(len(CASES["ap_cases"])))
def test_dataset_ap_matches_reference_cases(case):
    c = CASES["ap_cases"][case]
    acc = APAccumulator()
    for f in c["frames"]:
        acc.add(np.array(f["pred"]).reshape(-1, 6), np.array(f["gt"]).reshape(-1, 5))
    got = acc.ap()
    for thr, want in c["ap"].items():
        if want is None:
            assert np.isnan(got[float(thr)])
        else:
            assert abs(got[float(thr)] - want) <= 1e-6
            assert 0.0 <= got[float(thr)] <= 1.0


box = st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(0.5, 6), st.floats(0.5, 3), st.floats(-np.pi, np.pi))


@pytest.mark.parametrize("metric", ["iou", "distance"])
@settings(max_examples=80, deadline=None)
@given(st.lists(box, min_size=0, max_size=6), st.lists(box, min_size=0, max_size=6), st.integers(0, 10_000))
def test_batched_matching_agrees_with_plain_loop(metric, gt, pred_boxes, seed):
    rng = np.random.default_rng(seed)
    pred = np.array([list(p) + [float(rng.random())] for p in pred_boxes]).reshape(-1, 6)
    gt = np.array(gt).reshape(-1, 5)
    thresholds = thresholds_of(metric)
    s1, t1 = match_frame(pred, gt, thresholds, metric)
    s2, t2 = match_frame_reference(pred, gt, thresholds, metric)
    assert np.array_equal(s1, s2) and np.array_equal(t1, t2)


def test_frame_ap_rule_for_frames_without_ground_truth():
    none = np.zeros((0, 6))
    assert frame_ap(none, np.zeros((0, 5))) == 1.0
    assert frame_ap(np.array([[0, 0, 4, 2, 0, 0.9]]), np.zeros((0, 5))) == 0.0
    assert frame_ap(none, np.array([[0, 0, 4, 2, 0]])) == 0.0


def test_perfect_and_shifted_predictions():
    gt = np.array([[0, 0, 4.0, 2.0, 0.0], [10, 5, 4.0, 2.0, 0.0]])
    perfect = np.concatenate([gt, [[0.9], [0.8]]], axis=1)
    assert frame_ap(perfect, gt, 0.7) == 1.0
    shifted = perfect.copy()
    shifted[:, 0] += 1.0  # IoU (3*2)/(8+8-6) = 0.6
    assert frame_ap(shifted, gt, 0.5) == 1.0
    assert frame_ap(shifted, gt, 0.7) == 0.0
    batch = frame_ap_batch([perfect, shifted, np.zeros((0, 6))], [gt, gt, np.zeros((0, 5))], 0.7)
    assert list(batch) == [1.0, 0.0, 1.0]


def test_voc_ap_interpolates_all_points():
    # TP, FP, TP over 2 GT: precision 1, .5, .667 -> monotone 1, .667, .667; AP = .5*1 + .5*.667
    assert voc_ap(np.array([0.9, 0.8, 0.7]), np.array([1, 0, 1]), 2) == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_comm_log2():
    assert comm_log2(0) == 0.0
    assert comm_log2(1024) == 10.0


@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.tuples(st.lists(box, max_size=5), st.lists(box, max_size=5), st.integers(0, 999)), min_size=1, max_size=5
    ),
    st.sampled_from([0.3, 0.5, 0.7]),
)
def test_batched_frame_ap_agrees_with_one_frame_at_a_time(frames, thr):
    preds, gts = [], []
    for gt, pb, seed in frames:
        rng = np.random.default_rng(seed)
        preds.append(np.array([list(p) + [float(rng.random())] for p in pb]).reshape(-1, 6))
        gts.append(np.array(gt).reshape(-1, 5))
    want = []
    for p, g in zip(preds, gts):
        if len(g) == 0:
            want.append(1.0 if len(p) == 0 else 0.0)
        else:
            s, tp = match_frame_reference(p, g, (thr,))
            want.append(voc_ap(s, tp[:, 0], len(g)))
    assert np.allclose(frame_ap_batch(preds, gts, thr), want, atol=1e-12)


def test_regression_perfect_frame_ap_is_not_above_one_by_rounding():
    gt = np.array([[10.0 * k, 0, 4, 2, 0] for k in range(9)])
    pred = np.concatenate([gt, np.linspace(0.9, 0.5, 9)[:, None]], axis=1)
    aps = frame_ap_batch([pred] * 3, [gt] * 3, 0.5)
    assert np.all(aps <= 1.0) and np.allclose(aps, 1.0)


def test_distance_map_counts_a_box_by_its_centre_error_only():
    DISTANCE_THRESHOLDS = thresholds_of("distance")
    gt = np.array([[0, 0, 4.0, 2.0, 0.0]])
    off = np.array([[0.8, 0.6, 9.0, 1.0, 1.2, 0.9]])  # 1.0 m off, wrong size and yaw: IoU would reject it
    assert frame_ap(off, gt, 0.3) == 0.0
    aps = [frame_ap(off, gt, (t,), "distance") for t in DISTANCE_THRESHOLDS]
    assert aps == [0.0, 1.0, 1.0, 1.0]  # 0.5 m misses it; 1, 2 and 4 m (inclusive) match it
    assert frame_ap(off, gt, DISTANCE_THRESHOLDS, "distance") == pytest.approx(0.75)  # mAP: mean over thresholds
    acc = APAccumulator(DISTANCE_THRESHOLDS, "distance")
    acc.add(off, gt)
    assert acc.ap() == {0.5: 0.0, 1.0: 1.0, 2.0: 1.0, 4.0: 1.0}
