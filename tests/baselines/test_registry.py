"""The registry: names point down to "module:Class" entry points, imported on first use."""

import subprocess
import sys

import pytest
from conftest import install_package

import baselines


def test_every_entry_point_loads_a_policy_class_of_its_name():
    for name in baselines.available():
        cls = baselines.policy_class(name)
        assert cls.name == name and callable(cls.act) and callable(cls.reset)
        module = baselines.ENTRY_POINTS[name].split(":")[0]
        assert cls.__module__ == module


def test_listing_policies_imports_none_of_them():
    code = (
        "import sys, baselines; names = baselines.available(); "
        "assert 'csa_gate' in names and 'where2comm' in names; "
        "loaded = [m for m in ('agents', 'agents.policy', 'torch', 'baselines.where2comm') if m in sys.modules]; "
        "assert not loaded, loaded"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


class MyRule(baselines.protocol.RulePolicy):
    def act_one(self, obs: dict) -> dict:  # pragma: no cover - never acts here
        raise NotImplementedError


def test_register_adds_a_users_policy_by_class_or_entry_point_and_refuses_a_taken_name():
    baselines.register("test_my_rule", MyRule)
    try:
        assert "test_my_rule" in baselines.available()
        assert isinstance(baselines.make("test_my_rule"), MyRule) and MyRule.name == "test_my_rule"
        baselines.register("test_my_rule", MyRule)  # the same again is fine
        with pytest.raises(ValueError, match="registered twice"):
            baselines.register("test_my_rule", "baselines.no_comm:NoComm")
        with pytest.raises(ValueError, match="registered twice"):
            baselines.register("where2comm", MyRule)
        with pytest.raises(ValueError, match="module:Class"):
            baselines.register("test_bad", "baselines.no_comm.NoComm")
        baselines.register("test_silent", "baselines.no_comm:NoComm")
        assert baselines.policy_class("test_silent") is baselines.policy_class("no_comm")
    finally:
        baselines._LOADED.pop("test_my_rule", None)
        baselines.ENTRY_POINTS.pop("test_silent", None)
        baselines._LOADED.pop("test_silent", None)


# --- bring your own policy (issue 26): module:Class in every script, plug-ins by entry point

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
TINY = ["--max-cycles", "4", "--bank-episodes", "2", "--episodes", "1"]
USER_POLICY = """
import numpy as np
from baselines.protocol import action


class AskLidar:
    name = "ask_lidar"

    def __init__(self, feature_types=("lidar", "radar", "lidar+radar")):
        self.lidar = tuple(feature_types).index("lidar")

    def reset(self, seed=None):
        pass

    def act(self, observations):
        out = {}
        for agent, obs in observations.items():
            p, t, h, w = obs["peers"].shape
            request = np.zeros((p, t), bool)
            request[:, self.lidar] = True
            out[agent] = action(request, np.ones((p, h, w), np.int64), obs["peer_mask"])
        return out
"""


def script(cwd, *args):
    env = dict(__import__("os").environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_a_mistyped_policy_is_an_error_naming_the_closest_before_any_work(tmp_path):
    with pytest.raises(baselines.UnknownPolicyError, match="did you mean 'where2comm'"):
        baselines.resolve("where2com")
    with pytest.raises(KeyError):  # what callers of policy_class caught before
        baselines.policy_class("where2com")
    out = tmp_path / "p"
    bad = script(tmp_path, str(ROOT / "scripts/pareto.py"), "--quick", "--policies", "where2com", "--out", str(out))
    assert bad.returncode != 0 and "did you mean 'where2comm'" in bad.stderr and "wrote" not in bad.stdout
    assert not out.exists()  # nothing written, not even run.json
    ev = script(tmp_path, str(ROOT / "scripts/evaluate.py"), "--policy", "no_sucH_policy")
    assert ev.returncode != 0 and "unknown policy 'no_sucH_policy'" in ev.stderr and "Traceback" not in ev.stderr
    missing = script(tmp_path, str(ROOT / "scripts/evaluate.py"), "--policy", "nomodule:Nope")
    assert missing.returncode != 0 and "cannot import module 'nomodule'" in missing.stderr


@pytest.mark.slow
def test_a_users_module_class_runs_in_evaluate_and_gets_its_own_row_in_pareto(tmp_path):
    (tmp_path / "mypol.py").write_text(USER_POLICY)
    ev = script(tmp_path, str(ROOT / "scripts/evaluate.py"), "--policy", "mypol:AskLidar", "--json", "--episodes", "1")
    assert ev.returncode == 0, ev.stderr[-2000:]
    res = __import__("json").loads(ev.stdout.strip().splitlines()[-1])
    assert res["selection"]["lidar"] == 1.0 and 0 < res["ap@0.7"] <= 1 and res["bytes_per_frame"] > 0
    out = tmp_path / "p"
    pa = script(tmp_path, str(ROOT / "scripts/pareto.py"), "--quick", "--policies", "no_comm,mypol:AskLidar",
                "--out", str(out), *TINY)  # fmt: skip
    assert pa.returncode == 0, pa.stderr[-2000:]
    rows = list(__import__("csv").DictReader((out / "results.csv").open()))
    assert [(r["policy"], r["param"]) for r in rows] == [("mypol:AskLidar", "-"), ("no_comm", "-")]
    assert "| mypol:AskLidar | - |" in (out / "tables.md").read_text() and (out / "pareto.png").stat().st_size > 0


@pytest.mark.slow
def test_an_installed_plugin_is_found_by_its_entry_point_without_a_register_call(tmp_path):
    site = install_package(
        tmp_path,
        "hc_plugin_demo",
        USER_POLICY,
        {"hydracollab.policies": {"ask_lidar_plugin": "hc_plugin_demo:AskLidar"}},
    )
    code = (
        "import baselines, hydracollab_env as hc; assert 'ask_lidar_plugin' in baselines.available(); "
        "env = hc.parallel_env('v2xr', scene={'split': 'test', 'bank_episodes': {'train': 2, 'test': 2}}, "
        "episode={'max_cycles': 3}); obs, _ = env.reset(seed=0); "
        "act = baselines.make_for(env, 'ask_lidar_plugin').act(obs); "
        "assert all(env.action_space(a).contains(act[a]) for a in env.agents); print('ok')"
    )
    env = dict(__import__("os").environ, PYTHONPATH=site)
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0 and "ok" in run.stdout, run.stderr[-2000:]


@pytest.mark.slow
def test_the_docs_own_policy_example_runs_as_written(tmp_path):
    text = (ROOT / "docs" / "policies.md").read_text()
    section = text[text.index("## Your own policy") :]
    code = section[section.index("```python") + len("```python") : section.index("```", section.index("```python") + 9)]
    (tmp_path / "mypol.py").write_text(code)
    block = section[section.index("```bash") + len("```bash") : section.rindex("```")]
    commands = [line.split("#")[0].split() for line in block.strip().splitlines()]
    ev, pa, grep = commands
    assert ev[:2] == ["python", "scripts/evaluate.py"] and pa[:2] == ["python", "scripts/pareto.py"]
    run = script(tmp_path, str(ROOT / ev[1]), *ev[2:], "--episodes", "1")
    assert run.returncode == 0 and "mypol:AskLidar" in run.stdout, run.stderr[-2000:]
    run = script(tmp_path, str(ROOT / pa[1]), *pa[2:], *TINY)
    assert run.returncode == 0, run.stderr[-2000:]
    table = (tmp_path / "out/mine/tables.md").read_text()
    assert grep[:2] == ["grep", "AskLidar"] and "| mypol:AskLidar | - |" in table
    assert (tmp_path / "out/mine/pareto.png").stat().st_size > 10_000


def test_regression_bad_policy_names_are_unknown_policy_errors_and_leave_no_trace(tmp_path, monkeypatch):
    """Issue 35 item 18: a module that raises on import, a relative '.mypol:X', a class that is no policy
    (argparse:Namespace, pathlib:Path) gave tracebacks or failed later on reset, failed names stayed in
    available(), a broken plug-in broke the default sweep, and 'mod:Cls.attr' entry points failed."""
    (tmp_path / "raises_on_import.py").write_text("raise RuntimeError('boom')\n")
    (tmp_path / "nested_policy.py").write_text(
        "from baselines.no_comm import NoComm\nclass Holder:\n    Inner = NoComm\n"
    )  # fmt: skip
    monkeypatch.chdir(tmp_path)
    before = baselines.available()
    for name, says in (
        ("raises_on_import:X", "RuntimeError: boom"),
        (".mypol:X", "cannot import"),
        ("argparse:Namespace", "not a policy"),
        ("pathlib:Path", "not a policy"),
        ("math:pi", "not a class"),
    ):
        with pytest.raises(baselines.UnknownPolicyError, match=says):
            baselines.policy_class(name)
    assert baselines.available() == before
    baselines.register("test_nested", "nested_policy:Holder.Inner")  # an entry point value the spec allows
    baselines.register("test_broken_plugin", "raises_on_import:X")
    try:
        assert baselines.policy_class("test_nested") is baselines.policy_class("no_comm")
        with pytest.raises(baselines.UnknownPolicyError, match="boom"):
            baselines.policy_class("test_broken_plugin")
        assert "test_broken_plugin" not in baselines.available()
        baselines.register("test_broken_plugin", "raises_on_import:X")
        sys.path.insert(0, str(ROOT / "scripts"))
        from pareto import sweep

        with pytest.warns(UserWarning, match="test_broken_plugin"):
            points = sweep(("lidar", "radar", "lidar+radar"), True, None)
        assert {"no_comm", "where2comm"} <= {n for n, _ in points}
    finally:
        for name in ("test_nested", "test_broken_plugin"):
            baselines.ENTRY_POINTS.pop(name, None)
            baselines._LOADED.pop(name, None)


class TakesNothing:
    """A user's policy whose ``__init__`` takes no parameters (make_for offered feature_types anyway)."""

    name = "takes_nothing"

    def __init__(self):
        self.made = True

    def reset(self, seed=None):
        pass

    def act(self, observations):
        return {}


def test_make_for_passes_only_what_a_policy_accepts_and_check_params_names_a_bad_one_before_any_env():
    """Hardening IV, 15: a policy whose __init__ takes no parameters was a raw TypeError; --param values were
    checked only once the bank had loaded."""
    import hydracollab_env as hc
    from agents.checkpoint import CheckpointError
    from hydracollab_env.scenarios import make_config

    baselines.register("takes_nothing", TakesNothing)
    try:
        env = hc.parallel_env("v2xr", scene={"split": "test", "bank_episodes": {"train": 2, "test": 2}})
        assert baselines.make_for(env, "takes_nothing").made
    finally:
        baselines._LOADED.pop("takes_nothing", None)
    cfg = make_config("v2xr")
    baselines.check_params(cfg, "where2comm", {"threshold": 0.3})  # a good one builds
    for params, err, match in [
        ({"threshold": "abc"}, TypeError, "threshold"),
        ({"nokey": 1}, TypeError, "nokey"),
        ({"threshold": 2.0}, ValueError, "expected"),
        ({"threshold": float("nan")}, ValueError, "expected"),
    ]:
        with pytest.raises(err, match=match):
            baselines.check_params(cfg, "where2comm", params)
    with pytest.raises(CheckpointError, match="no such file"):
        baselines.check_params(cfg, "csa_gate", {"checkpoint": "nope.pt"})
    with pytest.raises(TypeError, match="bad parameters"):
        baselines.check_params(cfg, "type_oracle", {"nokey": 1})  # privileged: bound to its signature only
