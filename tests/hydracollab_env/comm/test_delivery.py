import numpy as np
import pytest
from conftest import live_frame
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.geometry import comm_geometry, peer_slots
from hydracollab_env.reward.scoring import in_roi
from hydracollab_env.sensing.bev import warp
from hydracollab_env.sensing.perception import perceive


@pytest.fixture(scope="module")
def scene_perception():
    cfg = hc.make_config("v2xr", agents={"per_agent_suites": {"cav_2": ["lidar"]}})
    perc = perceive(live_frame(cfg, 1_000_002, 4), cfg)
    return cfg, perc, comm_geometry(perc, cfg)


def deliver(perc, geo, i, request, regions, cfg):
    """Both stages' messages to receiver i when it alone requests (request (P, T), regions (P, H, W))."""
    return exchange(make_round(perc, geo, cfg, receivers=[i]), request[None], regions[None]).deliveries[0]


def in_peer_grid(perc, i, j):
    gi, gj = perc.grids[i], perc.grids[j]
    out = np.zeros((gi.height, gi.width), dtype=bool)
    ov = gi.overlap(gj)
    out[ov[0], ov[1]] = True
    return out


def _action(cfg, n_p, request=None, regions=0):
    n_t = len(cfg.feature_types)
    req = np.zeros((n_p, n_t), dtype=bool) if request is None else request
    reg = np.full((n_p, cfg.bev.height, cfg.bev.width), regions, dtype=np.int64)
    return req, reg


def test_one_type_from_one_peer_costs_exactly_cells_times_channels_times_four(scene_perception):
    cfg, perc, geo = scene_perception
    n_p = 4
    for t_idx, t in enumerate(cfg.feature_types):
        req, reg = _action(cfg, n_p)
        req[0, t_idx] = True
        rng = np.random.default_rng(t_idx)
        reg[0] = np.where(rng.random(reg[0].shape) < 0.3, 2, 0)
        d = deliver(perc, geo, 1, req, reg, cfg)
        k = int(((reg[0] == 2) & in_peer_grid(perc, 1, peer_slots(5)[1][0])).sum())
        assert 0 < k < reg[0].size
        assert d.bytes_inter == k * cfg.comm.feature_channels[t] * 4
        assert d.bytes_late == 0 and d.bytes == d.bytes_inter == d.bytes_requested


def test_cells_outside_the_peer_grid_and_types_it_lacks_cost_nothing(scene_perception):
    cfg, perc, geo = scene_perception
    i, slots = 0, peer_slots(5)[0]
    p_lidar_only = slots.index(2)  # cav_2 carries lidar only
    req, reg = _action(cfg, 4, regions=2)
    req[p_lidar_only, cfg.feature_types.index("radar")] = True
    req[p_lidar_only, cfg.feature_types.index("lidar+radar")] = True
    d = deliver(perc, geo, i, req, reg, cfg)
    assert d.bytes == 0 and not d.inter.any()
    req[p_lidar_only, cfg.feature_types.index("lidar")] = True
    d = deliver(perc, geo, i, req, reg, cfg)
    inside = in_peer_grid(perc, i, 2)
    assert d.bytes_inter == inside.sum() * 64 * 4 < reg[0].size * 64 * 4
    far = hc.make_config("v2xr", agents={"per_agent_suites": {"cav_2": ["lidar"]}}, comm={"range_m": 1e-3})
    dead = deliver(perc, comm_geometry(perc, far), i, req, reg, far)
    assert dead.bytes == 0 and dead.bytes_premap == 0


def test_late_bytes_count_the_peers_boxes_in_late_cells(scene_perception):
    cfg, perc, geo = scene_perception
    req, reg = _action(cfg, 4, regions=1)
    d = deliver(perc, geo, 0, req, reg, cfg)
    n = sum(len(b) for b in d.late)
    assert n > 0 and d.bytes_late == n * cfg.comm.box_dim * 4 and d.bytes_inter == 0
    for b in d.late:
        assert len(in_roi(b, perc, 0)) == len(b)


def test_late_boxes_agree_with_a_plain_loop_over_random_regions(scene_perception):
    cfg, perc, geo = scene_perception
    rng = np.random.default_rng(11)
    for i, row in enumerate(geo.slots):
        req, reg = _action(cfg, 4)
        reg = rng.integers(0, 3, reg.shape)
        d = deliver(perc, geo, i, req, reg, cfg)
        g = perc.grids[i]
        for p, j in enumerate(row):
            want = []
            for b in perc.local_boxes[j]:
                r, c = int(np.floor(b[1] / g.cell)) - g.iy0, int(np.floor(b[0] / g.cell)) - g.ix0
                if geo.live[i, p] and 0 <= r < g.height and 0 <= c < g.width and reg[p, r, c] == 1:
                    want.append(b)
            assert np.array_equal(d.late[p], np.array(want).reshape(-1, 6))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 256.0, 1e4, 1e5, 1e6]), st.integers(0, 4))
def test_bytes_never_exceed_the_budget_whatever_the_action(scene_perception, seed, budget, receiver):
    _, perc, geo = scene_perception
    cfg = hc.make_config("v2xr", agents={"per_agent_suites": {"cav_2": ["lidar"]}}, comm={"budget_bytes": budget})
    rng = np.random.default_rng(seed)
    req = rng.random((4, 3)) < 0.6
    reg = rng.integers(0, 3, (4, cfg.bev.height, cfg.bev.width))
    d = deliver(perc, geo, receiver, req, reg, cfg)
    assert d.bytes <= budget
    assert d.bytes <= d.bytes_requested
    assert d.bytes_late % (cfg.comm.box_dim * 4) == 0
    assert d.bytes_inter % 4 == 0


def test_budget_trims_lowest_sender_confidence_first(scene_perception):
    cfg0, perc, geo = scene_perception
    req, reg = _action(cfg0, 4, regions=2)
    req[:, 0] = True
    full = deliver(perc, geo, 0, req, reg, cfg0)
    budget = full.bytes_requested / 10
    cfg = hc.make_config("v2xr", agents={"per_agent_suites": {"cav_2": ["lidar"]}}, comm={"budget_bytes": budget})
    cut = deliver(perc, geo, 0, req, reg, cfg)
    assert cut.bytes <= budget and cut.bytes > budget - 64 * 4
    assert cut.bytes_requested == full.bytes_requested
    conf = geo.peer_conf[0, :, 0]
    kept = conf[cut.inter[:, 0]]
    dropped = conf[full.inter[:, 0] & ~cut.inter[:, 0]]
    assert kept.min() >= dropped.max()


def test_shifted_peer_maps_equal_the_plain_warp_of_each_peer_map(scene_perception):
    cfg, perc, geo = scene_perception
    for i, row in enumerate(geo.slots):
        for p, j in enumerate(row):
            want = warp(perc.type_confidence[j], perc.grids[j], perc.grids[i]) if geo.live[i, p] else 0.0
            assert np.array_equal(geo.peer_conf[i, p], np.broadcast_to(want, geo.peer_conf[i, p].shape))


def test_a_stage_cut_keeps_what_it_does_not_drop_and_counts_the_lost_bytes(scene_perception):
    """cut_cells / cut_boxes: the one place an item table becomes deliveries again."""
    from hydracollab_env.comm.delivery import cut_boxes, cut_cells, delivered_boxes, delivered_cells
    from hydracollab_env.comm.geometry import box_bytes, feature_bytes

    cfg, perc, geo = scene_perception
    n_a, n_t = len(perc.grids), len(cfg.feature_types)
    req = np.ones((n_a, n_a - 1, n_t), dtype=bool)
    reg = np.full((n_a, n_a - 1, cfg.bev.height, cfg.bev.width), 2)
    reg[..., : cfg.bev.width // 2] = 1  # half the cells late
    x = exchange(make_round(perc, geo, cfg), req, reg)
    d_l, d_b = feature_bytes(cfg), box_bytes(cfg)
    for items, cut, width in (
        (delivered_cells(x.deliveries, perc, geo, list(range(n_a)), cfg), cut_cells, None),
        (delivered_boxes(x.deliveries, geo, list(range(n_a)), cfg), cut_boxes, d_b),
    ):
        n = len(items)
        assert n > 0
        same = cut(x.deliveries, items, np.zeros(n, dtype=bool), d_l if width is None else width)
        assert all(a is b for a, b in zip(same, x.deliveries))  # nothing dropped: untouched
        rng = np.random.default_rng(0)
        drop = rng.random(n) < 0.5
        lost = drop & (rng.random(n) < 0.5)
        got = cut(x.deliveries, items, drop, d_l if width is None else width, lost)
        cost = d_l[items.t] if width is None else np.full(n, width)
        assert np.array_equal(items.cost, cost)
        for k, (before, after) in enumerate(zip(x.deliveries, got)):
            mine = items.k == k
            stage = (lambda d: d.bytes_inter) if width is None else (lambda d: d.bytes_late)
            assert stage(after) == pytest.approx(stage(before) - cost[mine & drop].sum())
            assert after.bytes_lost == pytest.approx(before.bytes_lost + cost[mine & lost].sum())


@pytest.mark.parametrize("range_m", [1e6, 40.0])
def test_the_dense_peer_maps_kernel_equals_one_slice_copy_per_live_slot(scene_perception, range_m):
    """Every cell written once: the slot agent's map where the grids overlap, zero elsewhere and for
    slots out of range; into a reused buffer too (stale values overwritten)."""
    import dataclasses

    cfg, perc, _ = scene_perception
    cfg = dataclasses.replace(cfg, comm=dataclasses.replace(cfg.comm, range_m=range_m))
    geo = comm_geometry(perc, cfg, maps=False)
    want = geo.dense_peer_maps_reference()
    assert np.array_equal(geo.dense_peer_maps(), want)
    stale = np.full(want.shape, 7.0, dtype=np.float32)
    assert geo.dense_peer_maps(stale) is stale and np.array_equal(stale, want)
    assert want.any() and (range_m > 1e5 or not geo.live.all())


def test_factorised_nonzero_lists_each_requested_type_of_every_delivered_cell_in_c_order():
    from hydracollab_env.comm.delivery import factorised_nonzero

    cells = np.zeros((2, 2, 3), dtype=bool)
    cells[0, 0, 1] = cells[0, 1, 2] = cells[1, 1, 0] = True
    types = np.array([[True, False, True], [False, True, False]])
    u, t, r, c = factorised_nonzero(cells, types)
    assert list(zip(u, t, r, c)) == [(0, 0, 0, 1), (0, 0, 1, 2), (0, 2, 0, 1), (0, 2, 1, 2), (1, 1, 1, 0)]


@settings(max_examples=200, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 5), st.integers(1, 4), st.integers(1, 4), st.integers(1, 4)),
    seed=st.integers(0, 2**31 - 1),
    density=st.floats(0.0, 1.0),
)
def test_factorised_nonzero_is_numpys_nonzero_of_the_dense_mask(shape, seed, density):
    from hydracollab_env.comm.delivery import factorised_nonzero

    n_u, n_t, h, w = shape
    rng = np.random.default_rng(seed)
    cells, types = rng.random((n_u, h, w)) < density, rng.random((n_u, n_t)) < density
    got = factorised_nonzero(cells, types)
    want = np.nonzero(cells[:, None] & types[..., None, None])
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
