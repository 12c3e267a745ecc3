"""A frame's first-order value to the dataset AP (reward/dataset_value.py)."""

import dataclasses

import numpy as np
import pytest
from conftest import SMALL
from hypothesis import given, settings
from hypothesis import strategies as st

import hydracollab_env as hc
from hydracollab_env import make_config
from hydracollab_env.envs import dataset_pool
from hydracollab_env.reward.dataset_value import (
    box_values,
    frame_values,
    frame_values_reference,
    marginal_table,
    non_interpolated_ap,
)
from hydracollab_env.reward.metrics import voc_ap


def pool(rng, n_frames=400, per_frame=6, gt_per_frame=4):
    """A synthetic pool: scores, TP flags (true positives score higher on average), frame of each box."""
    n = n_frames * per_frame
    tp = rng.random(n) < 0.55
    scores = np.clip(rng.normal(np.where(tp, 0.7, 0.45), 0.15), 0.01, 0.99)
    return scores, tp, np.repeat(np.arange(n_frames), per_frame), n_frames * gt_per_frame


def test_the_mean_frame_value_over_the_pool_is_its_non_interpolated_ap_and_near_voc():
    rng = np.random.default_rng(0)
    scores, tp, frame, n_gt = pool(rng)
    table = marginal_table(scores, tp[:, None], n_gt, frame.max() + 1, (0.7,), "iou")
    values = box_values(scores, tp[:, None], table)
    per_frame = np.bincount(frame, weights=values)
    ap = non_interpolated_ap(scores, tp, n_gt)
    # in-pool each box also counts itself once among the TPs below: a 1 / N effect
    assert per_frame.mean() == pytest.approx(ap, rel=2e-2)
    assert ap == pytest.approx(voc_ap(scores, tp, n_gt), abs=0.02)


def test_swapping_one_frames_boxes_changes_the_dataset_ap_by_the_value_difference():
    rng = np.random.default_rng(1)
    scores, tp, frame, n_gt = pool(rng, n_frames=2000)
    n_frames = frame.max() + 1
    table = marginal_table(scores, tp[:, None], n_gt, n_frames, (0.7,), "iou")
    before = non_interpolated_ap(scores, tp, n_gt)
    for trial in range(20):
        f = trial * 37
        mine = frame == f
        new_s = rng.uniform(0.05, 0.95, 5)
        new_t = rng.random(5) < 0.5
        after = non_interpolated_ap(np.concatenate([scores[~mine], new_s]), np.concatenate([tp[~mine], new_t]), n_gt)
        predicted = (
            box_values(new_s, new_t[:, None], table).sum() - box_values(scores[mine], tp[mine, None], table).sum()
        )
        assert predicted / n_frames == pytest.approx(after - before, abs=2e-5 + 0.05 * abs(after - before))


def test_a_true_positive_is_worth_more_at_a_higher_score_and_a_false_positive_costs_more():
    rng = np.random.default_rng(2)
    scores, tp, frame, n_gt = pool(rng)
    table = marginal_table(scores, tp[:, None], n_gt, frame.max() + 1, (0.7,), "iou")
    grid = np.linspace(0.05, 0.95, 19)
    tp_v = box_values(grid, np.ones((19, 1), bool), table)
    fp_v = box_values(grid, np.zeros((19, 1), bool), table)
    assert (np.diff(tp_v) >= -1e-12).all() and (np.diff(fp_v) <= 1e-12).all()
    assert (fp_v <= 0).all() and (tp_v > 0).all()
    assert fp_v[0] == pytest.approx(0.0, abs=1e-3)  # below every pool box a false positive harms nobody
    # the value of nothing is nothing, whatever the frame's ground truth
    assert frame_values([np.zeros((0, 6))], [np.zeros((3, 5))], table)[0] == 0.0


@given(st.integers(0, 10_000), st.integers(1, 4))
@settings(max_examples=40, deadline=None)
def test_frame_values_match_their_plain_loop(seed, n_boxes):
    rng = np.random.default_rng(seed)
    scores, tp, frame, n_gt = pool(rng, n_frames=30)
    thresholds = (0.3, 0.5, 0.7)
    flags = np.stack([tp, tp & (rng.random(len(tp)) < 0.8), tp & (rng.random(len(tp)) < 0.5)], axis=1)
    table = marginal_table(scores, flags, n_gt, 30, thresholds, "iou")
    gt = np.array([[0.0, 0.0, 4.5, 1.9, 0.0], [10.0, 0.0, 4.5, 1.9, 0.0]])
    preds = []
    for _ in range(3):
        k = rng.integers(0, n_boxes + 1)
        b = np.zeros((k, 6))
        b[:, :2] = gt[rng.integers(0, 2, k), :2] + rng.normal(0, 0.4, (k, 2))
        b[:, 2:5] = [4.5, 1.9, 0.0]
        b[:, 5] = rng.uniform(0.05, 0.95, k)
        preds.append(b)
    got = frame_values(preds, [gt] * 3, table)
    assert np.allclose(got, frame_values_reference(preds, [gt] * 3, table), atol=1e-12)


def test_a_pool_without_ground_truth_is_refused():
    with pytest.raises(ValueError, match="n_gt"):
        marginal_table(np.array([0.5]), np.array([[False]]), 0, 1, (0.7,), "iou")


def _stepped(**reward):
    env = hc.parallel_env("v2xr", reward=reward, **SMALL)
    env.reset(seed=0, options={"episode": 1})
    rng = np.random.default_rng(0)
    out = []
    for _ in range(3):
        act = {}
        for a in env.agents:
            space = env.action_space(a)
            act[a] = {
                "request": rng.integers(0, 2, space["request"].shape),
                "regions": rng.integers(0, 3, space["regions"].shape),
            }
        _, rew, _, _, info = env.step(act)
        out.append(
            (
                rew,
                info,
                [env.last_detections[a] for a in env.possible_agents],
                [env.last_gt[a] for a in env.possible_agents],
            )
        )
    return env, out


def test_the_dataset_reward_scores_each_frame_by_its_value_and_keeps_the_per_frame_ap_in_info():
    frame_env, frame_steps = _stepped(option_credit=True)
    env, steps = _stepped(option_credit=True, ap_value="dataset")
    table = env.unwrapped.core.dataset_table
    assert table.thresholds == (env.unwrapped.config.reward.iou,) and table.n_frames > 0
    for (rew, info, det, gt), (_, finfo, fdet, _) in zip(steps, frame_steps):
        want = frame_values(det, gt, table)
        got = np.array([info[a]["reward_ap"] for a in env.possible_agents])
        assert np.allclose(got, want, atol=1e-12)
        # the detections, bytes and the reported per-frame AP are the frame world's: only the score moved
        for a, d, fd in zip(env.possible_agents, det, fdet):
            assert np.array_equal(d, fd) and info[a]["ap"] == finfo[a]["ap"] and info[a]["bytes"] == finfo[a]["bytes"]
            assert rew[a] == pytest.approx(info[a]["reward_ap"] + info[a]["reward_baseline"] + info[a]["reward_bytes"])
            gain = info[a]["option_gain"]
            assert (gain[:, -1] == 0).all() and np.isfinite(gain).all()
        assert not np.allclose(got, [finfo[a]["reward_ap"] for a in env.possible_agents])


def test_the_reference_pool_is_built_once_and_loaded_again(tmp_path):
    cfg = make_config("v2xr", scene={"cache_dir": str(tmp_path), "bank_episodes": {"train": 2, "test": 2}},
                      episode={"max_cycles": 4}, reward={"ap_value": "dataset"})  # fmt: skip
    dataset_pool._TABLES.clear()
    first = dataset_pool.dataset_table(cfg, progress=False)
    assert len(list(tmp_path.glob("*_pool_*.npz"))) == 1
    dataset_pool._TABLES.clear()
    again = dataset_pool.dataset_table(cfg, progress=False)
    assert np.array_equal(first.scores_asc, again.scores_asc) and first.n_gt == again.n_gt
    assert first.n_frames == 2 * 4 * 5  # every receiver-frame of the train split's episodes
    # the split a run evaluates does not matter: the pool is the train split's
    test_cfg = dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, split="test"))
    assert dataset_pool.pool_key(test_cfg) == dataset_pool.pool_key(cfg)
    assert dataset_pool.pool_key(make_config("v2xr", reward={"iou": 0.7})) != dataset_pool.pool_key(make_config("v2xr"))
