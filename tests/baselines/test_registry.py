"""The registry: names point down to "module:Class" entry points, imported on first use."""

import subprocess
import sys

import pytest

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
