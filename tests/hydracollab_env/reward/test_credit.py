"""Option credit on a shared channel: each option goes through the channel's cut (reward/credit.py)."""

import numpy as np
import pytest
from conftest import SMALL

import hydracollab_env as hc
from hydracollab_env.comm.exchange import Rows, exchange, make_round


def counterfactual(rnd, req, reg, rows_req, rows_reg, rec, beside=True):
    """The rows' (final detections, deliveries) through the frame's exchange under (req, reg)."""
    out = exchange(rnd, req, reg, Rows(np.asarray(rec, dtype=np.int64), rows_req, rows_reg, beside)).rows
    return out.fused, out.deliveries


def frame_round(rate_mbps: float, seed: int = 0):
    env = hc.parallel_env("v2xr", channel={"mode": "shared", "rate_mbps": rate_mbps}, **SMALL)
    env.reset(seed=seed, options={"episode": 1})
    state = env.unwrapped.frame_state
    cfg = env.unwrapped.config
    return make_round(state.perception, state.geometry, cfg, scene_size=len(state.perception.grids)), state


def random_action(rnd, rng):
    n_a, (n_p, n_t) = len(rnd.perc.grids), (len(rnd.geo.slots[0]), len(rnd.config.feature_types))
    h, w = rnd.config.bev.height, rnd.config.bev.width
    return rng.random((n_a, n_p, n_t)) < 0.7, rng.integers(0, 3, (n_a, n_p, h, w))


@pytest.mark.parametrize(
    "rate_mbps, scheduler, multicast",
    [(0.5, "confidence", True), (1.0, "confidence", True), (1.0, "fair", True), (1.0, "confidence", False)],
)
def test_an_options_stage_one_is_cut_exactly_as_a_full_exchange_with_that_request_cuts_it(
    rate_mbps, scheduler, multicast
):
    rnd, _ = frame_round(rate_mbps)
    channel = {"mode": "shared", "rate_mbps": rate_mbps, "scheduler": scheduler, "multicast": multicast}
    rnd = make_round(rnd.perc, rnd.geo, hc.make_config("v2xr", channel=channel, **SMALL), scene_size=rnd.scene_size)
    rng = np.random.default_rng(3)
    req, reg = random_action(rnd, rng)
    x = exchange(rnd, req, reg)
    assert x.channel_load[0] > 0.99  # the channel binds
    n_a = len(rnd.perc.grids)
    rows_req, rows_reg, rec = [], [], []
    for i in range(n_a):  # each receiver with another request: some slots cleared, some asked more
        r2, g2 = random_action(rnd, rng)
        rows_req.append(r2[i]), rows_reg.append(g2[i]), rec.append(i)
    rows_req, rows_reg = np.stack(rows_req), np.stack(rows_reg)
    _, cut = counterfactual(rnd, req, reg, rows_req, rows_reg, rec)
    _, uncut = counterfactual(rnd, req, reg, rows_req, rows_reg, rec, beside=False)
    optimistic = 0
    for n, i in enumerate(rec):
        r_full, g_full = req.copy(), reg.copy()
        r_full[i], g_full[i] = rows_req[n], rows_reg[n]
        full = exchange(rnd, r_full, g_full).deliveries[i]
        assert np.array_equal(cut[n].inter, full.inter), i
        assert cut[n].bytes_inter == pytest.approx(full.bytes_inter)
        assert cut[n].bytes_inter <= uncut[n].bytes_inter + 1e-9
        optimistic += uncut[n].bytes_inter > full.bytes_inter + 1e-9
    assert optimistic > 0  # without the cut the counterfactuals would have been optimistic


def test_where_the_channel_does_not_bind_the_cut_changes_no_option():
    rnd, _ = frame_round(1000.0)
    rng = np.random.default_rng(5)
    req, reg = random_action(rnd, rng)
    r2, g2 = random_action(rnd, rng)
    rec = list(range(len(rnd.perc.grids)))
    fused_cut, cut = counterfactual(rnd, req, reg, r2, g2, rec)
    fused, uncut = counterfactual(rnd, req, reg, r2, g2, rec, beside=False)
    for a, b, fa, fb in zip(cut, uncut, fused_cut, fused):
        assert np.array_equal(a.inter, b.inter) and a.bytes == b.bytes and np.array_equal(fa, fb)


def table(k, key, sender, receiver, conf, cost):
    """A hand-made stage-1 item table of the fields the channel's cut reads."""
    from hydracollab_env.comm.delivery import ItemTable

    n, none = len(key), np.full(len(key), -1, dtype=np.int64)
    k = np.zeros(n, dtype=np.int64) if k is None else np.asarray(k)
    receiver = none if receiver is None else np.asarray(receiver)
    return ItemTable(1, k, none, receiver, np.asarray(sender), none, none, none, none, none, none,
                     np.zeros((n, 0)), np.asarray(key), np.asarray(cost, dtype=float), np.asarray(conf))  # fmt: skip


def test_the_ranked_cut_equals_one_scheduling_pass_over_copies_of_the_others_requests():
    from hydracollab_env.comm.channel_beside import _beside_copied, _beside_ranked
    from hydracollab_env.comm.delivery import deliver_inter, delivered_cells

    rnd, _ = frame_round(0.5)
    rng = np.random.default_rng(11)
    req, reg = random_action(rnd, rng)
    x = exchange(rnd, req, reg)
    rec = np.array([0, 1, 1, 2, 3, 4, 4], dtype=np.int64)  # a receiver may be listed twice
    r2 = np.stack([random_action(rnd, rng)[0][i] for i in rec])
    g2 = np.stack([random_action(rnd, rng)[1][i] for i in rec])
    stage1 = deliver_inter(rnd.sent, rnd.geo, r2, g2, rnd.config, list(rec))
    opt, base = delivered_cells(stage1, rnd.sent, rnd.geo, list(rec), rnd.config), x.requested[0]
    left = np.full(len(rec), rnd.config.channel.capacity_bytes)
    a = _beside_ranked(opt, base, rec, rnd.scene_size, left)
    b = _beside_copied(opt, base, rec, rnd.scene_size, left, rnd.config)
    assert np.array_equal(a[0], b[0]) and np.allclose(a[1], b[1]) and not a[0].all()
    # hand-made, one scene of capacity 3 items: receiver 1 asked items 0 and 1; the counterfactual
    # receiver 0 asks 1, 2, 3 (item 1 shared: on the air once), so 0, 1, 2 fit and 3 does not
    key = np.array([[0, 0], [0, 1], [0, 2], [0, 3]])
    base = table(None, key[:2], np.zeros(2, dtype=np.int64), [1, 1], [0.9, 0.8], np.ones(2))
    opt = table(None, key[1:], np.zeros(3, dtype=np.int64), None, [0.8, 0.7, 0.6], np.ones(3))
    kept, left = _beside_ranked(opt, base, np.array([0]), 2, np.array([3.0]))
    assert kept.tolist() == [True, True, False] and left.tolist() == [0.0]


@pytest.mark.parametrize("option_set", ["modes", "span"])
def test_modes_and_span_option_gains_equal_one_full_exchange_per_option(option_set):
    """option_gain[i, p, o] = AP_i(slot p switched to option o: decision.options.slot_actions) - AP_i(slot p
    silent), each from a whole exchange, for every option of the "modes" set (2 T + 2) and the "span" set
    (every rule's per-slot action), independent links (a shared channel's stage 1 is held exact above)."""
    from hydracollab_env.decision.layout import receiver_view
    from hydracollab_env.decision.options import n_options, slot_actions
    from hydracollab_env.reward.credit import credit_rows, option_outcomes
    from hydracollab_env.reward.scoring import frame_aps, in_rois

    over = {**SMALL, "reward": {"option_credit": True, "option_set": option_set}}
    env = hc.parallel_env("v2xr", **over)
    env.reset(seed=2, options={"episode": 0})
    state, cfg = env.unwrapped.frame_state, env.unwrapped.config
    rnd = make_round(state.perception, state.geometry, cfg, scene_size=len(state.perception.grids))
    rng = np.random.default_rng(4)
    req, reg = random_action(rnd, rng)
    plan = credit_rows(rnd, req, reg)
    out = option_outcomes(rnd, plan, exchange(rnd, req, reg, plan.rows))
    n_o = n_options(option_set, len(cfg.feature_types))
    assert set(out.option) == set(range(n_o))
    obs = receiver_view(rnd.sent, rnd.geo, rnd.receivers)
    gts = list(state.ground_truth)

    def ap(fused, i):
        return frame_aps(in_rois([fused], state.perception, [i]), [gts[i]], cfg)[0]

    checked = 0
    for n in rng.choice(len(out.receiver), 12, replace=False):
        i, p, o = out.receiver[n], out.slot[n], out.option[n]
        r2, g2 = req.copy(), reg.copy()
        one = {k: v[i] for k, v in obs.items()}
        r_o, g_o = slot_actions(one, np.full(len(g2[i]), o), option_set, cfg.reward.option_threshold)
        r2[i, p], g2[i, p] = r_o[p], g_o[p]
        full = exchange(rnd, r2, g2)
        assert ap(out.fused[n], i) == pytest.approx(ap(full.fused[i], i), abs=1e-12)
        assert out.slot_bytes[n] == pytest.approx(full.deliveries[i].peer_bytes[p])
        checked += 1
    assert checked == 12


@pytest.mark.parametrize("option_set, budget", [("types", None), ("modes", None), ("types", 30_000)])
def test_every_option_row_equals_a_full_exchange_with_that_option_bit_for_bit(option_set, budget):
    """Each option's outcome, a row of the frame's own exchange, is what a whole exchange with receiver
    i's slot p switched to that option gives: the same final detections (equal arrays) and bytes."""
    from hydracollab_env.decision.layout import receiver_view
    from hydracollab_env.decision.options import slot_actions
    from hydracollab_env.reward.credit import credit_rows, option_outcomes

    over = {**SMALL, "reward": {"option_credit": True, "option_set": option_set}, "comm": {"budget_bytes": budget}}
    env = hc.parallel_env("v2xr", **over)
    env.reset(seed=1, options={"episode": 2})
    state, cfg = env.unwrapped.frame_state, env.unwrapped.config
    rnd = make_round(state.perception, state.geometry, cfg, scene_size=len(state.perception.grids))
    req, reg = random_action(rnd, np.random.default_rng(6))
    plan = credit_rows(rnd, req, reg)
    out = option_outcomes(rnd, plan, exchange(rnd, req, reg, plan.rows))
    obs = receiver_view(rnd.sent, rnd.geo, rnd.receivers)
    assert len(out.receiver) >= 4 * len(rnd.receivers)
    differ = 0
    for n in range(len(out.receiver)):
        i, p, o = out.receiver[n], out.slot[n], out.option[n]
        one = {k: v[i] for k, v in obs.items()}
        r_o, g_o = slot_actions(one, np.full(len(reg[i]), o), option_set, cfg.reward.option_threshold)
        r2, g2 = req.copy(), reg.copy()
        r2[i, p], g2[i, p] = r_o[p], g_o[p]
        full = exchange(rnd, r2, g2)
        assert np.array_equal(out.fused[n], full.fused[i]), (i, p, o)
        assert out.slot_bytes[n] == full.deliveries[i].peer_bytes[p], (i, p, o)
        differ += not np.array_equal(out.fused[n], out.fused[n - 1])
    assert differ > len(out.receiver) // 4  # the options change what the receiver detects


@pytest.mark.parametrize("rate_mbps", [0.5, 1.0, 3.0, 1000.0])
def test_the_ranked_walk_of_one_slot_rows_equals_cutting_their_whole_item_tables(rate_mbps):
    """Rows that differ from the frame in one known slot take the ranked walk over the frame's item
    tables (channel_beside.ranked_rows); it gives each row what cutting its whole item tables beside
    the frame's other requests gives: the same cells and late boxes, bytes and detections."""
    from hydracollab_env.reward.credit import credit_rows

    rnd, _ = frame_round(rate_mbps)
    over = {**SMALL, "channel": {"mode": "shared", "rate_mbps": rate_mbps}, "reward": {"option_credit": True}}
    rnd = make_round(rnd.perc, rnd.geo, hc.make_config("v2xr", **over), scene_size=rnd.scene_size)
    req, reg = random_action(rnd, np.random.default_rng(8))
    rows = credit_rows(rnd, req, reg).rows
    assert rows.slot is not None and len(rows.receiver) > 20
    walked = exchange(rnd, req, reg, rows)
    whole = exchange(rnd, req, reg, Rows(rows.receiver, rows.request, rows.regions)).rows  # slot unknown
    trimmed = 0
    for a, b, fa, fb in zip(walked.rows.deliveries, whole.deliveries, walked.rows.fused, whole.fused):
        assert np.array_equal(a.inter, b.inter) and a.bytes_inter == b.bytes_inter
        assert all(np.array_equal(x, y) for x, y in zip(a.late, b.late)) and a.bytes_late == b.bytes_late
        assert np.array_equal(fa, fb)
        trimmed += a.trimmed is not None
    assert (trimmed > 0) == (rate_mbps < 100)  # a binding channel cuts rows; a wide one none
