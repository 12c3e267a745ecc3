"""The Gymnasium views: registered ids, a single ego, make_vec over the batched core, a flat variant."""

import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from conftest import SMALL
from gymnasium.utils.env_checker import check_env

import hydracollab_env as hc
from hydracollab_env.decision import layout
from hydracollab_env.decision.actions import ActionError

ROOT = Path(__file__).resolve().parents[3]
TINY = {**SMALL, "episode": {"max_cycles": 5}}


@pytest.mark.parametrize("gid", list(hc.GYMNASIUM_IDS))
def test_every_preset_id_makes_an_ego_env_that_passes_gymnasiums_checker(gid):
    env = gymnasium.make(gid, **TINY)
    assert env.unwrapped.core.config.scenario == hc.GYMNASIUM_IDS[gid]
    check_env(env.unwrapped)
    flat = gymnasium.make(gid, flat=True, **TINY)
    check_env(flat.unwrapped)
    drawn = gymnasium.make(gid, render_mode="rgb_array", **TINY)
    check_env(drawn.unwrapped)  # its render check too (hardening IV, 11: it raised on every id)
    drawn.reset(seed=0)
    image = drawn.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.std() > 0
    assert isinstance(flat.observation_space, gymnasium.spaces.Box)
    assert isinstance(flat.action_space, gymnasium.spaces.MultiDiscrete)


@pytest.mark.slow
def test_an_id_is_found_in_a_fresh_interpreter_with_the_module_prefix():
    code = (
        "import gymnasium; env = gymnasium.make('hydracollab_env:hydracollab/UAV-v1', "
        "scene={'split': 'test', 'bank_episodes': {'train': 2, 'test': 3}}); "
        "obs, info = env.reset(seed=0); print(sorted(obs), env.unwrapped.ego)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "'peers'" in out.stdout and "uav_" in out.stdout


def run(env, seed: int, steps: int, actions: list) -> tuple:
    obs, info = env.reset(seed=seed)
    rewards, egos, firsts = [], [info["ego"]], [obs["own"].copy()]
    for k in range(steps):
        obs, r, term, trunc, info = env.step(actions[k])
        rewards.append(r)
        egos.append(info["ego"])
        if term or trunc:
            obs, info = env.reset()
            firsts.append(obs["own"].copy())
    return np.array(rewards), egos, firsts


def test_the_same_seed_gives_the_same_episode_and_the_ego_is_drawn_per_episode():
    env = gymnasium.make("hydracollab/V2XR-v1", **TINY)
    actions = [env.action_space.sample() for _ in range(15)]
    a, b = run(env, 4, 15, actions), run(env, 4, 15, actions)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert all(np.array_equal(x, y) for x, y in zip(a[2], b[2]))
    egos = {run(env, s, 1, actions)[1][0] for s in range(8)}
    assert len(egos) > 1  # drawn, not fixed
    fixed = gymnasium.make("hydracollab/V2XR-v1", ego="rsu_0", **TINY)
    assert {run(fixed, s, 1, actions)[1][0] for s in range(4)} == {4.0}


def test_the_egos_reward_and_info_are_its_row_of_the_core():
    env = gymnasium.make("hydracollab/V2XR-v1", ego="cav_2", **TINY).unwrapped
    env.reset(seed=1)
    act = env.action_space.sample()
    obs, r, _, _, info = env.step(act)
    core = env.core
    i = core.possible_agents.index("cav_2")
    det, gt, deliveries = core.last_by_agent(0)
    assert info["bytes"] == deliveries["cav_2"].bytes
    assert info["ego"] == i and np.isfinite(r)
    assert r == pytest.approx(info["reward_ap"] + info["reward_baseline"] + info["reward_bytes"])


def test_make_vec_is_the_batched_core_and_equals_single_envs_on_the_same_seeds():
    b, steps = 8, 12
    venv = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=b, **TINY)
    assert type(venv).__name__ == "EgoVectorEnv" and venv.unwrapped.core.num_envs == b
    singles = [gymnasium.make("hydracollab/V2XR-v1", **TINY) for _ in range(b)]
    acts = [venv.action_space.sample() for _ in range(steps)]
    obs, infos = venv.reset(seed=10)
    single_obs = [e.reset(seed=10 + k)[0] for k, e in enumerate(singles)]
    for k in range(b):
        assert np.array_equal(obs["peers"][k], single_obs[k]["peers"])
    for t in range(steps):
        obs, rewards, terms, truncs, infos = venv.step(acts[t])
        for k, e in enumerate(singles):
            one = {key: v[k] for key, v in acts[t].items()}
            o, r, term, trunc, info = e.step(one)
            assert r == rewards[k] and trunc == truncs[k] and info["ego"] == infos["ego"][k]
            if trunc:  # the vector env reset in the same step; the single one is reset by hand
                assert np.array_equal(infos["final_obs"][k]["own"], o["own"])
                o, _ = e.reset()
            assert np.array_equal(o["own"], obs["own"][k]) and np.array_equal(o["peers"], obs["peers"][k])
    assert truncs.dtype == bool and rewards.shape == (b,)


def test_the_flat_forms_map_one_to_one_onto_the_dict_forms():
    cfg = hc.make_config("v2xr")
    space, flat_space = layout.action_space(cfg), layout.flat_action_space(cfg)
    space.seed(0)
    flat_space.seed(0)
    for _ in range(5):
        act = space.sample()
        flat = layout.flatten_action(act)
        assert flat_space.contains(flat)
        back = layout.unflatten_action(flat, cfg)
        assert np.array_equal(back["request"], act["request"]) and np.array_equal(back["regions"], act["regions"])
        f = flat_space.sample()
        assert np.array_equal(layout.flatten_action(layout.unflatten_action(f, cfg)), f)
    batch = np.stack([flat_space.sample() for _ in range(3)])
    assert layout.unflatten_action(batch, cfg)["regions"].shape == (3, 4, 32, 128)
    with pytest.raises(ValueError, match="P T \\+ P H W"):
        layout.unflatten_action(np.zeros(7), cfg)
    p, t, h, w = layout.dims(cfg)
    assert flat_space.nvec.tolist() == [2] * (p * t) + [3] * (p * h * w)


def test_the_flat_env_is_the_dict_env_through_the_documented_layout():
    dict_env = gymnasium.make("hydracollab/V2XR-v1", **TINY).unwrapped
    flat_env = gymnasium.make("hydracollab/V2XR-v1", flat=True, **TINY).unwrapped
    obs, _ = dict_env.reset(seed=3)
    flat, _ = flat_env.reset(seed=3)
    cfg = dict_env.core.config
    assert np.array_equal(flat, layout.flatten_observation(obs, cfg))
    n_own = int(np.prod(obs["own"].shape))
    assert np.array_equal(flat[:n_own], obs["own"].ravel())  # own first, then peers, ...
    for _ in range(3):
        act = dict_env.action_space.sample()
        o, r, *_ = dict_env.step(act)
        f, rf, *_ = flat_env.step(layout.flatten_action(act))
        assert r == rf and np.array_equal(f, layout.flatten_observation(o, cfg))


def test_the_ego_envs_refuse_bad_arguments_by_name():
    with pytest.raises(ValueError, match="ego: expected None or one of"):
        gymnasium.make("hydracollab/V2XR-v1", ego="cav_9", **TINY)
    with pytest.raises(ValueError, match="reads ground truth"):
        gymnasium.make("hydracollab/V2XR-v1", others="oracle", **TINY)
    with pytest.raises(KeyError, match="where2com"):
        gymnasium.make("hydracollab/V2XR-v1", others="where2com", **TINY)
    env = gymnasium.make("hydracollab/V2XR-v1", **TINY).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())


def test_with_the_team_reward_the_ego_gets_the_scenes_team_reward():
    env = gymnasium.make("hydracollab/V2XR-v1", ego="cav_1", reward={"team": True}, **TINY).unwrapped
    env.reset(seed=2)
    _, r, _, _, info = env.step(env.action_space.sample())
    core = env.core
    det, gt, deliveries = core.last_by_agent(0)
    total = sum(d.bytes for d in deliveries.values())  # unicast: every receiver's bytes, each sent once
    cfg = core.config.reward
    assert info["reward_bytes"] == pytest.approx(-cfg.gamma * total / cfg.byte_scale)
    assert r == pytest.approx(info["reward_ap"] + info["reward_baseline"] + info["reward_bytes"])


def bad_actions(cfg, flat: bool) -> list:
    """(label, action) of issue 35 item 3's cases, each one cell off a valid all-zero action."""
    p, t, h, w = layout.dims(cfg)
    req, reg = np.zeros(p * t, dtype=np.int64), np.zeros((p, h, w), dtype=np.int64)
    if flat:
        base = np.concatenate([req, reg.reshape(-1)])
        out = []
        for label, value, dtype in (("256", 256, np.int64), ("-255", -255, np.int64), ("2.9", 2.9, np.float64)):
            a = base.astype(dtype)
            a[0] = value
            out.append((label, a))
        return out
    return [
        ("request 256", {"request": np.where(np.arange(p * t) == 0, 256, req), "regions": reg}),
        ("request -255", {"request": np.where(np.arange(p * t) == 0, -255, req), "regions": reg}),
        ("request 0.7", {"request": np.where(np.arange(p * t) == 0, 0.7, req), "regions": reg}),
        ("regions 1.9", {"request": req, "regions": np.where(reg == 0, 1.9, 0.0)}),
        ("request (4, 3)", {"request": req.reshape(p, t), "regions": reg}),
        ("an extra key", {"request": req, "regions": reg, "extra": np.zeros(3, dtype=np.int64)}),
        ("not a dict", [req, reg]),
    ]


@pytest.mark.parametrize("flat", [False, True])
def test_regression_the_ego_envs_check_an_action_before_any_cast_and_change_no_state(flat):
    """Issue 35 item 3: a flat request of 256 was cast to 0, -255 to 1, 2.9 to 2; a Dict request of 0.7 to 0,
    regions of 1.9 to 1, a (4, 3) request reshaped and an extra key ignored. Each is an ActionError now,
    as in parallel_env, and the env's next valid step is the step it would have been."""
    env = gymnasium.make("hydracollab/V2XR-v1", flat=flat, **TINY).unwrapped
    ref = gymnasium.make("hydracollab/V2XR-v1", flat=flat, **TINY).unwrapped
    env.reset(seed=3)
    ref.reset(seed=3)
    cfg = hc.make_config("v2xr")
    p, t, h, w = layout.dims(cfg)
    good = {"request": np.ones(p * t, dtype=np.int8), "regions": np.full((p, h, w), 2, dtype=np.int64)}
    good = layout.flatten_action(good) if flat else good
    for label, bad in bad_actions(cfg, flat):
        try:
            env.step(bad)
        except ActionError:
            continue
        pytest.fail(f"{label}: accepted")
    got, want = env.step(good), ref.step(good)
    assert got[1] == want[1] and got[4]["bytes"] == want[4]["bytes"]


def test_regression_a_non_bool_flat_a_foreign_scenario_and_none_seeds():
    """Issue 35 item 22: flat='no' was taken as True, scenario='uav' under the V2XR id silently built
    the uav preset, and make_vec's reset(seed=[None, None]) raised a raw TypeError."""
    with pytest.raises(ValueError, match="flat"):
        gymnasium.make("hydracollab/V2XR-v1", flat="no", **TINY)
    with pytest.raises(ValueError, match="UAV-v1"):
        gymnasium.make("hydracollab/V2XR-v1", scenario="uav", **TINY)
    with pytest.raises(ValueError, match="UAV-v2"):  # the same world version's id
        gymnasium.make("hydracollab/V2XR-v2", scenario="uav", **TINY)
    vec = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=2, **TINY)
    obs, _ = vec.reset(seed=[3, None])
    ref = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=2, **TINY)
    want, _ = ref.reset(seed=[3, 4])
    assert np.array_equal(obs["own"][0], want["own"][0])  # the seeded scene is the seeded scene


@pytest.mark.parametrize("gid", sorted(g for g in hc.GYMNASIUM_IDS if g.endswith("-v2")))
def test_a_v0_id_is_refused_naming_the_latest(gid):
    """0.2.0 bumped the ids (fidelity II moved every result), fidelity III added -v2: an old id names the
    latest one; the class's own name is v1's (an env built with version=2 names itself hydracollab_v2)."""
    old = gid.replace("-v2", "-v0")
    with pytest.raises(gymnasium.error.DeprecatedEnv, match=re.escape(gid)):
        gymnasium.make(old)
    assert hc.HydraCollabEnv.metadata["name"] == "hydracollab_v1"


def test_the_package_version_is_its_metadatas():
    from importlib.metadata import version

    assert hc.__version__ == version("hydracollab") and hc.__version__.startswith("0.2")


def test_a_batched_action_is_refused_where_an_unbatched_one_is_expected_and_changes_nothing():
    """Hardening IV, 12: the single env took a (1, P) action for its (P,) space, make_vec a (B, 1, P) one."""
    env, ref = (gymnasium.make("hydracollab/V2XR-v1", actions="options", **TINY) for _ in range(2))
    env.reset(seed=4)
    ref.reset(seed=4)
    p = env.action_space.shape[0]
    with pytest.raises(ActionError, match=r"expected options of shape \(4,\), got \(1, 4\)"):
        env.step(np.zeros((1, p), dtype=np.int64))
    got, want = env.step(np.zeros(p, dtype=np.int64)), ref.step(np.zeros(p, dtype=np.int64))
    assert got[1] == want[1] and all(np.array_equal(got[0][k], want[0][k]) for k in want[0])
    flat = gymnasium.make("hydracollab/V2XR-v1", flat=True, **TINY)
    flat.reset(seed=0)
    with pytest.raises(ActionError, match="flat action: expected shape"):
        flat.step(np.zeros((1,) + flat.action_space.shape, dtype=np.int64))
    venv = gymnasium.make_vec("hydracollab/V2XR-v1", num_envs=2, actions="options", **TINY)
    venv.reset(seed=0)
    with pytest.raises(ActionError, match=r"expected options of shape \(2, 4\), got \(2, 1, 4\)"):
        venv.step(np.zeros((2, 1, p), dtype=np.int64))
    venv.step(np.zeros((2, p), dtype=np.int64))


@pytest.mark.parametrize("flat", [1, 1.0, np.True_, 0, "obs", None])
def test_flat_is_true_false_or_action_and_nothing_that_only_compares_equal(flat):
    """Hardening IV, 12: ``flat=1``, ``1.0`` and ``np.True_`` behaved like ``flat="action"`` in the
    PettingZoo env and like True in Gymnasium."""
    with pytest.raises(ValueError, match="flat: expected one of"):
        hc.parallel_env("v2xr", flat=flat, **TINY)
    with pytest.raises(ValueError, match="flat: expected one of"):
        gymnasium.make("hydracollab/V2XR-v1", flat=flat, **TINY)
