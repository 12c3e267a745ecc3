"""The observation layout has one owner: its spaces, builders and accessors agree with the envs."""

import numpy as np
import pytest
import torch
from conftest import SMALL

import hydracollab_env as hc
from hydracollab_env.decision import layout
from hydracollab_env.decision.masks import adaptive_regions
from hydracollab_env.reward.scoring import info_shape


@pytest.fixture(scope="module")
def env():
    e = hc.parallel_env("v2xr", agents={"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}, **SMALL)
    e.reset(seed=3, options={"episode": 1})
    return e


def test_every_view_declares_the_layouts_spaces(env):
    cfg = env.config
    assert env.observation_space("cav_0") == layout.observation_space(cfg)
    assert env.action_space("cav_0") == layout.action_space(cfg)
    core = hc.vector_env("v2xr", num_envs=2, **SMALL)
    assert core.single_observation_space == layout.observation_space(core.config)
    trl = hc.torchrl_env("v2xr", num_envs=2, **SMALL)
    spec = trl.observation_spec["agents", "observation"]
    assert set(spec.keys()) == set(layout.observation_keys(core.config))
    assert spec["available"].shape == (2, 5, 5 * 3) and spec["peers"].shape == (2, 5, 4, 3, *core.grid_shape)
    shared = layout.observation_space(hc.make_config("v2xr", channel={"mode": "shared"}))
    assert "channel" in shared.spaces and "channel" not in layout.observation_space(cfg).spaces


def test_the_accessors_decode_a_hand_made_observation():
    p, t, h, w = 2, 3, 4, 5
    avail = np.array([1, 0, 1, 0, 1, 0, 1, 1, 1], dtype=np.int8)  # own row, then slot 0, slot 1
    obs = {
        "own": np.full((t, h, w), 0.5, np.float32),
        "peers": np.zeros((p, t, h, w), np.float32),
        "peer_mask": np.array([1, 0], np.int8),
        "available": avail,
        "budget": np.array([0.25], np.float32),
        "channel": np.array([0.75], np.float32),
    }
    own, peers = layout.available_types(obs)
    assert own.tolist() == [True, False, True]
    assert peers.tolist() == [[False, True, False], [True, True, True]]
    assert layout.peer_mask(obs).dtype == bool and layout.peer_mask(obs).tolist() == [True, False]
    assert layout.shape_of(obs) == (p, t, h, w)
    assert layout.budget(obs) == 0.25 and layout.channel_load(obs) == 0.75
    batch = {k: np.stack([v, v]) for k, v in obs.items()}  # leading dims carry over
    assert layout.available_types(batch)[1].shape == (2, p, t) and layout.budget(batch).shape == (2,)
    tensor = torch.from_numpy(avail.astype(np.float32))
    assert layout.split_available(tensor, p, t)[1].bool().numpy().tolist() == peers.tolist()


def test_the_budget_observation_is_the_budget_over_the_most_bytes_a_frame_can_cost():
    cfg = hc.make_config("v2xr", comm={"budget_bytes": 5e4})
    p, t, h, w = layout.dims(cfg)
    most = p * h * w * sum(cfg.comm.feature_channels[x] * 4 for x in cfg.feature_types)
    assert layout.max_frame_bytes(cfg) == most
    assert layout.budget_value(cfg)[0] == np.float32(5e4 / most)
    assert layout.budget_value(hc.make_config("v2xr"))[0] == 1.0  # unlimited


def test_the_credit_sees_what_the_policy_sees(env):
    """receiver_view (what the option credit's masks read) equals the env's observations."""
    obs, _ = env.reset(seed=3, options={"episode": 1})
    state = env.frame_state
    view = layout.receiver_view(state.perception, state.geometry, list(range(len(env.possible_agents))))
    for i, a in enumerate(env.possible_agents):
        for k in ("own", "peers", "peer_mask", "available"):
            assert np.array_equal(np.asarray(view[k][i], dtype=obs[a][k].dtype), obs[a][k]), (a, k)
    request = np.ones((len(env.possible_agents), env.n_peers, env.n_types), dtype=bool)
    one = {k: np.stack([obs[a][k] for a in env.possible_agents]) for k in view}
    assert np.array_equal(adaptive_regions(view, request, 0.3), adaptive_regions(one, request, 0.3))


def test_with_max_peers_the_observation_action_and_credit_sizes_depend_on_k_not_on_the_scene():
    shapes = set()
    for n_cav in (4, 12, 31):
        cfg = hc.make_config("v2xr", agents={"n_cav": n_cav}, comm={"max_peers": 6}, reward={"option_credit": True})
        obs = {k: sp.shape for k, sp in layout.observation_space(cfg).spaces.items()}
        act = {k: sp.shape for k, sp in layout.action_space(cfg).spaces.items()}
        credit = {k: info_shape(cfg, k, layout.dims(cfg)[0]) for k in ("option_gain", "option_bytes")}
        shapes.add(repr((obs, act, credit)))
        assert obs["peers"][0] == 6 and obs["peer_identity"] == (6, 5) and act["request"] == (18,)
        assert layout.state_space(cfg).shape == ((n_cav + 1) * 3, 32, 128)  # the global state is every agent's
    assert len(shapes) == 1
