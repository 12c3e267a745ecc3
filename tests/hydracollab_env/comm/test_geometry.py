"""The comm geometry's peer slots: every other agent by default, the K nearest in range with
``comm.max_peers``; an empty slot is never live and carries nothing."""

import dataclasses

import numpy as np
import pytest
from conftest import live_frame
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env.comm.geometry import comm_geometry, nearest_slots, nearest_slots_reference, peer_slots
from hydracollab_env.decision import layout
from hydracollab_env.sensing.perception import perceive


def line(xs) -> np.ndarray:
    """Poses (A, 3) on the x axis."""
    return np.array([[x, 0.0, 0.0] for x in xs])


def test_slots_follow_distance_nearest_first_and_range_cuts():
    pose = line([0.0, 10.0, 30.0, 20.0, 200.0])
    assert nearest_slots(pose, 150.0, 2)[0].tolist() == [1, 3]
    # agent 4 is 200 m away: out of range, its slot stays empty (holds the receiver, 0)
    assert nearest_slots(pose, 150.0, 4)[0].tolist() == [1, 3, 2, 0]
    # K above A - 1 pads with empty slots
    assert nearest_slots(pose, 1000.0, 6)[4].tolist() == [2, 3, 1, 0, 4, 4]


def test_equal_distances_keep_the_lower_index_first():
    pose = line([0.0, -10.0, 10.0, 5.0])
    assert nearest_slots(pose, 100.0, 3)[0].tolist() == [3, 1, 2]


@settings(max_examples=200, deadline=None)
@given(
    st.integers(2, 12).flatmap(
        lambda n: st.tuples(
            st.lists(st.tuples(st.integers(-20, 20), st.integers(-20, 20)), min_size=n, max_size=n),
            st.integers(1, 14),
            st.sampled_from([1.0, 5.0, 12.0, 100.0]),
        )
    )
)
def test_nearest_slots_equal_their_loop_reference(case):
    # integer poses: many ties, which both must break by index
    xy, k, range_m = case
    pose = np.array([[x * 2.5, y * 2.5, 0.0] for x, y in xy])
    slots = nearest_slots(pose, range_m, k)
    assert np.array_equal(slots, nearest_slots_reference(pose, range_m, k))
    d = np.hypot(*(pose[slots, :2] - pose[:, None, :2]).transpose(2, 0, 1))
    filled = slots != np.arange(len(pose))[:, None]
    assert np.all(d[filled] <= range_m)
    # filled slots come first, in non-decreasing distance, each agent at most once
    for i in range(len(pose)):
        n = filled[i].sum()
        assert filled[i, :n].all() and np.all(np.diff(d[i, :n]) >= 0)
        assert len(set(slots[i, :n].tolist())) == n


@pytest.fixture(scope="module")
def crowd():
    cfg = hc.make_config("v2xr", agents={"n_cav": 12}, comm={"max_peers": 6, "range_m": 60.0})
    perc = perceive(live_frame(cfg, 1_000_004, 3), cfg)
    return cfg, perc


def test_the_geometry_fills_k_slots_live_exactly_where_filled(crowd):
    cfg, perc = crowd
    geo = comm_geometry(perc, cfg)
    rows = layout.slot_rows(geo)
    assert rows.shape == (13, 7)
    filled = layout.filled_slots(geo)
    assert np.array_equal(geo.live, filled)
    assert 0 < filled.sum() < filled.size  # the 60 m range leaves some slots empty in this crowd
    # an empty slot has no window and zero maps; a filled one the slot agent's maps where the grids overlap
    assert np.all(geo.peer_conf[~filled] == 0) and not geo.inside[~filled].any()
    assert np.array_equal(geo.peer_conf, geo.dense_peer_maps_reference())


def test_a_peer_leaving_range_empties_its_slot_and_the_next_nearest_moves_up(crowd):
    cfg, perc = crowd
    geo = comm_geometry(perc, cfg)
    i = 0
    first = geo.slots[i][0]
    assert first != i
    pose = perc.frame.agent_pose.copy()
    pose[first, :2] = pose[i, :2] + [500.0, 500.0]  # far out of range
    moved = dataclasses.replace(perc, frame=dataclasses.replace(perc.frame, agent_pose=pose))
    after = comm_geometry(moved, cfg)
    assert first not in after.slots[i]
    others = [j for j in geo.slots[i] if j not in (i, first)]
    assert after.slots[i][: len(others)] == others  # the rest keep their order, one slot up
    if len(others) < 6:
        assert after.slots[i][len(others)] == i and not after.live[i, len(others)]


def test_observations_of_an_empty_slot_are_zero(crowd, small_overrides):
    over = {**small_overrides, "agents": {"n_cav": 12}, "comm": {"max_peers": 6, "range_m": 60.0}}
    env = hc.vector_env("v2xr", num_envs=1, **over)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    empty = obs["peer_mask"][0] == 0
    assert empty.any()
    _, peers_av = layout.split_available(obs["available"][0], 6, 3)
    assert not peers_av[empty].any() and np.all(obs["peers"][0][empty] == 0)
    assert np.all(obs["peer_identity"][0][empty] == 0)
    ident = obs["peer_identity"][0][~empty]
    assert np.all(ident[:, 0] > 0) and np.all(ident[:, 1] <= 1) and np.all(ident[:, 2:].sum(axis=1) == 1)


def test_without_max_peers_the_slots_are_every_other_agent_in_order(crowd):
    cfg, perc = crowd
    cfg = hc.make_config("v2xr", agents={"n_cav": 12}, comm={"range_m": 60.0})
    geo = comm_geometry(perc, cfg)
    assert geo.slots == peer_slots(13)
