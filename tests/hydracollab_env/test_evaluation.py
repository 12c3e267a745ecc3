"""evaluate: pooled AP over receivers, and per agent the same AP as evaluating that agent alone."""

import numpy as np
import pytest
from conftest import SMALL

import baselines
import hydracollab_env as hc
from hydracollab_env.evaluation import evaluate


def test_per_agent_results_equal_an_evaluation_of_that_receiver_alone(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    policy = baselines.make_for(env, "where2comm", threshold=0.3)
    pooled = evaluate(env, policy, 2)
    assert list(pooled.per_agent) == env.possible_agents
    for agent in ("cav_0", "rsu_0"):
        alone = evaluate(env, policy, 2, receivers=[agent])
        assert pooled.per_agent[agent]["ap"] == alone.ap
        assert pooled.per_agent[agent]["bytes_per_frame"] == alone.bytes_per_frame
    mean_bytes = np.mean([r["bytes_per_frame"] for r in pooled.per_agent.values()])
    assert np.isclose(mean_bytes, pooled.bytes_per_frame)  # every agent has the same number of frames


def test_on_step_sees_every_frame_in_order(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    seen = []
    r = evaluate(env, baselines.make_for(env, "no_comm"), [0, 1], on_step=lambda e, k: seen.append((k, e.frame.index)))
    cycles = env.config.episode.max_cycles
    assert [k for k, _ in seen] == list(range(1, 2 * cycles + 1)) and r.frames == 2 * cycles
    assert [f for _, f in seen] == list(range(1, cycles + 1)) * 2  # the env has advanced to the next frame


def test_selection_by_context_counts_every_live_slot_decision_once(small_overrides):
    over = {**small_overrides, "scene": {**small_overrides["scene"], "weather": "mixed"}}
    env = hc.parallel_env("v2xr", **over)
    lidar = evaluate(env, baselines.make_for(env, "fixed_gate", type="lidar", cells="adaptive"), 2)
    d = lidar.decisions
    assert set(d) == {"weather", "receiver_kind", "peer_kind", "distance_band", "option"}
    assert len(d["option"]) == sum(1 for _ in d["weather"]) > 0
    for ctx in ("weather", "distance_band", "peer_kind", "receiver_kind"):
        assert all(shares == {"lidar": 1.0} for shares in lidar.selection_by(ctx).values())
    silent = evaluate(env, baselines.make_for(env, "no_comm"), 2)
    assert set(silent.decisions["option"]) == {"nothing"}
    rnd = evaluate(env, baselines.make_for(env, "random_gate", cells="adaptive"), 2)
    assert len(rnd.decisions["option"]) == len(d["option"])  # the same live slots, whatever the policy
    rates = rnd.selection  # the overall rates are the decisions' shares
    for t, share in rates.items():
        assert abs(share - rnd.decisions["option"].count(t) / len(rnd.decisions["option"])) < 1e-12


class _Malformed:
    """A policy whose action for the last agent is broken in one of several ways."""

    def __init__(self, how: str):
        self.how = how

    def reset(self, seed=None):
        pass

    def act(self, observations):
        out = {}
        for agent, obs in observations.items():
            p, t, h, w = obs["peers"].shape
            out[agent] = {"request": np.zeros(p * t, np.int8), "regions": np.zeros((p, h, w), np.int64)}
        last = list(observations)[-1]
        if self.how == "no request":
            del out[last]["request"]
        elif self.how == "short request":
            out[last]["request"] = out[last]["request"][:-1]
        elif self.how == "request (P, T + 1)":
            out[last]["request"] = np.zeros((p, t + 1), np.int8)
        elif self.how == "not a dict":
            out[last] = [1, 2]
        return out


@pytest.mark.parametrize("how", ["no request", "short request", "request (P, T + 1)", "not a dict"])
def test_regression_a_policys_malformed_action_is_the_envs_action_error_naming_the_agent(how):
    """Issue 35 item 19: evaluate's bookkeeping read the request before the env checked it, so a malformed
    action was a raw KeyError / ValueError / IndexError; it is the env's ActionError naming the agent."""
    from hydracollab_env.decision.actions import ActionError

    env = hc.parallel_env("v2xr", **SMALL)
    with pytest.raises(ActionError, match=env.possible_agents[-1]):
        evaluate(env, _Malformed(how), 1)
