import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from hydracollab_env.world.boxes import box_corners, candidate_pairs, rotated_iou, rotated_iou_reference

# copy of ../shared/testdata/bev_ap_cases.json (shapely reference values), kept in-repo for CI
CASES = json.loads((Path(__file__).resolve().parents[2] / "data" / "bev_ap_cases.json").read_text())

box = st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(0.5, 6), st.floats(0.5, 3), st.floats(-np.pi, np.pi))


def test_rotated_iou_matches_shapely_reference_values():
    a = np.array([p["a"] for p in CASES["iou_pairs"]])
    b = np.array([p["b"] for p in CASES["iou_pairs"]])
    want = np.array([p["iou"] for p in CASES["iou_pairs"]])
    assert np.allclose(np.diag(rotated_iou(a, b)), want, atol=1e-6, rtol=0)
    assert np.allclose(np.diag(rotated_iou_reference(a, b)), want, atol=1e-6, rtol=0)


@settings(max_examples=150, deadline=None)
@given(st.lists(box, min_size=1, max_size=5), st.lists(box, min_size=1, max_size=5))
def test_vectorised_iou_agrees_with_loop_and_shapely(a, b):
    a, b = np.array(a), np.array(b)
    fast = rotated_iou(a, b)
    assert np.allclose(fast, rotated_iou_reference(a, b), atol=1e-9)
    assert np.allclose(fast, shapely_iou(a, b), atol=1e-7)


def shapely_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(Na, Nb) IoU by shapely, the intersection by inclusion-exclusion over the union: shapely 2.2.0's
    ``intersection`` returns an empty polygon for a box nested in another along a shared edge line
    (test_a_nested_box_is_its_area_ratio), its ``union`` is right there."""
    pa = [Polygon(c) for c in box_corners(a)]
    pb = [Polygon(c) for c in box_corners(b)]
    return np.array([[(p.area + q.area - p.union(q).area) / p.union(q).area for q in pb] for p in pa])


def test_a_nested_box_is_its_area_ratio():
    # the case where shapely 2.2.0's intersection is empty: a inside b, same centre and yaw, same width
    a = np.array([[0.0, 2.125, 1.3896724254864976, 1.0, 0.5]])
    b = np.array([[0.0, 2.125, 1.875, 1.0, 0.5]])
    want = 1.3896724254864976 / 1.875
    assert rotated_iou(a, b)[0, 0] == pytest.approx(want, abs=1e-12)
    assert rotated_iou_reference(a, b)[0, 0] == pytest.approx(want, abs=1e-12)
    assert shapely_iou(a, b)[0, 0] == pytest.approx(want, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(box, min_size=0, max_size=12), st.lists(box, min_size=0, max_size=12), st.integers(0, 3))
def test_sweep_candidate_pairs_find_every_overlapping_pair(a, b, n_groups):
    a, b = np.array(a).reshape(-1, 5), np.array(b).reshape(-1, 5)
    rng = np.random.default_rng(len(a) * 31 + len(b))
    ga = rng.integers(0, n_groups + 1, len(a))
    gb = rng.integers(0, n_groups + 1, len(b))
    ii, jj = candidate_pairs(a, b, ga, gb)
    iou = rotated_iou_reference(a, b) if len(a) and len(b) else np.zeros((len(a), len(b)))
    want = {(i, j) for i, j in zip(*np.nonzero(iou > 0)) if ga[i] == gb[j]}
    assert want <= set(zip(ii.tolist(), jj.tolist()))
    assert all(ga[i] == gb[j] for i, j in zip(ii, jj))


def test_iou_of_identical_flipped_touching_and_nested_boxes():
    a = np.array([[0, 0, 4, 2, 0.3]])
    cases = [([0, 0, 4, 2, 0.3], 1.0), ([0, 0, 4, 2, 0.3 + np.pi], 1.0), ([0, 0, 2, 1, 0.3], 0.25)]
    for other, want in cases:
        assert rotated_iou(a, np.array([other]))[0, 0] == pytest.approx(want, abs=1e-9)
    axis = np.array([[0, 0, 4, 2, 0.0]])
    assert rotated_iou(axis, np.array([[4, 0, 4, 2, 0.0]]))[0, 0] == pytest.approx(0.0, abs=1e-9)  # edge contact
    assert rotated_iou(axis, np.array([[0, 2, 4, 2, 0.0]]))[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert rotated_iou(axis, np.array([[1, 0, 4, 2, 0.0]]))[0, 0] == pytest.approx(0.6, abs=1e-9)


def test_regression_nearly_collinear_edges_count_once():
    # hypothesis found it: yaw 1e-9 puts the two right edges 1e-9 m apart; one pass called them shared,
    # the other did not, and the shared piece was counted twice (IoU 0.263 for 0.2)
    a = np.array([[0.0, 0.0, 1.0, 2.0, 1e-9]])
    b = np.array([[0.0, 1.0, 1.0, 1.0, 1e-9]])
    assert rotated_iou(a, b)[0, 0] == pytest.approx(0.2, abs=1e-9)
    assert rotated_iou(b, a)[0, 0] == pytest.approx(0.2, abs=1e-9)
    for yaw in (0.0, 1e-12, 1e-10, 1e-9, 3e-9, 1e-8, 1e-6):
        a[0, 4] = b[0, 4] = yaw
        assert rotated_iou(a, b)[0, 0] == pytest.approx(rotated_iou_reference(a, b)[0, 0], abs=1e-7), yaw
