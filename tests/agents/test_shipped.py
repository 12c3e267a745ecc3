"""The shipped gates work right after install and keep the paper's claim on the test split."""

import numpy as np
import pytest

import baselines
import hydracollab_env as hc
from agents import checkpoint as ckpt
from hydracollab_env.decision import layout
from hydracollab_env.evaluation import evaluate
from hydracollab_env.scenarios import PRESETS

SHIPPED = ckpt.shipped_gates("v2xr")


@pytest.mark.parametrize("preset", PRESETS)
def test_every_preset_ships_a_gate_that_loads_and_records_how_it_was_made(preset):
    names = ckpt.shipped_gates(preset)
    assert names, f"no shipped gate under agents/checkpoints/{preset}"
    assert ckpt.default_gate(preset) in names
    cfg = hc.make_config(preset)
    dims = {
        "n_types": len(cfg.feature_types),
        "n_peers": layout.dims(cfg)[0],
        "height": cfg.bev.height,
        "width": cfg.bev.width,
        "top_k": cfg.gate_top_k,
    }
    for name in names:
        model, meta = ckpt.load(name, dims)
        assert meta["scenario"] == preset and meta["command"].startswith("python scripts/train.py")
        assert "seed" in meta and "test" in meta
        assert ckpt.resolve(name.replace(".pt", ".json")).is_file()
        assert ckpt.sidecar(name)["weights_sha256"] == ckpt.weights_digest(model.state_dict())  # checked on load


@pytest.mark.parametrize("preset", PRESETS)
def test_csa_gate_without_a_checkpoint_loads_the_presets_default_gate_and_acts(preset, small_overrides):
    env = hc.parallel_env(preset, **small_overrides)
    policy = baselines.make_for(env, "csa_gate")
    assert policy.checkpoint == ckpt.default_gate(preset) == f"checkpoints/{preset}/gamma_1.pt"
    explicit = baselines.make_for(env, "csa_gate", checkpoint=ckpt.default_gate(preset))
    obs, _ = env.reset(seed=0, options={"episode": 0})
    acts, again = policy.act(obs), explicit.act(obs)
    for agent, act in acts.items():
        assert env.action_space(agent).contains(act)
        assert all(np.array_equal(act[k], again[agent][k]) for k in act)


def test_a_checkpoint_that_is_neither_a_file_nor_shipped_names_itself():
    with pytest.raises(ckpt.CheckpointError, match="checkpoints/v2xr/nope.pt: no such file"):
        ckpt.load("checkpoints/v2xr/nope.pt")
    with pytest.raises(ckpt.CheckpointError, match="no default gate"):
        ckpt.default_gate("no_such_preset")


@pytest.mark.claims
def test_the_default_gate_reads_the_weather_and_beats_the_rules_within_a_point_of_the_best_fixed_gate():
    # v2xr's default conditions, 3 episodes (snow, fog, fog), adaptive masks for every gate. Measured
    # (issue 22's masks and trained fusion): the gate 0.518 at 19.6 kB, fixed lidar+radar 0.527 at 21.4 kB,
    # the rule 0.480, random 0.462; it asks lidar for 21 % of its live peers in snow, 8 % in fog. (The
    # whole split: the gate 0.705 at 23.1 kB against fixed lidar+radar 0.710 at 25.8 kB: the issue's
    # "above every same-cell rival" is missed.)
    env = hc.parallel_env("v2xr", scene={"mode": "replay", "split": "test"})
    fixed = [
        evaluate(env, baselines.make_for(env, "fixed_gate", type=t, cells="adaptive"), 3)
        for t in env.unwrapped.config.feature_types
    ]
    best = max(fixed, key=lambda r: r.ap[0.7])
    rivals = [evaluate(env, baselines.make_for(env, n, **p), 3) for n, p in (("random_gate", {"cells": "adaptive"}),
                                                                               ("hydracollab_rule", {}))]  # fmt: skip
    gate = evaluate(env, baselines.make_for(env, "csa_gate"), 3)
    assert gate.ap[0.7] >= best.ap[0.7] - 0.01 and gate.bytes_per_frame <= best.bytes_per_frame
    assert all(gate.ap[0.7] > r.ap[0.7] for r in rivals)
    options = gate.decisions["option"]
    assert sum(options.count(o) >= 0.1 * len(options) for o in set(options)) >= 2  # not a constant choice
    by_weather = gate.selection_by("weather")
    assert len(by_weather) >= 2
    lidar = [shares.get("lidar", 0.0) for shares in by_weather.values()]
    assert max(lidar) - min(lidar) >= 0.1  # its choice depends on the weather


def test_the_learned_gate_takes_where2comms_cells_for_the_ablation(small_overrides):
    from baselines.fixed_gate import gated_regions

    env = hc.parallel_env("v2xr", **small_overrides)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    adaptive = baselines.make_for(env, "csa_gate").act(obs)
    w2c = baselines.make_for(env, "csa_gate", cells="where2comm").act(obs)
    for a in env.possible_agents:
        assert np.array_equal(adaptive[a]["request"], w2c[a]["request"])  # the same choice of types
        req = np.asarray(w2c[a]["request"]).reshape(env.n_peers, env.n_types).astype(bool)
        want = gated_regions(obs[a], req, 0.3) * obs[a]["peer_mask"][:, None, None]
        assert np.array_equal(w2c[a]["regions"], want)
    with pytest.raises(ValueError, match="cells"):
        baselines.make_for(env, "csa_gate", cells="all")


def test_a_gate_trained_on_the_shared_channel_joins_only_shared_sweeps():
    from agents.policy import CSAGatePolicy

    plain = [p["checkpoint"] for p in CSAGatePolicy.pareto_points((), True, "v2xr")]
    shared = [p["checkpoint"] for p in CSAGatePolicy.pareto_points((), True, "v2xr", shared=True)]
    v1 = [n for n in SHIPPED if ckpt.load(n)[1].get("version", 1) == 1]
    team = [n for n in v1 if ckpt.load(n)[1].get("channel") == "shared"]
    assert team and not set(team) & set(plain) and set(shared) == set(v1)
    for name in team:
        meta = ckpt.load(name)[1]
        assert meta["team"] is True and "--team" in meta["command"]
        assert f"--rate-mbps {meta['rate_mbps']:g}" in meta["command"]


def test_a_gate_trained_in_world_version_2_joins_only_v2_sweeps():
    from agents.policy import CSAGatePolicy

    v2 = [n for n in SHIPPED if ckpt.load(n)[1].get("version", 1) == 2]
    assert v2, "no shipped v2 gate"
    swept = {p["checkpoint"] for p in CSAGatePolicy.pareto_points((), True, "v2xr", version=2)}
    assert swept == set(v2) and not swept & {p["checkpoint"] for p in CSAGatePolicy.pareto_points((), True, "v2xr")}
    for name in v2:
        gate, meta = ckpt.load(name)
        assert "version=2" in meta["command"] and gate.cfg.sensor_info == 22  # 2 sensors x (3 + 8 sectors)


def test_a_v2_gate_in_a_v1_env_is_refused_naming_the_version(small_overrides):
    v1 = hc.parallel_env("v2xr", **small_overrides)
    with pytest.raises(ckpt.CheckpointError, match="version=2"):
        baselines.make_for(v1, "csa_gate", checkpoint="checkpoints/v2xr/v2_gamma_1.pt")
    v2 = hc.parallel_env("v2xr", version=2, **small_overrides)
    obs, _ = v2.reset(seed=0, options={"episode": 0})
    acts = baselines.make_for(v2, "csa_gate", checkpoint="checkpoints/v2xr/v2_gamma_1.pt").act(obs)
    assert set(acts) == set(v2.agents)
    baselines.make_for(v2, "csa_gate")  # a v1 gate (reading no reports) still runs in a v2 env


@pytest.mark.parametrize("preset", PRESETS)
def test_every_shipped_gate_records_its_own_hash_so_an_altered_copy_without_a_sidecar_is_refused(preset, tmp_path):
    """Hardening IV, 8: the format-2 gates (v2xr/gamma_1.pt, the default, gamma_4, uav/gamma_1, ...) carried no
    hash of their own; a copy with one weight changed and no sidecar loaded and evaluated. They are
    re-saved in the current format (same weights: the sidecars' hashes, written at training, unchanged)."""
    import torch

    for name in ckpt.shipped_gates(preset):
        blob = ckpt.load_blob(name)
        assert blob["version"] == ckpt.VERSION and ckpt.is_digest(blob["weights_sha256"]), name
        copy = tmp_path / "copy.pt"  # no sidecar beside it
        state = {k: v.clone() for k, v in blob["state_dict"].items()}
        first = sorted(state)[0]
        state[first].view(-1)[0] += 1.0
        torch.save({**blob, "state_dict": state}, copy)
        with pytest.raises(ckpt.CheckpointError, match="weights differ from the content hash in the file"):
            ckpt.load(copy)
