"""Link effects: packet loss with distance, latency and pose error (hydracollab_env/link.py)."""

import dataclasses
from collections import deque

import numpy as np
import pytest
from conftest import SMALL

import hydracollab_env as hc
from baselines import make_for
from hydracollab_env import make_config
from hydracollab_env.comm.delivery import deliver_late
from hydracollab_env.comm.exchange import exchange, make_round
from hydracollab_env.comm.geometry import feature_bytes
from hydracollab_env.comm.link import (
    Link,
    Message,
    SenderMemory,
    age_weights,
    along_heading,
    arrived,
    completed,
    estimate_motion,
    estimate_motion_reference,
    frame_link,
    move,
    outgoing,
    packet_loss,
    uniform_hash,
)
from hydracollab_env.config import ConfigError
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.evaluation import evaluate
from hydracollab_env.sensing.bev import splat
from hydracollab_env.sensing.perception import geometry_weights, mount_heights
from hydracollab_env.sensing.sensors import Detections


@pytest.fixture(scope="module")
def state():
    env = hc.parallel_env("v2xr", **SMALL)
    env.reset(seed=0, options={"episode": 1})
    for _ in range(3):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    return env.unwrapped.frame_state


def random_action(state, config, rng):
    n_a, n_p, n_t = len(state.perception.grids), len(state.geometry.slots[0]), len(config.feature_types)
    return rng.random((n_a, n_p, n_t)) < 0.6, rng.integers(0, 3, (n_a, n_p, config.bev.height, config.bev.width))


def key_of(state):
    return np.repeat(np.array([[state.frame.episode_seed, state.frame.index]]), len(state.frame.agent_pose), 0)


def same_exchange(a, b) -> None:
    for fa, fb in zip(a.fused, b.fused):
        assert np.array_equal(fa, fb)
    assert [d.bytes for d in a.deliveries] == [d.bytes for d in b.deliveries]


def test_every_effect_at_zero_takes_the_exact_path(state):
    cfg = make_config("v2xr", channel={"loss": 0.0, "latency_frames": 0, "pose_noise_m": 0.0, "pose_noise_deg": 0.0})
    assert frame_link(state.perception, cfg, deque()) == (None, None) and not cfg.channel.impaired
    env = hc.parallel_env("v2xr", **SMALL)
    noisy0 = hc.parallel_env("v2xr", channel=cfg.channel.__dict__, **SMALL)
    rng = np.random.default_rng(3)
    env.reset(seed=1, options={"episode": 0})
    noisy0.reset(seed=1, options={"episode": 0})
    for _ in range(4):
        act = random_actions(env, rng)
        _, r0, _, _, i0 = env.step(act)
        _, r1, _, _, i1 = noisy0.step(act)
        assert r0 == r1 and i0 == i1


def test_a_message_of_unmoved_resplatted_detections_is_the_exact_exchange(state):
    # the pose-noise path re-splats the senders' detections; with no error it must rebuild the same entries
    cfg = make_config("v2xr")
    perc = state.perception
    det = perc.detections
    sp = splat(det.boxes, cfg.bev.cell_m, geometry_weights(det, state.frame, cfg, mount_heights(cfg)))
    n_a = len(perc.grids)
    msg = Message(sp, det.agent[sp.source], det.sensor[sp.source], [None] * n_a, np.zeros((n_a, 3)), np.zeros((n_a, 2)))
    req, reg = random_action(state, cfg, np.random.default_rng(0))
    exact = exchange(make_round(perc, state.geometry, cfg), req, reg)
    via = exchange(make_round(perc, state.geometry, cfg, link=Link(key_of(state), msg)), req, reg)
    same_exchange(exact, via)
    # and latency's first frame (the message arriving is this frame's own) too
    lat = make_config("v2xr", channel={"latency_frames": 2})
    link, made = frame_link(state.perception, lat, deque())
    assert link.message is made
    same_exchange(exact, exchange(make_round(perc, state.geometry, lat, link=link), req, reg))


def test_pose_error_moves_every_sender_rigidly_and_is_seeded_by_the_frame(state):
    cfg = make_config("v2xr", channel={"pose_noise_m": 0.5, "pose_noise_deg": 2.0})
    a, b = outgoing(state.perception, cfg), outgoing(state.perception, cfg)
    assert np.array_equal(a.pose_error, b.pose_error) and np.abs(a.pose_error).max() > 0
    assert np.array_equal(a.splats.values, b.splats.values)
    rng = np.random.default_rng(0)
    boxes = np.c_[rng.uniform(-50, 50, (20, 2)), np.full((20, 2), 3.0), rng.uniform(-3, 3, 20), np.full(20, 0.9)]
    err = np.tile([[1.0, -2.0, 0.3]], (20, 1))
    origin = np.tile([[5.0, 7.0]], (20, 1))
    moved = move(boxes, err, origin)
    # rigid: pairwise distances kept, the origin goes to origin + (dx, dy), yaw turned by dyaw, sizes/scores kept
    dist = np.linalg.norm(boxes[:, None, :2] - boxes[None, :, :2], axis=-1)
    assert np.allclose(np.linalg.norm(moved[:, None, :2] - moved[None, :, :2], axis=-1), dist)
    assert np.allclose(move(np.array([[5.0, 7.0, 1, 1, 0, 0.5]]), err[:1], origin[:1])[0, :2], [6.0, 5.0])
    assert np.allclose(moved[:, 4] - boxes[:, 4], 0.3) and np.array_equal(moved[:, [2, 3, 5]], boxes[:, [2, 3, 5]])


def test_packet_loss_follows_the_documented_curve():
    cfg = make_config("v2xr", channel={"loss": 0.2, "loss_ref_m": 100.0, "loss_exponent": 2.1})
    d = np.array([0.0, 50.0, 100.0, 200.0, 400.0])
    p = packet_loss(d, cfg)
    assert p[0] == 0 and p[2] == pytest.approx(0.2) and np.all(np.diff(p) > 0) and p[-1] < 1
    assert p[1] == pytest.approx(1 - 0.8 ** (0.5**2.1)) and p[3] == pytest.approx(1 - 0.8 ** (2**2.1))
    assert np.all(packet_loss(d, make_config("v2xr")) == 0)
    u = uniform_hash(np.arange(100_000), np.full(100_000, -7))
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    assert np.array_equal(u, uniform_hash(np.arange(100_000), np.full(100_000, -7)))


def test_lost_packets_match_a_plain_loop_and_received_plus_lost_is_what_was_sent(state):
    cfg = make_config("v2xr", channel={"loss": 0.8, "cells_per_packet": 3})
    perc, geo = state.perception, state.geometry
    req, reg = random_action(state, cfg, np.random.default_rng(1))
    exact = exchange(make_round(perc, geo, make_config("v2xr")), req, reg)
    link, _ = frame_link(state.perception, cfg, deque())
    x = exchange(make_round(perc, geo, cfg, link=link), req, reg)
    d_l = feature_bytes(cfg)
    pose = state.frame.agent_pose
    before = deliver_late(x.deliveries, x.outputs, perc, geo, reg, cfg)  # stage 2 before its losses
    n_lost = 0
    for i, (d, e) in enumerate(zip(x.deliveries, exact.deliveries)):
        g = perc.grids[i]
        want = e.inter.copy()
        lost_bytes = 0.0
        for p, t, r, c in zip(*np.nonzero(e.inter)):
            j = geo.slots[i][p]
            wy, wx = g.iy0 + r, g.ix0 + c
            u = uniform_hash(*[np.array([v]) for v in (*key_of(state)[i], 1, j, i, t, wy, wx // 3)])[0]
            if u < packet_loss(np.hypot(*(pose[i, :2] - pose[j, :2])), cfg):
                want[p, t, r, c] = False
                lost_bytes += d_l[t]
        assert np.array_equal(d.inter, want), i
        assert d.bytes_inter + lost_bytes == pytest.approx(e.bytes_inter)
        # stage 2: the late boxes of the peers' outputs O_j (themselves after stage 1's losses), then lost alike
        for q, (got, sent) in enumerate(zip(d.late, before[i].late)):
            j = geo.slots[i][q]
            kept = []
            for box in sent:
                wy, wx = int(np.floor(box[1] / cfg.bev.cell_m)), int(np.floor(box[0] / cfg.bev.cell_m))
                u = uniform_hash(*[np.array([v]) for v in (*key_of(state)[i], 2, j, i, -1, wy, wx // 3)])[0]
                if u < packet_loss(np.hypot(*(pose[i, :2] - pose[j, :2])), cfg):
                    lost_bytes += 32.0
                else:
                    kept.append(box)
            assert np.array_equal(got, np.array(kept).reshape(-1, 6)), (i, q)
        assert d.bytes_lost == pytest.approx(lost_bytes)
        n_lost += d.bytes_lost > 0
    assert n_lost >= 2


def test_loss_is_refused_with_the_credit_counterfactuals():
    with pytest.raises(ConfigError, match="channel.loss"):
        make_config("v2xr", channel={"loss": 0.1}, reward={"option_credit": True})
    for bad in ({"loss": 1.0}, {"latency_frames": -1}, {"latency_frames": 1.5}, {"cells_per_packet": 0}):
        with pytest.raises(ConfigError, match="channel."):
            make_config("v2xr", channel=bad)


def headline(channel: dict, fusion: dict | None = None) -> dict:
    env = hc.parallel_env("v2xr", channel=channel, fusion=fusion or {}, **SMALL)
    r = evaluate(env, make_for(env, "fixed_gate", type="lidar+radar"), env.n_episodes)
    return r.named


@pytest.mark.slow
def test_loss_latency_and_pose_noise_each_lower_ap_on_the_test_split():
    # fixed lidar+radar with where2comm cells over the (small) test split
    base = headline({})
    loss = [base] + [headline({"loss": p}) for p in (0.5, 0.9)]
    pose = [base] + [headline({"pose_noise_m": s, "pose_noise_deg": s}) for s in (0.2, 0.5, 1.0)]
    late = [base] + [headline({"latency_frames": k}, {"compensation": "none"}) for k in (1, 2, 4)]
    for curve in (loss, pose):
        aps = [r["ap@0.7"] for r in curve]
        assert all(a >= b for a, b in zip(aps, aps[1:])) and aps[-1] < aps[0], aps
    # latency: monotone at IoU 0.3; at 0.7 one frame is the worst (stale evidence of the same cars
    # shifts the fused boxes; older evidence falls apart into separate false boxes), all below none
    ap3 = [r["ap@0.3"] for r in late]
    assert all(a >= b for a, b in zip(ap3, ap3[1:])) and ap3[-1] < ap3[0], ap3
    assert all(r["ap@0.7"] < base["ap@0.7"] for r in late[1:])
    # compensated (the default): one frame late keeps most of it, still below exact
    comp = headline({"latency_frames": 1})
    assert late[1]["ap@0.5"] < comp["ap@0.5"] < base["ap@0.5"] and comp["ap@0.7"] > late[1]["ap@0.7"]


def test_the_torchrl_env_passes_its_specs_with_every_link_effect_and_reports_lost_bytes():
    from torchrl.envs.utils import check_env_specs

    channel = {"loss": 0.9, "latency_frames": 1, "pose_noise_m": 0.2, "pose_noise_deg": 0.2}
    env = hc.torchrl_env("v2xr", num_envs=2, seed=0, channel=channel, **SMALL)
    check_env_specs(env)
    td = env.rollout(3)
    assert td["next", "agents", "info", "bytes_lost"].shape[:3] == (2, 3, 5)
    lost = td["next", "agents", "info", "bytes_lost"]
    assert (lost >= 0).all() and lost.sum() > 0


def test_lost_bytes_stay_spent_the_budget_bounds_what_is_sent_lost_or_not():
    # issue 23: stage 2 was given budget - (stage 1's arrived bytes), so stage 1's losses went back into
    # the budget (rsu_0 got 3,808 received + 1,376 lost = 5,184 > 5,000)
    env = hc.parallel_env("v2xr", channel={"loss": 0.5}, comm={"budget_bytes": 5000}, **SMALL)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    lost_some = 0
    for _ in range(8):
        acts = {}
        for a in env.agents:
            sp = env.action_space(a)
            acts[a] = {
                "request": np.ones(sp["request"].shape, np.int8),
                "regions": rng.integers(0, 3, sp["regions"].shape),
            }
        obs, _, _, _, info = env.step(acts)
        for a, i in info.items():
            assert i["bytes"] + i["bytes_lost"] <= 5000 + 1e-9, (a, i["bytes"], i["bytes_lost"])
            lost_some += i["bytes_lost"] > 0 and i["bytes_late"] > 0
    assert lost_some  # stage 1 lost bytes and stage 2 still sent boxes: the case of the bug


# -- latency compensation (fusion.compensation, fusion.age_weight) ------------------------------


def test_motion_estimates_match_their_plain_loop_and_pair_the_closest_first():
    rng = np.random.default_rng(4)
    for _ in range(20):
        now, before = rng.uniform(-20, 20, (30, 6)), rng.uniform(-20, 20, (25, 6))
        gn, gb = rng.integers(0, 3, 30), rng.integers(0, 3, 25)
        assert np.allclose(
            estimate_motion(now, gn, before, gb, 4.5), estimate_motion_reference(now, gn, before, gb, 4.5)
        )
    # hand-made: (0.5, 0) takes (1, 0), the closest pair, so (0, 0) finds nothing free within the gate
    # (a box matches once; unmatched: no motion); (9, 0)'s only candidate is of another group
    now = np.array([[0.0, 0.0], [0.5, 0.0], [9.0, 0.0]])
    before = np.array([[1.0, 0.0], [9.5, 0.0]])
    m = estimate_motion(now, np.array([0, 0, 0]), before, np.array([0, 1]), 1.0)
    assert np.array_equal(m, [[0.0, 0.0], [-0.5, 0.0], [0.0, 0.0]])


def test_motion_along_the_heading_drops_the_across_part_whatever_the_axis_sign():
    motion = np.array([[2.0, 0.3], [0.0, 1.0]])
    assert np.allclose(along_heading(motion, np.array([0.0, 0.0])), [[2.0, 0.0], [0.0, 0.0]])
    assert np.allclose(along_heading(motion, np.array([np.pi, np.pi / 2])), [[2.0, 0.0], [0.0, 1.0]])


def test_age_weights_halve_at_tau_and_fall_with_age():
    cfg = make_config("v2xr", fusion={"age_weight": 0.2})
    w = age_weights(np.array([0, 1, 2, 3]), cfg)  # 0.1 s frames
    assert w[0] == 1 and w[2] == pytest.approx(0.5) and np.all(np.diff(w) < 0)
    assert np.all(age_weights(np.array([0, 5]), make_config("v2xr")) == 1)


def two_frames(state, cfg):
    """Agent 0's noise-free lidar detections of a car moving 2 m a frame along its heading (yaw 0.3)
    and of a static car, at frame t - 1 (memory) and t; returns (perc at t, memory, boxes at t, motion)."""
    step = 2.0 * np.array([np.cos(0.3), np.sin(0.3)])
    x0 = state.frame.agent_pose[0, :2] + [10.0, 4.0]
    now = np.array([[*(x0 + step), 4.5, 1.8, 0.3, 0.9], [*(x0 + [0.0, 8.0]), 4.5, 1.8, 0.0, 0.8]])
    before = now.copy()
    before[0, :2] -= step
    zeros = np.zeros(2, dtype=np.int64)
    det = Detections(now, zeros, zeros)
    sp = splat(now, cfg.bev.cell_m, geometry_weights(det, state.frame, cfg, mount_heights(cfg)))
    perc = dataclasses.replace(
        state.perception, detections=det, splats=sp, entry_agent=zeros[sp.source], entry_sensor=zeros[sp.source]
    )
    n_a = len(perc.grids)
    outputs = [before if a == 0 else np.zeros((0, 6)) for a in range(n_a)]
    return perc, SenderMemory(Detections(before, zeros, zeros), outputs), now, step


@pytest.mark.parametrize("age", [1, 2, 3])
def test_velocity_compensation_places_a_constant_velocity_car_exactly_and_never_moves_a_static_one(state, age):
    cfg = make_config("v2xr", channel={"latency_frames": age})
    perc, memory, now, step = two_frames(state, cfg)
    n_a = len(perc.grids)
    outputs = [now if a == 0 else np.zeros((0, 6)) for a in range(n_a)]
    made = completed(outgoing(perc, cfg, memory), outputs, cfg, memory)
    assert np.array_equal(made.capture, np.full(n_a, state.frame.index))
    got = arrived(made, state.frame.index + age, cfg)
    truth = now.copy()
    truth[0, :2] += age * step  # where the car is when the message is fused; the static one stays
    assert np.allclose(got.late[0], truth) and np.array_equal(got.late[0][1], now[1])
    want = splat(truth, cfg.bev.cell_m, made.weights)
    assert np.array_equal(got.splats.row, want.row) and np.array_equal(got.splats.col, want.col)
    assert np.allclose(got.splats.values, want.values)
    # uncompensated: the message is fused where it was captured
    none = make_config("v2xr", channel={"latency_frames": age}, fusion={"compensation": "none"})
    stale = arrived(completed(outgoing(perc, none, memory), outputs, none, memory), state.frame.index + age, none)
    assert np.array_equal(stale.late[0], now) and np.array_equal(stale.splats.values, perc.splats.values)
    # at age 0 (an episode's first frames) the message is the exact one
    assert arrived(made, state.frame.index, cfg) is made


def test_age_weights_scale_a_late_message_evidence_and_geometry(state):
    cfg = make_config("v2xr", channel={"latency_frames": 1}, fusion={"age_weight": 0.1})
    perc, memory, now, step = two_frames(state, cfg)
    n_a = len(perc.grids)
    outputs = [now if a == 0 else np.zeros((0, 6)) for a in range(n_a)]
    made = completed(outgoing(perc, cfg, memory), outputs, cfg, memory)
    got = arrived(made, state.frame.index + 1, cfg)  # 0.1 s old: weight 1/2
    unweighted = arrived(made, state.frame.index + 1, make_config("v2xr", channel={"latency_frames": 1}))
    assert np.allclose(got.splats.values, 0.5 * unweighted.splats.values)
    assert np.allclose(got.late[0][:, 5], 1 - (1 - now[:, 5]) ** 0.5)
    assert np.array_equal(got.late[0][:, :5], unweighted.late[0][:, :5])
