"""The exchange's own kernels (comm/exchange.py) against their plain loops."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hydracollab_env.comm.exchange import _kept_items, kept_items_reference


def test_a_row_keeps_its_receivers_items_from_other_slots_within_its_prefix():
    # receiver 0 asked items 0 (slot 0, rank 5), 1 (slot 1, rank 2), 2 (slot 1, rank 9); receiver 1 item 3
    by_rec, bounds = np.array([0, 1, 2, 3]), np.array([0, 3, 4])
    item_slot, item_rank = np.array([0, 1, 1, 0]), np.array([5, 2, 9, 1])
    rows, items, asked = _kept_items(by_rec, bounds, item_slot, item_rank, np.array([0, 0, 1]), np.array([1, 0, 0]),
                                     np.array([6, 3, 4]))  # fmt: skip
    # row 0 replaces slot 1: item 0 (rank 5 <= 6); row 1 replaces slot 0: item 1 (rank 2 <= 3), not 2 (9)
    assert rows.tolist() == [0, 1] and items.tolist() == [0, 1] and asked.tolist() == [1, 2, 0]


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_kept_items_kernel_matches_its_plain_loop(data):
    n_items, n_agents = data.draw(st.integers(0, 40)), data.draw(st.integers(1, 6))
    receiver_of = np.array(data.draw(st.lists(st.integers(0, n_agents - 1), min_size=n_items, max_size=n_items)))
    item_slot = np.array(data.draw(st.lists(st.integers(0, 3), min_size=n_items, max_size=n_items)), dtype=np.int64)
    item_rank = np.array(data.draw(st.permutations(range(n_items))), dtype=np.int64)
    by_rec = np.argsort(receiver_of, kind="stable").astype(np.int64)
    bounds = np.searchsorted(receiver_of[by_rec], np.arange(n_agents + 1)).astype(np.int64)
    n_rows = data.draw(st.integers(0, 12))
    receiver = np.array(data.draw(st.lists(st.integers(0, n_agents - 1), min_size=n_rows, max_size=n_rows)), np.int64)
    slot = np.array(data.draw(st.lists(st.integers(0, 3), min_size=n_rows, max_size=n_rows)), dtype=np.int64)
    last = np.array(data.draw(st.lists(st.integers(-1, n_items), min_size=n_rows, max_size=n_rows)), dtype=np.int64)
    got = _kept_items(by_rec, bounds, item_slot, item_rank, receiver, slot, last)
    want = kept_items_reference(by_rec, bounds, item_slot, item_rank, receiver, slot, last)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
