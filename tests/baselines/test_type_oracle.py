"""type_oracle: privileged, and per receiver-frame at least as good as every fixed gate on the adaptive masks."""

import numpy as np
import pytest

import baselines
import hydracollab_env as hc


def test_type_oracle_is_privileged_and_beats_every_fixed_gate_with_the_same_cells(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    with pytest.raises(ValueError, match="privileged"):
        baselines.make("type_oracle")
    oracle = baselines.make_for(env, "type_oracle", gamma=1.0)
    assert oracle.privileged
    gates = [baselines.make_for(env, "fixed_gate", type=t, cells="adaptive") for t in env.config.feature_types]
    obs, _ = env.reset(seed=0, options={"episode": 0})
    wins = 0
    for _ in range(3):
        acts = oracle.act(obs)
        fixed = [g.act(obs) for g in gates]
        for i, a in enumerate(env.possible_agents):
            p, t = env.n_peers, env.n_types
            mine = oracle.objective(i, obs[a], np.asarray(acts[a]["request"]).reshape(p, t).astype(bool))[0]
            theirs = [
                oracle.objective(i, obs[a], np.asarray(f[a]["request"]).reshape(p, t).astype(bool))[0] for f in fixed
            ]
            assert mine >= max(theirs) - 1e-12, (a, mine, theirs)
            wins += mine > max(theirs) + 1e-9
            assert env.action_space(a).contains(acts[a])
        obs, *_ = env.step(acts)
    assert wins > 0  # the per-frame choice matters somewhere, or the ceiling would equal a fixed gate


def test_fixed_and_random_gates_take_the_adaptive_cells_on_request(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    obs, _ = env.reset(seed=0, options={"episode": 1})
    from hydracollab_env.decision.masks import adaptive_regions

    gate = baselines.make_for(env, "fixed_gate", type="lidar+radar", cells="adaptive")
    for a, act in gate.act(obs).items():
        req = np.asarray(act["request"]).reshape(env.n_peers, env.n_types).astype(bool)
        want = adaptive_regions(obs[a], req, 0.3) * obs[a]["peer_mask"][:, None, None]
        assert np.array_equal(act["regions"], want)
    with pytest.raises(ValueError, match="cells"):
        baselines.make_for(env, "random_gate", cells="everywhere")
