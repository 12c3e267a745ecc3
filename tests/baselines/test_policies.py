import pkgutil
from pathlib import Path

import numpy as np
import pytest
from conftest import SMALL

import baselines
import hydracollab_env as hc

PARAMS = {
    "fixed_gate": [{"type": "lidar"}, {"type": "radar"}, {"type": "lidar+radar"}],
    "where2comm": [{}, {"request": True, "smooth": False}],
}


def policy_cases():
    for name in baselines.available():  # csa_gate: the preset's default shipped gate
        for params in PARAMS.get(name, [{}]):
            yield name, params


@pytest.fixture(scope="module")
def env():
    return hc.parallel_env("v2xr", agents={"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}, **SMALL)


def test_registry_lists_every_policy_module():
    folder = Path(baselines.__file__).parent
    not_policies = {"protocol", "demo", "gymnasium_envs"}  # the protocol and two entry points
    modules = {m.name for m in pkgutil.iter_modules([str(folder)])} - not_policies
    assert modules <= set(baselines.available())
    assert {
        "no_comm",
        "upper_bound",
        "late_only",
        "where2comm",
        "fixed_gate",
        "random_gate",
        "hydracollab_rule",
        "who2com",
        "when2com",
        "oracle",
    } <= set(baselines.available())


def test_unknown_policy_and_bad_parameters_are_named():
    with pytest.raises(KeyError, match="nope"):
        baselines.make("nope")
    with pytest.raises(TypeError, match="where2comm"):
        baselines.make("where2comm", lamda=0.3)
    with pytest.raises(ValueError, match="type"):
        baselines.make("fixed_gate", type="sonar")
    with pytest.raises(ValueError, match="privileged"):
        baselines.make("oracle")


@pytest.mark.parametrize("name, params", list(policy_cases()))
def test_policy_actions_lie_in_the_action_space_for_every_agent(env, name, params):
    policy = baselines.make_for(env, name, **params)
    obs, _ = env.reset(seed=1, options={"episode": 0})
    for _ in range(3):
        actions = policy.act(obs)
        assert set(actions) == set(env.agents)
        for a, act in actions.items():
            assert env.action_space(a).contains(
                {"request": np.asarray(act["request"], dtype=np.int8), "regions": act["regions"]}
            ), (name, a)
            req = np.asarray(act["request"]).reshape(env.n_peers, env.n_types).astype(bool)
            assert not req[~obs[a]["peer_mask"].astype(bool)].any()  # nothing asked of a dead slot
            if name not in ("upper_bound",):
                peers_av = obs[a]["available"].reshape(env.n_peers + 1, env.n_types)[1:].astype(bool)
                assert not (req & ~peers_av).any(), (name, a)  # nothing asked that the peer lacks
        obs, _, _, _, info = env.step(actions)
        assert all(0 <= i["ap"] <= 1 for i in info.values())


def test_random_gate_is_seeded():
    env = hc.parallel_env("v2xr", **SMALL)
    obs, _ = env.reset(seed=0)
    a = baselines.make_for(env, "random_gate", seed=3).act(obs)
    b = baselines.make_for(env, "random_gate", seed=3).act(obs)
    c = baselines.make_for(env, "random_gate", seed=4).act(obs)
    assert all(np.array_equal(a[k]["request"], b[k]["request"]) for k in a)
    assert any(not np.array_equal(a[k]["request"], c[k]["request"]) for k in a)


def test_hydracollab_masks_send_features_where_both_are_confident_and_boxes_where_only_the_peer_is():
    from hydracollab_env.decision.masks import INTERMEDIATE, LATE, adaptive_masks, regions_from_masks

    ego = np.zeros((32, 128))
    peer = np.zeros((32, 128))
    ego[10:13, 20:23] = peer[10:13, 20:23] = 0.9  # seen by both
    peer[20:23, 80:83] = 0.9  # only the peer
    reg = regions_from_masks(*adaptive_masks(ego, peer, 0.5))
    assert reg[11, 21] == INTERMEDIATE and reg[21, 81] == LATE
    assert reg[0, 0] == 0 and (reg == INTERMEDIATE).sum() <= 9 + 4 and (reg == LATE).sum() <= 9 + 4


@pytest.mark.parametrize("name, params", list(policy_cases()))
def test_act_batch_equals_the_one_agent_api_on_every_agent_of_every_scene(name, params):
    cls = baselines.policy_class(name)
    if not hasattr(cls, "act_batch"):
        pytest.skip(f"{name}: no batch API (learned or privileged)")
    over = {**SMALL, "agents": {"per_agent_suites": {"cav_1": ["lidar"], "rsu_0": ["radar"]}}}
    venv = hc.vector_env("v2xr", num_envs=2, **over)
    obs, _ = venv.reset(seed=0, options={"episode": [0, 2]})
    policy = baselines.make(name, feature_types=tuple(venv.config.feature_types), **params)
    batch = policy.act_batch(obs)
    assert batch["request"].shape == (2, venv.n_agents, venv.n_peers * venv.n_types)
    policy.reset(0)
    for b in range(2):
        for k, a in enumerate(venv.possible_agents):
            one = policy.act({a: {key: v[b, k] for key, v in obs.items()}})[a]
            if name == "random_gate":  # draws per agent in order: only the shapes compare
                assert one["regions"].shape == batch["regions"][b, k].shape
                continue
            assert np.array_equal(np.asarray(one["request"]), batch["request"][b, k]), (name, b, a)
            assert np.array_equal(one["regions"], batch["regions"][b, k]), (name, b, a)


def test_channel_where2comm_backs_off_when_the_channel_is_full_and_is_where2comm_on_independent_links():
    from baselines import make_for
    from hydracollab_env.comm.geometry import feature_bytes
    from hydracollab_env.evaluation import evaluate

    env = hc.parallel_env("v2xr", **SMALL)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    plain = make_for(env, "where2comm").act(obs)
    aware = make_for(env, "channel_where2comm")
    assert aware.shared_channel_only
    for a in obs:  # no channel observation: Where2comm itself
        assert all(np.array_equal(plain[a][k], aware.act(obs)[a][k]) for k in ("request", "regions"))
    shared = hc.parallel_env("v2xr", channel={"mode": "shared", "rate_mbps": 1.0}, **SMALL)
    obs, _ = shared.reset(seed=0, options={"episode": 0})
    aware = make_for(shared, "channel_where2comm")
    cap, d_l = shared.config.channel.capacity_bytes, feature_bytes(shared.config)

    def asked(act):  # bytes each receiver asks for (its cells x the requested types' D_l)
        out = {}
        for a, x in act.items():
            req = x["request"].reshape(shared.n_peers, -1).astype(bool)
            out[a] = float(((x["regions"] == 2).sum(axis=(1, 2)) * (req * d_l).sum(axis=1)).sum())
        return out

    first = asked(aware.act(obs))
    assert all(b <= cap for b in first.values())
    for a in obs:
        obs[a]["channel"] = np.ones(1, dtype=np.float32)  # the previous frame filled the channel
    second = asked(aware.act(obs))
    assert all(b <= cap / 2 + 1e-9 for b in second.values()) and sum(second.values()) < sum(first.values())
    for a in obs:
        obs[a]["channel"] = np.zeros(1, dtype=np.float32)  # room again: the target grows by a tenth of a share
    assert all(b <= cap / 2 + 0.1 * cap / 5 + 1e-9 for b in asked(aware.act(obs)).values())
    # on a tight channel it asks for less than Where2comm and keeps within the capacity
    w2c = evaluate(shared, make_for(shared, "where2comm"), 2)
    cw = evaluate(shared, make_for(shared, "channel_where2comm"), 2)
    assert cw.bytes_per_frame < w2c.bytes_per_frame
    assert cw.air_bytes_per_frame <= cap + 1e-6
