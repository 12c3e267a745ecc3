"""The receiver's fusion is a plug-in: ``comm.fusion = "module:Class"`` names a user's Fusion subclass,
which every exchange (the frame's and the credit's rows) runs through; the built-ins are two of them."""

from __future__ import annotations

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env import ConfigError
from hydracollab_env.comm.fusion import BUILT_IN_FUSIONS, Fusion, MaxFusion, fusion_of
from hydracollab_env.decision.actions import random_actions
from hydracollab_env.envs.dataset_pool import pool_key

SMALL = {"scene": {"split": "test", "bank_episodes": {"train": 2, "test": 2}}, "episode": {"max_cycles": 3}}
USER = """
import numpy as np
from hydracollab_env.comm.fusion import Fusion

class Same(Fusion):
    calls = 0

    def decode(self, cs, grids, config):
        type(self).calls += 1
        return super().decode(cs, grids, config)

class Blind(Fusion):
    def decode(self, cs, grids, config):
        return [np.zeros((0, 6)) for _ in grids]  # no intermediate detections: own and late boxes only
"""


@pytest.fixture(autouse=True)
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_fusion.py").write_text(USER)
    monkeypatch.chdir(tmp_path)


def run(fusion: str, n: int = 3, **over) -> list:
    env = hc.parallel_env("v2xr", **SMALL, comm={"fusion": fusion}, **over)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    return [env.step(random_actions(env, rng))[1:] for _ in range(n)]


def test_the_built_in_fusions_are_fusion_objects_named_by_the_config():
    assert isinstance(BUILT_IN_FUSIONS["max"], MaxFusion) and type(BUILT_IN_FUSIONS["sum"]) is Fusion
    assert fusion_of(hc.make_config("v2xr", comm={"fusion": "max"})) is BUILT_IN_FUSIONS["max"]


def test_a_users_fusion_that_changes_nothing_gives_the_built_in_outcomes_and_is_the_one_called():
    same = run("my_fusion:Same", reward={"option_credit": True})
    import my_fusion  # imported by the plug-in loader, from the current folder

    assert my_fusion.Same.calls > 3  # every step's exchange and the credit's rows decode through it
    assert repr(same) == repr(run("sum", reward={"option_credit": True}))


def test_a_users_fusion_shapes_the_detections_the_agents_are_scored_on():
    blind, plain = run("my_fusion:Blind"), run("sum")
    n_det = [[i["n_det"] for i in infos.values()] for _, _, _, infos in blind]
    plain_det = [[i["n_det"] for i in infos.values()] for _, _, _, infos in plain]
    assert n_det != plain_det
    for (*_, a), (*_, b) in zip(blind, plain):  # stage 1 is the same: only what the receivers made of it moves
        assert [i["bytes_inter"] for i in a.values()] == [j["bytes_inter"] for j in b.values()]


@pytest.mark.parametrize(
    "name, error, says",
    [
        ("json:loads", ConfigError, "comm.fusion 'json:loads': expected a subclass of comm.fusion.Fusion"),
        ("no_such_fusion:X", ConfigError, "comm.fusion 'no_such_fusion:X': cannot import"),
        ("mean", ConfigError, "comm.fusion: expected 'sum', 'max' or a user's 'module:Class'"),
    ],
)
def test_a_fusion_that_is_not_one_is_a_config_error_at_construction(name, error, says):
    with pytest.raises(error, match=says):
        hc.parallel_env("v2xr", **SMALL, comm={"fusion": name})


def test_the_dataset_pool_keys_a_users_fusion_code_and_not_the_built_ins():
    plain, max_out = hc.make_config("v2xr", version=2), hc.make_config("v2xr", version=2, comm={"fusion": "max"})
    user = hc.make_config("v2xr", version=2, comm={"fusion": "my_fusion:Blind"})
    other = hc.make_config("v2xr", version=2, comm={"fusion": "my_fusion:Same"})
    assert len({pool_key(plain), pool_key(max_out), pool_key(user), pool_key(other)}) == 4
