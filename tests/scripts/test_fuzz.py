"""The fuzzer finds broken invariants, and finds none in the env."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import hydracollab_env as hc

pytestmark = pytest.mark.slow  # the slow tier (python -m pytest -m slow): script runs, claims, install

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def fuzz():
    if str(ROOT / "scripts") not in sys.path:  # fuzz.py imports its sibling cli.py, as a script does
        sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("fuzz", ROOT / "scripts" / "fuzz.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_invariant_checker_flags_a_doctored_step(fuzz, small_overrides):
    env = hc.parallel_env("v2xr", **{**small_overrides, "comm": {"budget_bytes": 1000.0}})
    env.reset(seed=0, options={"episode": 0})
    rng = np.random.default_rng(0)
    obs, rew, _, _, info = env.step({a: fuzz.valid_action(env, a, "everything", rng) for a in env.agents})
    assert fuzz.violations(env, obs, rew, info) == []
    agent = env.possible_agents[0]
    bad = {a: dict(v) for a, v in info.items()}
    bad[agent].update(bytes=2000.0, bytes_inter=2000.0, bytes_requested=2000.0, comm_log2=np.log2(2000.0))
    assert any("over the budget" in v for v in fuzz.violations(env, obs, rew, bad))
    bad[agent]["ap"] = 1.5
    assert any("AP outside" in v for v in fuzz.violations(env, obs, rew, bad))


@pytest.mark.claims
@pytest.mark.slow
def test_a_short_fuzz_over_presets_modes_budgets_and_action_kinds_breaks_nothing(fuzz):
    res = fuzz.run(400, seed=1, presets=("v2xr", "v2x_radar", "uav"), progress=False)
    assert 400 <= res["steps"] <= 410 and res["invalid_refused"] > 40 and res["batched_steps"] >= 30
    assert all(n > 0 for n in res["by_link"].values()), res["by_link"]  # every medium and link effect ran
    assert res["violations"] == 0, res["violation_examples"]


def test_the_channel_invariants_flag_a_doctored_scene(fuzz):
    # issue 23: the fuzzer never set the channel or a link effect; its scene checks must be able to fail
    cfg = hc.make_config("v2xr", channel={"mode": "shared", "rate_mbps": 0.1, "multicast": False})
    cap = cfg.channel.capacity_bytes
    ok = [{"bytes": 100.0, "bytes_lost": 25.0, "air_bytes": 125.0, "channel_load": 250.0 / cap}] * 2
    assert fuzz.scene_violations(cfg, ok) == []
    over = [dict(i, air_bytes=cap, channel_load=2.0) for i in ok]
    assert any("over the capacity" in v for v in fuzz.scene_violations(cfg, over))
    assert any(
        "differ from the bytes received" in v for v in fuzz.scene_violations(cfg, [dict(ok[0], air_bytes=0.0)] + ok[1:])
    )
    assert any("channel_load" in v for v in fuzz.scene_violations(cfg, [dict(i, channel_load=0.5) for i in ok]))
    mc = hc.make_config("v2xr", channel={"mode": "shared", "rate_mbps": 0.1}, comm={"budget_bytes": 110.0})
    assert any("over the budget" in v for v in fuzz.scene_violations(mc, ok))  # 100 received + 25 lost > 110
    assert any("multicast air bytes" in v for v in fuzz.scene_violations(mc, [dict(i, air_bytes=200.0) for i in ok]))


def test_regression_the_fuzz_grid_reaches_every_cell_link_and_kind():
    """Issue 35 item 9: 36 cells and 15 links share a factor of 3, so `n % len` of each ran 180 of the 540
    (cell, link) pairs. The grid order reaches every pair in one pass and every triple in a whole grid."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import itertools

    from fuzz import BUDGETS, INVALID_KINDS, LINKS, VALID_KINDS, grid_point

    n_cells, n_links, n_kinds = 3 * 2 * len(BUDGETS), len(LINKS), len(VALID_KINDS) + len(INVALID_KINDS)
    pairs = {grid_point(n, n_cells, n_links, n_kinds)[:2] for n in range(n_cells * n_links)}
    assert pairs == set(itertools.product(range(n_cells), range(n_links)))
    whole = n_cells * n_links * n_kinds
    triples = [grid_point(n, n_cells, n_links, n_kinds) for n in range(whole)]
    assert len(set(triples)) == whole  # each exactly once
    kinds_first_pass = {grid_point(n, n_cells, n_links, n_kinds)[2] for n in range(n_cells * n_links)}
    assert kinds_first_pass == set(range(n_kinds))  # the kinds mix from the start
    assert {grid_point(n, n_cells, n_links, n_kinds)[1] for n in range(n_links)} == set(range(n_links))  # and links
