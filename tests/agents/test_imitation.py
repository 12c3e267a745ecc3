"""Imitation: labels follow the teacher's request, the conditions are the episode's true ones, and a
student learns what its inputs hold and not what they lack."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from agents.csa_gate import NEG, CSAGate, GateConfig
from agents.training import imitation
from hydracollab_env.config import WEATHERS


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(-1, 3), min_size=1, max_size=6))
def test_labels_are_the_requested_type_or_nothing_and_minus_one_on_dead_slots(choice):
    n_t = 3
    req = np.zeros((len(choice), n_t), dtype=bool)
    for p, c in enumerate(choice):
        if 0 <= c < n_t:
            req[p, c] = True
    live = np.array([c != -1 for c in choice])
    got = imitation.labels_of(req, live)
    want = [-1 if c == -1 else (c if c < n_t else n_t) for c in choice]
    assert got.tolist() == want


def test_two_types_in_one_slot_are_refused():
    with pytest.raises(ValueError, match="at most one type"):
        imitation.labels_of(np.array([[True, True, False]]), np.array([True]))


def test_slot_conditions_are_the_episodes_weather_and_lidar_conditions(small_overrides):
    over = {**small_overrides, "scene": {**small_overrides["scene"], "weather": "fog"}}
    over["sensors"] = {"lidar": {"degraded_prob": 1.0}}
    env = hc.parallel_env("v2xr", **over)
    env.reset(seed=0, options={"episode": 0})
    cond = imitation.slot_conditions(env, 0)
    cfg = env.config.sensors.lidar
    assert cond.shape == (env.n_peers, imitation.N_CONDITIONS)
    assert (cond[:, : len(WEATHERS)] == np.eye(len(WEATHERS))[WEATHERS.index("fog")]).all()
    reach = cfg.weather_range_factor["fog"] * cfg.degraded_range_factor
    assert np.allclose(cond[:, len(WEATHERS)], reach) and np.allclose(cond[:, -2], reach)


def synthetic_data(n: int = 192, seed: int = 0) -> tuple:
    """Peer maps of a weak (x0.05) or a strong (x1) peer; the teacher asks lidar+radar of a strong peer,
    nothing of a weak one: a choice the peer maps hold and the own maps do not."""
    g = torch.Generator().manual_seed(seed)
    cfg = GateConfig(n_types=3, n_peers=2, height=8, width=16)
    strong = torch.rand(n, 2, generator=g) < 0.5
    peers = torch.rand(n, 2, 3, 8, 16, generator=g) * torch.where(strong, 1.0, 0.05)[..., None, None, None]
    data = imitation.Dataset(
        own=torch.rand(n, 3, 8, 16, generator=g).half(),
        peers=peers.half(),
        peer_mask=torch.ones(n, 2),
        available=torch.ones(n, 9),
        labels=torch.where(strong, 2, 3).long(),
        conditions=torch.zeros(n, 2, imitation.N_CONDITIONS),
    )
    return cfg, data


@pytest.mark.slow
def test_a_student_learns_what_its_inputs_hold_and_not_what_they_lack():
    """Accuracy on held-out samples: the full student generalises, the one without peer maps is at chance."""
    cfg, data = synthetic_data()
    _, held_out = synthetic_data(400, seed=1)
    torch.manual_seed(0)
    full = imitation.student(cfg, "full")
    imitation.train(full, data, epochs=25, lr=1e-2, minibatch=32, progress=False)
    blind = imitation.student(cfg, "no_peer_maps")
    imitation.train(blind, data, epochs=25, lr=1e-2, minibatch=32, progress=False)
    assert imitation.accuracy(full, held_out) > 0.9
    assert 0.4 < imitation.accuracy(blind, held_out) < 0.6  # the peer maps were all it could have read


def test_input_drop_ignores_the_dropped_maps_and_the_probe_keeps_dead_slots_masked():
    cfg, data = synthetic_data(8)
    own, peers = data.own.float(), data.peers.float()
    args = (data.peer_mask, data.available)
    blind = imitation.InputDrop(CSAGate(cfg), "no_peer_maps").eval()
    with torch.no_grad():
        assert torch.equal(blind(own, peers, *args), blind(own, torch.rand_like(peers), *args))
    probe = imitation.ConditionProbe(CSAGate(cfg)).eval()
    mask = data.peer_mask.clone()
    mask[:, 1] = 0
    with torch.no_grad():
        out = probe(own, peers, mask, data.available, torch.rand(8, 2, imitation.N_CONDITIONS))
    assert (out[:, 1, :-1] <= NEG / 2).all()  # a dead peer can only get "nothing"
    with pytest.raises(ValueError, match="InputDrop inputs"):
        imitation.InputDrop(CSAGate(cfg), "privileged")


def test_a_sensor_info_student_reads_the_reports_and_the_others_do_not():
    cfg, data = synthetic_data(16)
    data.reports = torch.rand(16, 2, 2, 3)
    reading = imitation.student(cfg, "sensor_info", sensor_info=6).eval()
    plain = imitation.student(cfg, "full", sensor_info=6).eval()
    assert reading.cfg.sensor_info == 6 and plain.cfg.sensor_info == 0
    idx = torch.arange(16)
    with torch.no_grad():
        before = reading(*imitation.inputs_of(reading, data, idx))
        data.reports = 1 - data.reports
        assert not torch.allclose(before, reading(*imitation.inputs_of(reading, data, idx)))
    assert len(imitation.inputs_of(plain, data, idx)) == 4
    data.reports = None
    with pytest.raises(ValueError, match="comm.sensor_info"):
        imitation.inputs_of(reading, data, idx)
