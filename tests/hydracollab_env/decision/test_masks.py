"""The batched adaptive masks equal their plain per-agent loop."""

import numpy as np

import hydracollab_env as hc
from hydracollab_env.decision.masks import adaptive_regions, adaptive_regions_reference


def test_batched_adaptive_regions_equal_the_plain_loop_for_every_agent(small_overrides):
    over = {**small_overrides, "agents": {"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}}
    venv = hc.vector_env("v2xr", num_envs=2, **over)
    obs, _ = venv.reset(seed=0, options={"episode": [0, 2]})
    rng = np.random.default_rng(1)
    for threshold, smooth in ((0.3, True), (0.1, False), (0.6, True)):
        request = rng.random(obs["peer_mask"].shape + (venv.n_types,)) < 0.4  # (B, A, P, T)
        batch = adaptive_regions(obs, request, threshold, smooth)
        assert batch.shape == obs["peers"].shape[:3] + venv.grid_shape
        for b in range(2):
            for a in range(venv.n_agents):
                one = {k: v[b, a] for k, v in obs.items()}
                want = adaptive_regions_reference(one, request[b, a], threshold, smooth)
                assert np.array_equal(batch[b, a], want)
                assert np.array_equal(adaptive_regions(one, request[b, a], threshold, smooth), want)
        assert (batch == 2).any() and (batch == 1).any()  # both codes occur: the comparison is not vacuous


def test_one_type_a_slot_takes_the_fast_path_and_equals_the_plain_loop(small_overrides):
    """A gate's options ask at most one type a slot: adaptive_regions then reads that type's maps
    directly (no max over types), and still equals the loop, for types the ego lacks too."""
    over = {**small_overrides, "agents": {"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}}
    venv = hc.vector_env("v2xr", num_envs=2, **over)
    obs, _ = venv.reset(seed=0, options={"episode": [1, 2]})
    rng = np.random.default_rng(2)
    choice = rng.integers(0, venv.n_types + 1, obs["peer_mask"].shape)  # T: nothing
    request = choice[..., None] == np.arange(venv.n_types)  # (B, A, P, T) one-hot or empty
    assert (request.sum(-1) <= 1).all() and (request.sum(-1) == 0).any()
    batch = adaptive_regions(obs, request, 0.3)
    for b in range(2):
        for a in range(venv.n_agents):
            one = {k: v[b, a] for k, v in obs.items()}
            assert np.array_equal(batch[b, a], adaptive_regions_reference(one, request[b, a], 0.3))
    assert (batch == 2).any() and (batch == 1).any()


def test_compiled_gaussian_smoothing_equals_its_numpy_twin_bit_for_bit():
    from hydracollab_env.decision.masks import gaussian_smooth, gaussian_smooth_reference

    rng = np.random.default_rng(0)
    for shape in [(32, 128), (3, 4, 32, 128), (7, 5, 9), (2, 1, 3)]:
        x = rng.random(shape).astype(np.float32)
        for a in (x, x > 0.5):
            got = gaussian_smooth(a)
            assert got.dtype == np.float64 and np.array_equal(got, gaussian_smooth_reference(a)), shape


def test_compiled_smoothing_of_mostly_empty_maps_skips_no_nonzero_sum():
    """The kernel skips the sums of rows whose inputs are zero: single cells, a row at each border,
    a full row and an empty map all smooth exactly as the numpy twin does."""
    from hydracollab_env.decision.masks import gaussian_smooth, gaussian_smooth_reference

    maps = np.zeros((6, 12, 10))
    maps[0, 5, 4] = 1.0  # one confident cell
    maps[1, 0, :] = 0.7  # the first row
    maps[2, 11, 9] = 0.3  # the last corner
    maps[3, 2, 0], maps[3, 9, 9] = 1.0, 0.5  # two far rows
    maps[4, 6] = np.linspace(0, 1, 10)  # a full row, a zero at its start
    for m in range(6):
        got = gaussian_smooth(maps[m])
        assert np.array_equal(got, gaussian_smooth_reference(maps[m])), m
    assert (gaussian_smooth(maps[0])[3:8, 2:7] > 0).all() and gaussian_smooth(maps[0])[0].sum() == 0
    assert not gaussian_smooth(maps[5]).any()


# --- what the boundary smoothing keeps (issue 22: a majority vote over the mask deleted small regions)

import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from hydracollab_env.decision.masks import (  # noqa: E402
    INTERMEDIATE,
    LATE,
    NOTHING,
    adaptive_masks,
    gaussian_smooth,
    regions_from_masks,
    smooth_regions,
    smooth_regions_reference,
)

LAM = 0.3


def _regions(ego, peer, smooth=True):
    return regions_from_masks(*adaptive_masks(ego, peer, LAM, smooth))


@pytest.mark.parametrize("size", [(2, 2), (3, 3), (1, 3), (2, 3)])
def test_a_small_mutual_region_stays_intermediate_cell_for_cell(size):
    ego, peer = np.zeros((16, 24)), np.zeros((16, 24))
    h, w = size
    ego[5 : 5 + h, 8 : 8 + w] = peer[5 : 5 + h, 8 : 8 + w] = 0.9
    reg = _regions(ego, peer)
    assert (reg[5 : 5 + h, 8 : 8 + w] == INTERMEDIATE).all()
    assert (reg == INTERMEDIATE).sum() == h * w  # a convex region gains nothing either
    assert not (reg == LATE).any()


def test_a_peer_only_box_centre_stays_late():
    ego, peer = np.zeros((16, 24)), np.zeros((16, 24))
    peer[7:10, 3:6] = 0.8  # a peer's 3x3 splat the ego does not see
    ego[7:10, 14:17] = peer[7:10, 14:17] = 0.8  # and one both see, elsewhere
    reg = _regions(ego, peer)
    assert reg[8, 4] == LATE and (reg[7:10, 3:6] == LATE).all()
    assert (reg[7:10, 14:17] == INTERMEDIATE).all()


def test_a_single_confident_cell_is_sent():
    ego, peer = np.zeros((8, 8)), np.zeros((8, 8))
    peer[3, 4] = 0.31
    assert _regions(ego, peer)[3, 4] == LATE and (_regions(ego, peer) != NOTHING).sum() == 1
    ego[3, 4] = 0.5
    assert _regions(ego, peer)[3, 4] == INTERMEDIATE


def test_smoothing_fills_a_notch_and_a_one_cell_gap_of_a_region():
    inter = np.zeros((12, 12), dtype=bool)
    inter[2:9, 2:9] = True
    inter[5, 2:6] = False  # a notch cut into the region's side
    late = np.zeros_like(inter)
    s_inter, s_late = smooth_regions(inter, late)
    assert s_inter[5, 3:6].all() and not s_late.any()  # the boundary is smoothed
    assert (s_inter | ~inter).all()  # and nothing was taken away


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.05, 0.9), density=st.floats(0.02, 0.6))
def test_every_cell_the_unsmoothed_equations_mark_keeps_its_code(seed, lam, density):
    rng = np.random.default_rng(seed)
    ego = rng.random((12, 20)) * (rng.random((12, 20)) < density + 0.2)
    peer = rng.random((12, 20)) * (rng.random((12, 20)) < density + 0.2)
    raw = regions_from_masks(*adaptive_masks(ego, peer, lam, smooth=False))
    smoothed = regions_from_masks(*adaptive_masks(ego, peer, lam, smooth=True))
    assert np.array_equal(smoothed[raw != NOTHING], raw[raw != NOTHING])
    inter, late = adaptive_masks(ego, peer, lam, smooth=True)
    assert not (inter & late).any()
    raw_masks = adaptive_masks(ego, peer, lam, smooth=False)
    want = smooth_regions_reference(*raw_masks)
    # the loop twin agrees, but where a filled cell's two shares tie exactly: the compiled row and column
    # passes and the loop sum in other orders, so the rounding decides "intermediate on a tie" there
    # (found by Hypothesis: seed 10692798, lambda 0.375, density 0.375)
    s_inter, s_late = gaussian_smooth(raw_masks[0]), gaussian_smooth(raw_masks[1])
    differ = (inter != want[0]) | (late != want[1])
    assert (np.abs(s_inter - s_late)[differ] < 1e-9).all()


def test_smooth_regions_equals_its_plain_loop_on_batched_masks():
    rng = np.random.default_rng(5)
    inter = rng.random((3, 2, 10, 14)) < 0.3
    late = (rng.random(inter.shape) < 0.3) & ~inter
    got_i, got_l = smooth_regions(inter, late)
    for idx in np.ndindex(inter.shape[:2]):
        want_i, want_l = smooth_regions_reference(inter[idx], late[idx])
        assert np.array_equal(got_i[idx], want_i) and np.array_equal(got_l[idx], want_l)
    assert (got_i & ~inter).any()  # the smoothing added cells: the comparison is not vacuous


def test_the_compiled_region_smoothing_equals_its_numpy_twin_bit_for_bit():
    """smooth_regions (one kernel for both masks) against smooth_regions_by_filters (two Gaussian
    filters, then the fill) on masks from empty to dense, batched and single."""
    from hydracollab_env.decision.masks import smooth_regions_by_filters

    rng = np.random.default_rng(7)
    for shape, density in [((3, 4, 32, 128), 0.02), ((7, 9), 0.3), ((2, 12, 10), 0.0), ((5, 16, 16), 0.6)]:
        inter = rng.random(shape) < density
        late = (rng.random(shape) < density) & ~inter
        got, want = smooth_regions(inter, late), smooth_regions_by_filters(inter, late)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), shape
        assert got[0].shape == shape and (got[0] >= inter).all() and (got[1] >= late).all()
    inter = rng.random((2, 32, 128)) < 0.3
    late = (rng.random(inter.shape) < 0.3) & ~inter
    got = smooth_regions(inter, late)
    assert (got[0] & ~inter).any() and (got[1] & ~late).any()  # the fill added cells: not vacuous
