"""The shared channel: capacity, multicast, the schedulers, per-scene sharing in the vector env."""

import numpy as np
import pytest
from conftest import SMALL
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.geometry import feature_bytes
from hydracollab_env.scenarios import PRESETS


@pytest.fixture(scope="module")
def states():
    """A mid-episode frame state of every preset (test split, small banks)."""
    out = {}
    for preset in PRESETS:
        env = hc.parallel_env(preset, **SMALL)
        env.reset(seed=0, options={"episode": 1})
        out[preset] = env.unwrapped.frame_state
    return out


def random_action(state, config, rng):
    n_a, n_p, n_t = len(state.perception.grids), len(state.geometry.slots[0]), len(config.feature_types)
    h, w = config.bev.height, config.bev.width
    return rng.random((n_a, n_p, n_t)) < 0.5, rng.integers(0, 3, (n_a, n_p, h, w))


@settings(max_examples=30, deadline=None)
@given(
    preset=st.sampled_from(PRESETS),
    seed=st.integers(0, 10_000),
    rate=st.sampled_from([0.05, 0.3, 1.0, 3.0, 27.0]),
    multicast=st.booleans(),
    scheduler=st.sampled_from(["confidence", "fair"]),
)
def test_air_bytes_never_exceed_the_capacity_whatever_the_actions(states, preset, seed, rate, multicast, scheduler):
    cfg = make_config(
        preset, channel={"mode": "shared", "rate_mbps": rate, "multicast": multicast, "scheduler": scheduler}
    )
    state = states[preset]
    req, reg = random_action(state, cfg, np.random.default_rng(seed))
    x = exchange(make_round(state.perception, state.geometry, cfg), req, reg)
    cap = cfg.channel.capacity_bytes
    assert x.air_bytes.sum() <= cap + 1e-6 and (x.air_bytes >= 0).all()
    assert 0 <= x.channel_load[0] <= 1 + 1e-9 and x.channel_load[0] == pytest.approx(x.air_bytes.sum() / cap)
    received = sum(d.bytes for d in x.deliveries)
    assert all(d.bytes <= d.bytes_requested + 1e-6 for d in x.deliveries)
    if multicast:
        assert received >= x.air_bytes.sum() - 1e-6  # every item on the air reaches someone
    else:
        assert received == pytest.approx(x.air_bytes.sum())
    indep = make_config(preset, channel={"mode": "independent"})
    free = exchange(make_round(state.perception, state.geometry, indep), req, reg)  # independent: no cut
    # stage 1 is only ever cut; stage 2's boxes come from the senders' outputs O_j, which the cut changes
    # (a sender with fewer features may split one box into two), so late bytes may go either way
    assert all(d.bytes_inter <= f.bytes_inter + 1e-6 for d, f in zip(x.deliveries, free.deliveries))


@pytest.mark.parametrize("multicast", [True, False])
def test_multicast_sends_a_cell_two_receivers_ask_for_once(states, multicast):
    cfg = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 1000.0, "multicast": multicast})
    state = states["v2xr"]
    geo = state.geometry
    n_a, n_p, n_t = len(state.perception.grids), len(geo.slots[0]), len(cfg.feature_types)
    sender = 2
    pair = [i for i in range(n_a) if i != sender and geo.live[i, geo.slots[i].index(sender)]][:2]
    assert len(pair) == 2
    req = np.zeros((n_a, n_p, n_t), dtype=bool)
    reg = np.zeros((n_a, n_p, cfg.bev.height, cfg.bev.width), dtype=np.int64)
    lidar = cfg.feature_types.index("lidar")
    for i in pair:
        p = geo.slots[i].index(sender)
        req[i, p, lidar], reg[i, p] = True, 2  # the sender's lidar features in every cell of the receiver's grid
    x = exchange(make_round(state.perception, geo, cfg), req, reg)
    got = [x.deliveries[i].bytes for i in pair]
    air = x.air_bytes[sender]
    assert x.air_bytes.sum() == air and min(got) > 0
    if multicast:
        assert max(got) <= air < sum(got)  # the grids overlap: the shared cells go on the air once
        cells = set()
        for i in pair:  # the union of world cells, counted by hand
            g, d = state.perception.grids[i], x.deliveries[i]
            rr, cc = np.nonzero(d.inter[geo.slots[i].index(sender), lidar])
            cells |= set(zip(rr + g.iy0, cc + g.ix0))
        assert air == len(cells) * feature_bytes(cfg)[lidar]
    else:
        assert air == sum(got)


def _inter_items(state, x, cfg):
    """(sender, confidence, kept) of every requested (receiver, slot, type, cell) of the exchange."""
    out = []
    geo = state.geometry
    for i, d in enumerate(x.deliveries):
        kept = d.inter
        asked = d.cells[:, None] & d.types[..., None, None]
        for p, t, r, c in zip(*np.nonzero(asked)):
            out.append((geo.slots[i][p], float(geo.peer_conf[i, p, t, r, c]), bool(kept[p, t, r, c])))
    return out


def test_the_confidence_scheduler_drops_the_least_confident_features_first(states):
    state = states["v2xr"]
    cfg = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 0.3, "scheduler": "confidence"})
    req, reg = random_action(state, cfg, np.random.default_rng(5))
    x = exchange(make_round(state.perception, state.geometry, cfg), req, reg)
    items = _inter_items(state, x, cfg)
    kept = [c for _, c, k in items if k]
    dropped = [c for _, c, k in items if not k]
    assert kept and dropped
    assert min(kept) >= max(dropped) - 1e-6  # the kept items are the most confident ones


def test_the_fair_scheduler_gives_every_sender_its_share(states):
    state = states["v2xr"]
    cfg = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 0.3, "scheduler": "fair"})
    req, reg = random_action(state, cfg, np.random.default_rng(6))
    x = exchange(make_round(state.perception, state.geometry, cfg), req, reg)
    cap = cfg.channel.capacity_bytes
    senders = np.nonzero(x.air_bytes > 0)[0]
    assert len(senders) >= 3
    d_l = feature_bytes(cfg).max()
    share = cap / len(senders)
    assert (x.air_bytes[senders] >= share - 2 * d_l).sum() >= len(senders) - 1  # equal shares, up to item size
    greedy_cfg = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 0.3, "scheduler": "confidence"})
    greedy = exchange(make_round(state.perception, state.geometry, greedy_cfg), req, reg)
    assert np.std(x.air_bytes[senders]) <= np.std(greedy.air_bytes[senders]) + 1e-9


def test_independent_mode_has_no_channel_and_the_vector_env_shares_it_per_scene():
    env = hc.parallel_env("v2xr", **SMALL)
    env.reset(seed=0, options={"episode": 0})
    a = env.agents[0]
    act = {b: {"request": np.ones(12, np.int8), "regions": np.full((4, 32, 128), 2)} for b in env.agents}
    _, _, _, _, info = env.step(act)
    assert "air_bytes" not in info[a]
    over = {**SMALL, "channel": {"mode": "shared", "rate_mbps": 0.5}}
    venv = hc.vector_env("v2xr", num_envs=2, **over)
    venv.reset(seed=0, options={"episode": [0, 1]})
    singles = [hc.parallel_env("v2xr", **over) for _ in range(2)]
    for b, s in enumerate(singles):
        s.reset(seed=b, options={"episode": b})
    rng = np.random.default_rng(0)
    for _ in range(3):
        req = rng.integers(0, 2, venv.action_space["request"].shape).astype(np.int8)
        reg = rng.integers(0, 3, venv.action_space["regions"].shape)
        _, rew, _, _, infos = venv.step({"request": req, "regions": reg})
        for b, s in enumerate(singles):
            _, r1, _, _, i1 = s.step({n: {"request": req[b, k], "regions": reg[b, k]} for k, n in enumerate(s.agents)})
            for k, n in enumerate(s.possible_agents):
                assert rew[b, k] == r1[n]
                for key in ("bytes", "air_bytes", "channel_load"):
                    assert infos[key][b, k] == i1[n][key]
        assert (infos["air_bytes"].sum(axis=1) <= over["channel"]["rate_mbps"] * 1e6 * 0.1 / 8 + 1e-6).all()


def test_shared_mode_observes_the_previous_frames_load_and_torchrl_env_passes_its_specs():
    from torchrl.envs.utils import check_env_specs

    over = {**SMALL, "channel": {"mode": "shared", "rate_mbps": 0.5}}
    env = hc.parallel_env("v2xr", **over)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    a = env.agents[0]
    assert env.observation_space(a)["channel"].shape == (1,) and obs[a]["channel"][0] == 0.0
    act = {b: {"request": np.ones(12, np.int8), "regions": np.full((4, 32, 128), 2)} for b in env.agents}
    obs, _, _, _, info = env.step(act)
    assert obs[a]["channel"][0] == pytest.approx(info[a]["channel_load"], abs=1e-6) and info[a]["channel_load"] > 0.5
    assert env.observation_space(a).contains(obs[a])
    check_env_specs(hc.torchrl_env("v2xr", num_envs=2, seed=0, **over))
    with pytest.raises(hc.ConfigError, match="channel.mode"):
        make_config("v2xr", channel={"mode": "shared"}, reward={"peer_credit": True})
    with pytest.raises(hc.ConfigError, match="channel.scheduler"):
        make_config("v2xr", channel={"scheduler": "lottery"})


def test_row_ids_number_rows_as_numpys_row_unique_does():
    from hydracollab_env.comm.channel import row_ids

    rng = np.random.default_rng(0)
    wide = np.c_[rng.integers(0, 5, 400), rng.normal(size=(400, 6)) * 100]  # the late boxes' keys: 7 float columns
    wide = wide[rng.integers(0, 400, 800)]  # with repeats
    ints = (rng.integers(-3, 4, (500, 4)), np.zeros((3, 1), dtype=np.int64), rng.integers(0, 2**40, (300, 3)))
    # the dense path (a marker per possible key, no sort) and the sorted one, on the same kind of keys
    cells = (rng.integers(0, 40, (5000, 4)), rng.integers(0, 400, (5000, 4)), rng.integers(0, 7, (1, 3)))
    for key in (*ints, *cells, rng.normal(size=(50, 7)).round(1), wide):
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        n, ids = row_ids(key)
        assert n == len(uniq) and np.array_equal(ids, inv.ravel())


def test_marginal_air_counts_what_no_other_receiver_gets_from_that_sender(states):
    from hydracollab_env.comm.channel_beside import marginal_air

    cfg = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 27.0})
    state = states["v2xr"]
    perc, geo = state.perception, state.geometry
    req, reg = random_action(state, cfg, np.random.default_rng(5))
    x = exchange(make_round(perc, geo, cfg), req, reg)
    n_a = len(perc.grids)
    rows = [(i, p, x.deliveries[i]) for i in range(n_a) for p in range(len(geo.slots[i]))]

    def air(rows, x, config):
        rec, slot, ds = (np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), [r[2] for r in rows])
        return marginal_air(rec, slot, ds, x.deliveries, perc, geo, config, list(range(n_a)))

    got = air(rows, x, cfg)
    d_l = feature_bytes(cfg)

    def items(i, p):  # (type, world cell) features and late boxes receiver i gets from slot p
        g, d = perc.grids[i], x.deliveries[i]
        feats = {(t, g.iy0 + r, g.ix0 + c) for t, r, c in zip(*np.nonzero(d.inter[p]))}
        return feats, {tuple(b) for b in d.late[p]}

    for n, (i, p, _) in enumerate(rows):
        j = geo.slots[i][p]
        feats, boxes = items(i, p)
        other_f, other_b = set(), set()
        for k in range(n_a):
            if k != i and j in geo.slots[k]:
                f, b = items(k, geo.slots[k].index(j))
                other_f |= f
                other_b |= b
        want = sum(d_l[t] for t, _, _ in feats - other_f) + 32.0 * len(boxes - other_b)
        assert got[n] == pytest.approx(want), (i, p)
    assert got.sum() <= x.air_bytes.sum() + 1e-6 and got.sum() > 0
    unicast = make_config("v2xr", channel={"mode": "shared", "rate_mbps": 27.0, "multicast": False})
    xu = exchange(make_round(perc, geo, unicast), req, reg)
    rows_u = [(i, p, xu.deliveries[i]) for i in range(n_a) for p in range(len(geo.slots[i]))]
    each = np.array([xu.deliveries[i].peer_bytes[p] for i, p, _ in rows_u])
    assert np.allclose(air(rows_u, xu, unicast), each)


def test_requesters_count_each_receiver_once_and_name_the_least():
    from hydracollab_env.comm.channel_beside import requesters

    # scene size 4: item 0 asked by agents 5, 6 and 5 again (scene 1); item 3 by agent 2 only; item 1 by nobody
    items, n_req, first = requesters(np.array([0, 3, 0, 0]), np.array([6, 2, 5, 5]), n_items=4, scene_size=4)
    assert items.tolist() == [0, 3] and n_req.tolist() == [2, 1] and first.tolist() == [5, 2]
    empty = requesters(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 3, 4)
    assert all(len(x) == 0 for x in empty)


@settings(max_examples=200, deadline=None)
@given(
    scene_size=st.integers(1, 6),
    n_scenes=st.integers(1, 4),
    data=st.data(),
)
def test_requesters_are_the_unique_of_the_pairs_and_by_scene_a_stable_sort(scene_size, n_scenes, data):
    """An item belongs to one scene (its sender's) and is asked by agents of that scene, repeats allowed."""
    from hydracollab_env.comm import channel_beside as cb

    n_items = data.draw(st.integers(1, 30))
    item_scene = np.array(data.draw(st.lists(st.integers(0, n_scenes - 1), min_size=n_items, max_size=n_items)))
    n = data.draw(st.integers(0, 60))
    rank = np.array(data.draw(st.lists(st.integers(0, n_items - 1), min_size=n, max_size=n)), dtype=np.int64)
    local = np.array(data.draw(st.lists(st.integers(0, scene_size - 1), min_size=n, max_size=n)), dtype=np.int64)
    receiver = item_scene[rank] * scene_size + local if n else np.zeros(0, dtype=np.int64)
    got = cb.requesters(rank, receiver, n_items, scene_size)
    want = cb.requesters_reference(rank, receiver)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    scenes = np.array(data.draw(st.lists(st.integers(0, 40_000), max_size=40)), dtype=np.int64)
    np.testing.assert_array_equal(cb.by_scene(scenes), np.lexsort((np.arange(len(scenes)), scenes)))
