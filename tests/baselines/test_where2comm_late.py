import numpy as np
import pytest
from conftest import SMALL

import baselines
import hydracollab_env as hc
from hydracollab_env.decision.layout import peer_mask
from hydracollab_env.decision.masks import INTERMEDIATE, LATE, NOTHING


@pytest.fixture(scope="module")
def obs_env():
    env = hc.parallel_env("v2xr", **SMALL)
    obs, _ = env.reset(seed=0, options={"episode": 0})
    return env, obs


def hand_made(obs: dict, peak: float) -> dict:
    """One agent's observation with every peer map zero but a 4x4 patch of slot 0 at `peak`."""
    out = {k: np.array(v) for k, v in obs.items()}
    out["peers"] = np.zeros_like(out["peers"])
    out["peers"][0, :, 10:14, 20:24] = peak
    return out


def test_the_confident_patch_goes_as_features_and_every_other_cell_of_a_live_slot_as_boxes(obs_env):
    env, obs = obs_env
    agent = env.agents[0]
    one = hand_made(obs[agent], 0.9)
    live = peer_mask(one)
    reg = baselines.make_for(env, "where2comm_late", threshold=0.5).act({agent: one})[agent]["regions"]
    assert (reg[0, 11:13, 21:23] == INTERMEDIATE).all()  # the smoothed patch keeps its centre
    assert (reg[0] == INTERMEDIATE).sum() <= 16  # and nothing outside it
    for p in range(len(live)):
        if live[p]:
            assert set(np.unique(reg[p])) <= {INTERMEDIATE, LATE} and (reg[p] == LATE).sum() > 0
        else:
            assert (reg[p] == NOTHING).all()


def test_a_higher_lambda_moves_cells_from_features_to_boxes(obs_env):
    env, obs = obs_env
    agent = env.agents[0]
    one = hand_made(obs[agent], 0.55)
    low = baselines.make_for(env, "where2comm_late", threshold=0.3).act({agent: one})[agent]["regions"]
    high = baselines.make_for(env, "where2comm_late", threshold=0.8).act({agent: one})[agent]["regions"]
    assert (low[0] == INTERMEDIATE).sum() > 0 and (high[0] == INTERMEDIATE).sum() == 0
    assert ((high == LATE) | (low != LATE)).all()  # every late cell at 0.3 is still late at 0.8


def test_it_is_where2comms_features_plus_late_boxes_on_real_frames(obs_env):
    env, obs = obs_env
    for lam in (0.3, 0.55):
        plain = baselines.make_for(env, "where2comm", threshold=lam).act(obs)
        late = baselines.make_for(env, "where2comm_late", threshold=lam).act(obs)
        for a in obs:
            live = peer_mask(obs[a])[:, None, None]
            assert np.array_equal(late[a]["request"], plain[a]["request"])
            want = np.where(plain[a]["regions"] == INTERMEDIATE, INTERMEDIATE, np.where(live, LATE, NOTHING))
            assert np.array_equal(late[a]["regions"], want), (a, lam)


def test_its_sweep_starts_at_where2comms_default_and_refuses_a_lambda_outside_0_1():
    quick = baselines.policy_class("where2comm_late").pareto_points(("lidar",), True)
    assert quick[0] == {"threshold": 0.3} and all(0.3 <= p["threshold"] < 1 for p in quick)
    with pytest.raises(ValueError, match="where2comm_late threshold"):
        baselines.make("where2comm_late", threshold=1.5)
