import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env import make_config
from hydracollab_env.sensing.bev import Grid, confidence, rasterise, rasterise_reference, warp


def test_grids_snap_to_one_lattice_so_warping_is_lossless():
    bev = make_config("v2xr").bev
    a = Grid.around(np.array([103.37, 4.1]), bev)
    b = Grid.around(np.array([131.02, -3.3]), bev)
    maps = np.random.default_rng(0).random((2, a.height, a.width))
    there = warp(maps, a, b)
    back = warp(there, b, a)
    ov = b.overlap(a)
    assert ov is not None
    inside = np.zeros(maps.shape[1:], dtype=bool)
    inside[ov[2], ov[3]] = True
    assert np.array_equal(back[:, inside], maps[:, inside])  # exact copy where both grids exist
    assert np.all(back[:, ~inside] == 0)
    xa, _ = a.cell_centres()
    xb, _ = b.cell_centres()
    assert np.allclose(np.mod(xa[:1] - xb[:1], bev.cell_m), 0) or np.allclose(
        np.mod(xa[:1] - xb[:1], bev.cell_m), bev.cell_m
    )


det = st.tuples(
    st.floats(-45, 45), st.floats(-10, 10), st.floats(1, 10), st.floats(0.5, 3), st.floats(-3, 3), st.floats(0.01, 0.97)
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(det, st.tuples(*[st.floats(0.1, 1e3)] * 3)), min_size=0, max_size=12))
def test_vectorised_rasterise_agrees_with_plain_loop(views):
    grid = Grid.around(np.array([0.3, 0.1]), make_config("v2xr").bev)
    d = np.array([v[0] for v in views]).reshape(-1, 6)
    weight = np.array([v[1] for v in views]).reshape(-1, 3)
    got, want = rasterise(d, grid, weight), rasterise_reference(d, grid, weight)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(want).max(initial=0)))


def test_two_weak_views_accumulate_to_a_confident_cell():
    grid = Grid.around(np.array([0.0, 0.0]), make_config("v2xr").bev)
    one = rasterise(np.array([[10.4, 0.4, 5, 2, 0, 0.2]]), grid, np.ones((1, 3)))
    both = one + rasterise(np.array([[10.4, 0.4, 5, 2, 0, 0.2]]), grid, np.ones((1, 3)))
    assert np.isclose(confidence(one[0]).max(), 0.2)
    assert np.isclose(confidence(both[0]).max(), 1 - 0.8**2)  # noisy-OR of the two scores
