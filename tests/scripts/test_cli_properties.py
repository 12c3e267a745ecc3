"""Property tests of every script's command line: random ``--set`` items over the config schema (valid,
out of range, wrong type, unknown key, nested, malformed) never give a traceback. Each either passes
the script's one argument gate (``check_args``) or is a usage error, exit 2, naming what it refused."""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env.config import ConfigError
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.scenarios import make_config

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
from cli import merge_overrides, parse_overrides  # noqa: E402

pytestmark = pytest.mark.slow  # >= 500 examples a script

#: each script's own flags for a cheap check (the gate is what is tested, not the defaults' cost)
SCRIPTS = {
    "bench": [],
    "evaluate": ["--policy", "no_comm"],
    "fuzz": [],
    "headroom_study": [],
    "link_table": [],
    "pareto": ["--quick"],
    "paper_tables": ["--quick", "--presets", "v2xr"],
    "train": [],
    "replay": ["--policy", "no_comm"],
    "transfer_study": ["--quick"],
    "credit_study": ["--quick"],
}
OUT_FLAG = {"bench": None, "evaluate": None, "fuzz": None, "train": "--out", "replay": "--out"}


def schema() -> dict:
    """section -> {key: default value} of the v2xr config, dict-valued fields' keys included as key.sub."""
    cfg = make_config("v2xr")
    out = {}
    for section in cfg.SECTIONS:
        keys = {}
        for f in dataclasses.fields(getattr(cfg, section)):
            value = getattr(getattr(cfg, section), f.name)
            if dataclasses.is_dataclass(value):
                for g in dataclasses.fields(value):
                    keys[f"{f.name}.{g.name}"] = getattr(value, g.name)
            elif isinstance(value, dict):
                keys[f.name] = value
                for k, v in value.items():
                    keys[f"{f.name}.{k}"] = v
            else:
                keys[f.name] = value
        out[section] = keys
    return out


SCHEMA = schema()
KEYS = [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys]

json_leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**40), max_value=10**40),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([0, 1, -1, 0.5, 2, 1e9, 1e300, -1e-300, "fog", "shared", "x", ""]),
    st.text(max_size=8),
)
json_value = st.recursive(
    json_leaf,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)


def near(default):
    """Values around a key's default: the same type scaled, negated, zeroed, or another type."""
    if isinstance(default, bool):
        return st.sampled_from([True, False, 0, 1, "true", None])
    if isinstance(default, (int, float)):
        return st.one_of(
            st.sampled_from([default, 0, -1, default * 2, default * 1000, -default, 1e308]),
            st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
            st.integers(min_value=-5, max_value=5000),
        )
    if isinstance(default, str):
        return st.one_of(st.just(default), st.text(max_size=6), st.sampled_from(["live", "replay", "shared", "types"]))
    return json_value


@st.composite
def set_item(draw) -> str:
    kind = draw(st.sampled_from(["known", "known", "known", "unknown", "malformed", "deep"]))
    if kind == "known":
        key = draw(st.sampled_from(KEYS))
        section, _, name = key.partition(".")
        value = draw(st.one_of(near(SCHEMA[section][name]), json_value))
        return f"{key}={json.dumps(value) if not isinstance(value, str) or draw(st.booleans()) else value}"
    if kind == "unknown":
        key = draw(st.sampled_from([*SCHEMA, "nosuch"])) + "." + draw(st.text("abcdefgh_.", min_size=1, max_size=12))
        return f"{key}={json.dumps(draw(json_value))}"
    if kind == "deep":
        depth = draw(st.integers(min_value=1, max_value=5000))
        return f"{draw(st.sampled_from(KEYS))}={'[' * depth}{']' * depth}"
    return draw(
        st.sampled_from(["scene", "=1", "scene.=1", ".weather=fog", "scene..weather=1", "a.b"]) | st.text(max_size=10)
    )


def check(script: str, items: list, out: Path) -> tuple[int, str]:
    """(exit code, stderr) of `script`'s check_args on its cheap flags plus `items`; 0 when it passes."""
    mod = importlib.import_module(script)
    argv = list(SCRIPTS[script])
    if OUT_FLAG.get(script, "--out"):
        argv += [OUT_FLAG.get(script, "--out"), str(out / ("x.gif" if script == "replay" else "run"))]
    for item in items:
        argv += ["--set", item]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            mod.check_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue()
    return 0, err.getvalue()


@pytest.mark.claims
@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_random_set_items_are_a_named_usage_error_or_pass_the_gate(script, tmp_path_factory):
    out = tmp_path_factory.mktemp(script)
    seen = {"passed": 0, "refused": 0}

    @settings(max_examples=500, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
    @given(items=st.lists(set_item(), min_size=1, max_size=3))
    def prop(items):
        code, err = check(script, items, out)
        assert code in (0, 2), (items, code, err[-800:])
        assert "Traceback" not in err, (items, err[-2000:])
        if code == 2:
            seen["refused"] += 1
            msg = err.strip().splitlines()[-1]
            assert ": error: " in msg, (items, err)
            try:  # the message names what it refused: the key of a config error, the item of a parse error
                parse_overrides(items)
            except ConfigError:
                return
            named = [i.partition("=")[0].strip() for i in items]
            assert any(k in msg or k.split(".")[0] in msg for k in named) or "config" in msg, (items, msg)
        else:
            seen["passed"] += 1

    prop()
    assert seen["refused"] + seen["passed"] >= 500, seen
    assert seen["refused"] > 50 and seen["passed"] > 5, seen  # both outcomes were exercised
    assert not any(out.iterdir()), "a check wrote into --out before any work"


RAN: list = []


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(items=st.lists(set_item(), min_size=1, max_size=2))
def test_a_config_that_passes_the_gate_runs_a_tiny_episode(items):
    """What passes the gate runs: an env on the merged config, reset and two random steps (live scenes,
    so a scene or sensor change needs no bank), with the invariants of every step."""
    try:
        over = parse_overrides(items)
        make_config("v2xr", **merge_overrides(over, TINY_LIVE))
    except ConfigError:
        return
    RAN.append(items)
    env = hc.parallel_env("v2xr", **merge_overrides(over, TINY_LIVE))
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    while env.agents:
        obs, rewards, _, _, infos = env.step(random_actions(env, rng))
        for agent, info in infos.items():
            assert 0.0 <= info["ap"] <= 1.0 and np.isfinite(rewards[agent])
            budget = env.config.comm.budget_bytes
            assert budget is None or info["bytes"] <= budget + 1e-6


TINY_LIVE = {"scene": {"mode": "live"}, "episode": {"max_cycles": 2}}


def test_the_tiny_episodes_ran_on_configs_that_passed():
    assert len(RAN) >= 10, RAN  # after the property above (file order): passing configs did run
