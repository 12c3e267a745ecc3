"""A user's reward term (``reward.terms``) joins the step reward and its info, the team's mean and the
option and peer credit; one the credit cannot count, or that is no function of the documented
quantities, is refused naming its key."""

from __future__ import annotations

import numpy as np
import pytest

import hydracollab_env as hc
from hydracollab_env import ConfigError
from hydracollab_env.decision.actions import random_actions

SMALL = {"scene": {"split": "test", "bank_episodes": {"train": 2, "test": 2}}, "episode": {"max_cycles": 3}}
TERMS = """
import numpy as np

def detected_bonus(n_det, bytes_late):
    return 0.5 * (n_det > 0) - 1e-6 * bytes_late

def doubled(reward_ap):
    return reward_ap

def uses_air(air_bytes):
    return -air_bytes

def frame_only(frame):
    return np.zeros(3)  # (3,) broadcasts to no (B, A) of these scenes

not_a_function = 3

def unknown(speed):
    return speed
"""


@pytest.fixture(autouse=True)
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_terms.py").write_text(TERMS)
    monkeypatch.chdir(tmp_path)


def steps(terms: dict | None = None, n: int = 2, **over) -> list:
    reward = {**over.pop("reward", {}), "terms": terms or {}}
    env = hc.parallel_env("v2xr", **SMALL, **over, reward=reward)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    return [env.step(random_actions(env, rng)) for _ in range(n)]


def test_a_users_term_adds_its_info_key_and_to_the_reward_after_the_built_in_terms():
    for _, rewards, _, _, infos in steps({"bonus": "my_terms:detected_bonus"}):
        for agent, info in infos.items():
            assert info["reward_bonus"] == 0.5 * (info["n_det"] > 0) - 1e-6 * info["bytes_late"]
            built_in = 0.0 + info["reward_ap"] + info["reward_baseline"] + info["reward_bytes"]
            assert rewards[agent] == pytest.approx(built_in + info["reward_bonus"], abs=1e-12)
    plain = steps()
    with_term = steps({"bonus": "my_terms:detected_bonus"})
    for (*_, i0), (*_, i1) in zip(plain, with_term):
        assert all(i0[a]["ap"] == i1[a]["ap"] and i0[a]["bytes"] == i1[a]["bytes"] for a in i0)  # the same frames
        assert "reward_bonus" not in i0[next(iter(i0))]


def test_a_team_gets_the_scenes_mean_of_a_users_term():
    for _, _, _, _, infos in steps({"bonus": "my_terms:detected_bonus"}, reward={"team": True}):
        own = [0.5 * (i["n_det"] > 0) - 1e-6 * i["bytes_late"] for i in infos.values()]
        assert all(i["reward_bonus"] == pytest.approx(np.mean(own), abs=1e-12) for i in infos.values())


@pytest.mark.parametrize("credit", ["option_credit", "peer_credit"])
def test_the_credit_counts_a_term_of_reward_ap_in_every_counterfactual_row(credit):
    key = {"option_credit": "option_gain", "peer_credit": "peer_gain"}[credit]
    plain = steps(n=2, reward={credit: True})
    twice = steps({"again": "my_terms:doubled"}, n=2, reward={credit: True})  # reward_ap + reward_ap: gains x 2
    for (*_, i0), (*_, i1) in zip(plain, twice):
        for agent in i0:
            assert np.array_equal(i1[agent][key], 2.0 * i0[agent][key])
            assert i1[agent]["reward_again"] == i1[agent]["reward_ap"]


@pytest.mark.parametrize(
    "terms, over, says",
    [
        ({"b": "my_terms:detected_bonus"}, {"reward": {"option_credit": True}}, r"reward.terms.b: reads \['n_det'"),
        ({"air": "my_terms:uses_air"}, {}, "reward.terms.air: reads air_bytes / channel_load: needs channel.mode"),
        ({"x": "my_terms:not_a_function"}, {}, "reward.terms.x: 'my_terms:not_a_function' is not a function"),
        ({"x": "my_terms:unknown"}, {}, r"reward.terms.x: .* it takes \['speed'\]"),
        ({"x": "my_terms"}, {}, "reward.terms.x: expected 'module:function'"),
        ({"x": "no_such_terms:f"}, {}, "reward.terms.x: cannot import module"),
        ({"ap": "my_terms:doubled"}, {}, "reward.terms: a term's name must be an identifier other than ap"),
        ({"x": 3}, {}, "reward.terms.x: expected 'module:function'"),
    ],
)
def test_a_term_that_cannot_be_used_is_a_config_error_naming_it(terms, over, says):
    with pytest.raises(ConfigError, match=says):
        hc.parallel_env("v2xr", **SMALL, **{**over, "reward": {**over.get("reward", {}), "terms": terms}})


def test_a_term_of_the_wrong_shape_fails_naming_it():
    with pytest.raises(ValueError, match="reward term reward_f: returned shape"):
        steps({"f": "my_terms:frame_only"}, n=1)
