"""Per-peer credit (``reward.peer_credit``): leave-one-out AP gains, per-peer bytes."""

import numpy as np
import pytest
from conftest import SMALL, synthetic_frame

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.geometry import comm_geometry
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.envs.frame_state import FrameState
from hydracollab_env.reward.credit import credit, credit_rows
from hydracollab_env.reward.scoring import PEER_KEYS, frame_aps, ground_truths, in_rois, one_info, score_batch
from hydracollab_env.sensing.perception import perceive

P_ALL = {"p_detect_max": 1.0, "false_positive_rate": 0.0, "degraded_prob": 0.0}


def _three_agent_scene():
    """Agent 0 (its car at the origin) cannot see the car at (20, 0): the one at (10, 0) hides it.
    Agent 1 (its car at (20, 8)) sees it. RSU agent 2 at (-30, 0) sees only agent 0's car, which
    hides everything behind it: its features tell agent 0 nothing."""
    cfg = make_config(
        "v2xr",
        scene={"weather": "clear"},
        agents={"n_cav": 2, "n_rsu": 1, "suites": {"cav": ["lidar"], "rsu": ["lidar"]}},
        sensors={"lidar": dict(P_ALL)},
        reward={"peer_credit": True},
    )
    boxes = [[0, 0, 5, 2, 0], [10, 0, 5, 2, 0], [20, 0, 5, 2, 0], [20, 8, 5, 2, 0]]
    f = synthetic_frame(boxes, [[0, 0, 0], [20, 8, 0], [-30, 0, 0]], [0, 3, -1])
    perc = perceive(f, cfg)
    geo = comm_geometry(perc, cfg)
    gt = tuple(ground_truths(f, perc))
    state = FrameState(0, f, perc, geo, gt, frame_aps(in_rois(perc.local_boxes, perc), list(gt), cfg))
    return cfg, state


def _ask_everything(cfg, state):
    n_a, n_t = len(state.perception.grids), len(cfg.feature_types)
    req = np.ones((n_a, n_a - 1, n_t), dtype=bool)
    reg = np.full((n_a, n_a - 1, cfg.bev.height, cfg.bev.width), 2)
    return req, reg


def _gains(cfg, state, req, reg):
    rnd = make_round(state.perception, state.geometry, cfg)
    plan = credit_rows(rnd, req, reg)
    x = exchange(rnd, req, reg, plan.rows)
    without, _ = credit(rnd, plan, x)
    batch = score_batch([state], [x.fused], [x.deliveries], cfg, without)
    return {f"a{i}": one_info(batch.infos, (0, i)) for i in range(len(state.perception.grids))}


def test_peer_gain_credits_the_useful_peer_and_gives_the_useless_one_nothing():
    cfg, state = _three_agent_scene()
    req, reg = _ask_everything(cfg, state)
    info = _gains(cfg, state, req, reg)["a0"]
    slots = state.geometry.slots[0]  # agent 0's slots: agents 1 and 2
    useful, useless = slots.index(1), slots.index(2)
    assert info["peer_bytes"][useful] > 0 and info["peer_bytes"][useless] > 0  # both sent features
    assert info["peer_bytes"].sum() == pytest.approx(info["bytes"])
    assert info["peer_gain"][useful] > 0.2  # the hidden car, found only through agent 1
    assert info["peer_gain"][useless] == 0.0  # agent 2's features change nothing for agent 0
    assert info["ap"] - info["peer_gain"][useful] == pytest.approx(info["ap_local"])


def test_peer_gain_is_zero_for_a_peer_that_sent_nothing():
    cfg, state = _three_agent_scene()
    req, reg = _ask_everything(cfg, state)
    slots = state.geometry.slots[0]
    req[0, slots.index(1)], reg[0, slots.index(1)] = False, 0
    info = _gains(cfg, state, req, reg)["a0"]
    assert info["peer_bytes"][slots.index(1)] == 0 and info["peer_gain"][slots.index(1)] == 0.0


@pytest.mark.parametrize("budget", [None, 40_000])
def test_batched_leave_one_out_equals_one_full_exchange_per_left_out_peer(budget):
    """On real frames with random actions: peer_gain[i, p] = AP_i(all) - AP_i(a whole exchange in
    which receiver i alone drops slot p's request and cells), and peer_bytes sum to bytes."""
    over = {**SMALL, "reward": {"peer_credit": True}, "comm": {"budget_bytes": budget}}
    env = hc.parallel_env("v2xr", **over)
    env.reset(seed=3, options={"episode": 1})
    rng = np.random.default_rng(0)
    cfg = env.config
    checked = 0
    for _ in range(3):
        state = env.frame_state
        actions = random_actions(env, rng)
        n_p, n_t = env.n_peers, env.n_types
        req = np.stack([actions[a]["request"].reshape(n_p, n_t) for a in env.agents]).astype(bool)
        reg = np.stack([actions[a]["regions"] for a in env.agents])
        _, _, _, _, infos = env.step(actions)
        for i, a in enumerate(env.possible_agents):
            assert infos[a]["peer_bytes"].sum() == pytest.approx(infos[a]["bytes"])
            for p in range(n_p):
                r2, g2 = req.copy(), reg.copy()
                r2[i, p], g2[i, p] = False, 0
                x = exchange(make_round(state.perception, state.geometry, cfg), r2, g2)
                ap_without = frame_aps(in_rois([x.fused[i]], state.perception, [i]), [state.ground_truth[i]], cfg)[0]
                want = infos[a]["ap"] - ap_without if infos[a]["peer_bytes"][p] > 0 else 0.0
                assert infos[a]["peer_gain"][p] == pytest.approx(want, abs=1e-12)
                checked += want != 0
    assert checked > 0  # some peer mattered


def test_peer_keys_only_with_peer_credit_and_the_reward_is_unchanged():
    runs = {}
    for on in (False, True):
        env = hc.vector_env("v2xr", num_envs=2, **{**SMALL, "reward": {"peer_credit": on}})
        _, infos0 = env.reset(seed=0)
        act = {"request": np.ones(env.action_space["request"].shape, np.int8)}
        act["regions"] = np.full(env.action_space["regions"].shape, 2)
        _, rew, _, _, infos = env.step(act)
        runs[on] = (rew, infos, infos0)
    assert not set(PEER_KEYS) & set(runs[False][1])
    assert np.array_equal(runs[False][0], runs[True][0])
    for k in PEER_KEYS:
        assert runs[True][1][k].shape == (2, 5, 4) and runs[True][2][k].shape == (2, 5, 4)
        assert not runs[True][2][k].any()
    assert np.allclose(runs[True][1]["peer_bytes"].sum(-1), runs[True][1]["bytes"])


def test_option_gains_equal_one_full_exchange_per_option_and_the_chosen_one_is_the_peer_gain():
    """option_gain[i, p, o] = AP_i(slot p asks type o with its adaptive cells) - AP_i(slot p silent),
    each from a whole exchange; where the action is a one-type gate on the same masks, the chosen
    option's gain is the leave-one-out peer_gain."""
    from hydracollab_env.decision.masks import adaptive_regions

    over = {**SMALL, "reward": {"peer_credit": True, "option_credit": True, "option_threshold": 0.3}}
    env = hc.parallel_env("v2xr", **over)
    obs, _ = env.reset(seed=1, options={"episode": 2})
    rng = np.random.default_rng(1)
    cfg, n_p, n_t = env.config, env.n_peers, env.n_types
    for _ in range(2):
        state = env.frame_state
        choice = rng.integers(0, n_t + 1, (len(env.agents), n_p))  # n_t: nothing
        actions, req, reg = {}, [], []
        for i, a in enumerate(env.agents):
            r = np.zeros((n_p, n_t), dtype=bool)
            typed = choice[i] < n_t
            r[np.nonzero(typed)[0], choice[i][typed]] = True
            r &= obs[a]["available"].reshape(n_p + 1, n_t)[1:].astype(bool)
            g = adaptive_regions(obs[a], r, 0.3)
            actions[a] = {"request": r.reshape(-1).astype(np.int8), "regions": g}
            req.append(r)
            reg.append(g)
        req, reg = np.stack(req), np.stack(reg)
        obs2, _, _, _, infos = env.step(actions)

        def ap_of(r2, g2, i, state=state):
            x = exchange(make_round(state.perception, state.geometry, cfg), r2, g2)
            return frame_aps(in_rois([x.fused[i]], state.perception, [i]), [state.ground_truth[i]], cfg)[0]

        for i, a in enumerate(env.possible_agents):
            av = obs[a]["available"].reshape(n_p + 1, n_t)[1:].astype(bool) & obs[a]["peer_mask"].astype(bool)[:, None]
            for p in range(n_p):
                if not av[p].any():
                    assert not infos[a]["option_gain"][p].any()
                    continue
                r0, g0 = req.copy(), reg.copy()
                r0[i, p], g0[i, p] = False, 0
                base = ap_of(r0, g0, i)
                for o in range(n_t):
                    r1, g1 = r0.copy(), g0.copy()
                    r1[i, p, o] = av[p, o]
                    g1[i, p] = adaptive_regions(obs[a], r1[i], 0.3)[p]
                    assert infos[a]["option_gain"][p, o] == pytest.approx(ap_of(r1, g1, i) - base, abs=1e-12)
                chosen = choice[i, p] if choice[i, p] < n_t and av[p, choice[i, p]] else n_t
                assert infos[a]["option_gain"][p, chosen] == pytest.approx(infos[a]["peer_gain"][p], abs=1e-12)
                assert infos[a]["option_bytes"][p, chosen] == pytest.approx(infos[a]["peer_bytes"][p])
                assert infos[a]["option_gain"][p, n_t] == 0.0 and infos[a]["option_bytes"][p, n_t] == 0.0
        obs = obs2


@pytest.mark.parametrize("mode", ["independent", "shared"])
def test_team_reward_is_the_scenes_mean_ap_minus_its_total_sent_bytes_for_every_agent(mode):
    over = {**SMALL, "reward": {"team": True, "gamma": 4.0}, "channel": {"mode": mode, "rate_mbps": 1.0}}
    solo = {**over, "reward": {"gamma": 4.0}}
    venv, ref = hc.vector_env("v2xr", num_envs=2, **over), hc.vector_env("v2xr", num_envs=2, **solo)
    for v in (venv, ref):
        v.reset(seed=0, options={"episode": [0, 1]})
    rng = np.random.default_rng(2)
    for _ in range(3):
        act = {"request": rng.integers(0, 2, venv.action_space["request"].shape).astype(np.int8)}
        act["regions"] = rng.integers(0, 3, venv.action_space["regions"].shape)
        _, rew, _, _, info = venv.step(act)
        _, rew_solo, _, _, info_solo = ref.step(act)
        sent = info["air_bytes"] if mode == "shared" else info["bytes"]
        want = info_solo["ap"].mean(axis=1) - 4.0 * sent.sum(axis=1) / 1e6
        assert np.allclose(rew, want[:, None]) and np.allclose(info["ap"], info_solo["ap"])
        assert np.allclose(rew, info["reward_ap"] + info["reward_baseline"] + info["reward_bytes"])
        assert not np.allclose(rew, rew_solo)  # individual rewards differ from the team's
