import sys
from pathlib import Path

import numpy as np
import pytest

import baselines
import hydracollab_env as hc
from baselines.joint_oracle import CANDIDATES, candidate_label

ROOT = Path(__file__).resolve().parents[2]
SHARED = {
    "scene": {"split": "test", "bank_episodes": {"train": 2, "test": 3}},
    "episode": {"max_cycles": 4},
    "channel": {"mode": "shared", "rate_mbps": 3.0},
}


@pytest.fixture(scope="module")
def env():
    return hc.parallel_env("v2xr", **SHARED)


def episode_ap(env, policy, episode: int) -> float:
    """The env's own per-frame AP at reward.iou (info["ap"]) summed over the episode's receivers and frames."""
    policy.reset(0)
    obs, _ = env.reset(seed=0, options={"episode": episode})
    total = 0.0
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs))
        total += sum(info["ap"] for info in infos.values())
    return total


def test_the_joint_ceiling_is_at_least_every_candidate_rule_on_every_episode(env):
    """The env's own scoring of the oracle's actions: per episode >= the best candidate rule (it can
    choose the rule), so its objective is the env's frame AP through the same shared channel."""
    oracle = baselines.make_for(env, "joint_oracle", iou=env.config.reward.iou)
    for ep in range(3):
        got = episode_ap(env, oracle, ep)
        rules = [episode_ap(env, baselines.make_for(env, n, **p), ep) for n, p in CANDIDATES]
        assert got >= max(rules) - 1e-9, (ep, got, max(rules), candidate_label(int(np.argmax(rules))))


def test_its_choice_is_a_candidate_per_receiver_and_its_actions_are_that_rules(env):
    oracle = baselines.make_for(env, "joint_oracle")
    obs, _ = env.reset(seed=0, options={"episode": 1})
    acts = oracle.act(obs)
    assert oracle.choice.shape == (len(env.possible_agents),)
    assert ((0 <= oracle.choice) & (oracle.choice < len(CANDIDATES))).all()
    for i, a in enumerate(env.possible_agents):
        name, params = CANDIDATES[oracle.choice[i]]
        want = baselines.make_for(env, name, **params).act(obs)[a]
        for key in ("request", "regions"):
            assert np.array_equal(acts[a][key], want[key]), (a, key)
    req, reg = oracle.scene_actions(obs)
    pick = np.arange(len(oracle.choice))
    assert oracle.objective(req[oracle.choice, pick], reg[oracle.choice, pick]) == pytest.approx(oracle.best)


def test_it_is_privileged_and_refuses_to_run_without_the_env_or_with_a_negative_gamma(env):
    assert baselines.policy_class("joint_oracle").privileged
    with pytest.raises(ValueError, match="privileged"):
        baselines.make("joint_oracle")
    with pytest.raises(ValueError, match="gamma"):
        baselines.make_for(env, "joint_oracle", gamma=-1.0)


def test_its_choices_replayed_on_the_same_draw_score_what_it_scored(env):
    sys.path.insert(0, str(ROOT / "scripts"))
    from joint_ceiling import Recording, Replayed

    from hydracollab_env.evaluation import evaluate

    recorder = Recording(baselines.make_for(env, "joint_oracle"))
    live = evaluate(env, recorder, 2)
    again = evaluate(env, Replayed(baselines.make_for(env, "joint_oracle"), recorder.table), 2)
    assert again.ap == live.ap and again.bytes_per_frame == live.bytes_per_frame
