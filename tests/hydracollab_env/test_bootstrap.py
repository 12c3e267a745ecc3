"""The paired bootstrap: a draw's AP is the AP of the drawn episodes concatenated, draws keep their
strata, and on synthetic cases with a known answer the intervals and verdicts say what is true."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import baselines
import hydracollab_env as hc
from hydracollab_env.bootstrap import (
    MAX_DRAWS,
    EpisodeFrames,
    PairedBootstrap,
    draws,
    fmt_interval,
    interval,
    joint_verdict,
    resampled_ap_reference,
    resampled_means,
    stratified,
    verdict,
)
from hydracollab_env.config import WEATHERS
from hydracollab_env.evaluation import evaluate
from hydracollab_env.reward.metrics import voc_ap


def synthetic(rng, n_episodes: int, frames_per_episode: int = 3, hit: float = 0.6, strata=None) -> EpisodeFrames:
    """Random pooled frames: each frame a few predictions of distinct random scores, each a hit with
    probability `hit` at every threshold (loosest threshold hit most)."""
    scores, tp, pred_ep, frame_ep, gt, n_bytes = [], [], [], [], [], []
    for e in range(n_episodes):
        for _ in range(frames_per_episode):
            n = int(rng.integers(0, 6))
            s = np.sort(rng.random(n))[::-1]
            u = rng.random(n)
            t = np.stack([u < hit + 0.2, u < hit, u < hit - 0.2], axis=1)
            scores.append(s)
            tp.append(t)
            pred_ep += [e] * n
            frame_ep.append(e)
            gt.append(int(t[:, 0].sum()) + int(rng.integers(0, 3)))
            n_bytes.append(float(rng.integers(0, 5000)))
    return EpisodeFrames(
        scores=np.concatenate(scores),
        tp=np.concatenate(tp).astype(bool),
        pred_episode=np.array(pred_ep, dtype=np.int64),
        frame_episode=np.array(frame_ep, dtype=np.int64),
        frame_gt=np.array(gt, dtype=np.int64),
        frame_bytes=np.array(n_bytes),
        strata=tuple(strata) if strata is not None else ("clear",) * n_episodes,
    )


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 7))
def test_a_draws_ap_is_the_ap_of_the_drawn_episodes_concatenated(seed, n_episodes):
    rng = np.random.default_rng(seed)
    f = synthetic(rng, n_episodes)
    counts = np.vstack([np.ones(n_episodes, dtype=int), rng.integers(0, 4, size=(5, n_episodes))])
    got = f.aps(counts)
    for b in range(len(counts)):
        want = resampled_ap_reference(f, counts[b])
        np.testing.assert_allclose(got[b], want, rtol=0, atol=1e-12, equal_nan=True)


def test_all_ones_is_the_pooled_ap_and_mean_bytes():
    f = synthetic(np.random.default_rng(3), 6)
    ones = np.ones((1, 6))
    for k in range(3):
        assert abs(f.aps(ones)[0, k] - voc_ap(f.scores, f.tp[:, k], int(f.frame_gt.sum()))) < 1e-12
    assert abs(f.bytes_per_frame(ones)[0] - f.frame_bytes.mean()) < 1e-9


def test_a_draw_with_no_ground_truth_is_nan_and_left_out_of_the_interval():
    f = synthetic(np.random.default_rng(1), 2)
    f = EpisodeFrames(**{**f.__dict__, "frame_gt": np.where(f.frame_episode == 0, 0, f.frame_gt)})
    ap = f.aps(np.array([[1, 0], [0, 1]]))
    assert np.isnan(ap[0]).all() and np.isfinite(ap[1]).all()
    assert interval(np.array([np.nan, 0.5, 0.5])) == (0.5, 0.5)
    assert all(np.isnan(interval(np.array([np.nan]))))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from(["clear", "rain", "fog"]), min_size=1, max_size=12), st.integers(1, 50))
def test_draws_keep_each_strata_size_and_are_reproducible(strata, n):
    c = draws(tuple(strata), n, seed=7)
    assert c.shape == (n, len(strata)) and (c >= 0).all()
    assert (c.sum(axis=1) == len(strata)).all()
    if stratified(tuple(strata)):
        for s in set(strata):
            mine = [e for e, x in enumerate(strata) if x == s]
            assert (c[:, mine].sum(axis=1) == len(mine)).all()
    np.testing.assert_array_equal(c, draws(tuple(strata), n, seed=7))


def test_a_stratum_of_one_episode_resamples_over_all_episodes():
    strata = ("clear", "clear", "fog")
    assert not stratified(strata)
    c = draws(strata, 2000, seed=0)
    assert (c[:, 2] != 1).any()  # fog is drawn 0 or several times, not pinned to 1
    assert stratified(("clear", "fog", "clear", "fog")) and not stratified(("clear",) * 4)


def test_identical_methods_have_a_zero_interval_and_tie():
    f = synthetic(np.random.default_rng(5), 8)
    boot = PairedBootstrap(n_draws=200)
    a, b = boot.samples(f), boot.samples(f)
    lo, hi = boot.interval(a["ap@0.7"] - b["ap@0.7"])
    assert lo == hi == 0.0
    assert verdict(lo, hi) == "tie"


def test_a_method_better_on_every_episode_holds_and_its_reverse_fails():
    rng = np.random.default_rng(0)
    worse = synthetic(rng, 8, frames_per_episode=4)
    better = EpisodeFrames(**{**worse.__dict__, "tp": np.ones_like(worse.tp)})  # every prediction a hit
    boot = PairedBootstrap(n_draws=300)
    d = boot.samples(better)["ap@0.7"] - boot.samples(worse)["ap@0.7"]
    assert (d > 0).all()
    assert verdict(*boot.interval(d)) == "holds"
    assert verdict(*boot.interval(-d)) == "fails"


def test_paired_draws_remove_the_shared_episode_spread():
    """Two methods whose bytes differ by a constant on every frame: the paired interval of the
    difference is that constant, though each method's own interval is wide."""
    f = synthetic(np.random.default_rng(2), 10, frames_per_episode=5)
    g = EpisodeFrames(**{**f.__dict__, "frame_bytes": f.frame_bytes + 100.0})
    boot = PairedBootstrap(n_draws=500)
    da = boot.samples(g)["bytes_per_frame"] - boot.samples(f)["bytes_per_frame"]
    lo, hi = boot.interval(da)
    assert abs(lo - 100.0) < 1e-9 and abs(hi - 100.0) < 1e-9
    own = boot.interval(boot.samples(f)["bytes_per_frame"])
    assert own[1] - own[0] > 100.0


def test_the_interval_of_a_mean_covers_the_true_mean_about_95_percent_of_the_time():
    """Known answer: episodes' bytes drawn from a normal of mean 1000; the percentile interval of the
    mean bytes covers 1000 in ~95 % of 300 independent experiments (binomial 2-sigma band)."""
    rng = np.random.default_rng(11)
    boot = PairedBootstrap(n_draws=400)
    covered = 0
    n_exp, n_ep = 300, 40
    for _ in range(n_exp):
        x = rng.normal(1000.0, 200.0, size=n_ep)
        f = EpisodeFrames(
            scores=np.zeros(0), tp=np.zeros((0, 3), dtype=bool), pred_episode=np.zeros(0, dtype=np.int64),
            frame_episode=np.arange(n_ep), frame_gt=np.ones(n_ep, dtype=np.int64), frame_bytes=x,
            strata=("clear",) * n_ep,
        )  # fmt: skip
        lo, hi = boot.interval(boot.samples(f)["bytes_per_frame"])
        covered += lo <= 1000.0 <= hi
    share = covered / n_exp
    assert 0.90 <= share <= 0.98, share


@pytest.mark.parametrize(
    ("lo", "hi", "threshold", "want"),
    [(0.001, 0.01, 0.0, "holds"), (-0.01, -0.001, 0.0, "fails"), (-0.001, 0.01, 0.0, "tie"),
     (-0.004, 0.01, -0.005, "holds"), (-0.02, -0.006, -0.005, "fails"), (float("nan"), float("nan"), 0.0, "tie")],
)  # fmt: skip
def test_verdicts_read_the_interval_against_the_threshold(lo, hi, threshold, want):
    assert verdict(lo, hi, threshold) == want


def test_a_joint_claim_holds_only_if_every_part_holds():
    assert joint_verdict(["holds", "holds"]) == "holds"
    assert joint_verdict(["holds", "tie"]) == "tie"
    assert joint_verdict(["tie", "fails", "holds"]) == "fails"
    assert joint_verdict([]) == "tie"


def test_save_and_load_round_trip_and_bad_shapes_are_named(tmp_path):
    f = synthetic(np.random.default_rng(4), 3, strata=("clear", "fog", "fog"))
    f.save(tmp_path / "f.npz")
    g = EpisodeFrames.load(tmp_path / "f.npz")
    for k, v in f.__dict__.items():
        np.testing.assert_array_equal(np.asarray(getattr(g, k)), np.asarray(v))
    bad = EpisodeFrames(**{**f.__dict__, "tp": f.tp[:, :2]})
    with pytest.raises(ValueError, match="EpisodeFrames.tp: expected shape"):
        bad.validate()
    with pytest.raises(ValueError, match="pred_episode: expected episodes in"):
        EpisodeFrames(**{**f.__dict__, "pred_episode": f.pred_episode + 5}).validate()
    with pytest.raises(ValueError, match="n_draws"):
        PairedBootstrap(n_draws=0)


def test_an_evaluations_frames_give_its_ap_and_bytes(small_overrides):
    env = hc.parallel_env("v2xr", **small_overrides)
    r = evaluate(env, baselines.make_for(env, "where2comm", threshold=0.3), 3)
    f = r.episode_frames
    assert f.n_episodes == 3 and len(f.frame_episode) == r.agent_frames
    named = f.named(np.ones((1, 3)))
    for name, v in r.named.items():
        assert abs(named[name][0] - v) < 1e-12
    assert abs(f.bytes_per_frame(np.ones((1, 3)))[0] - r.bytes_per_frame) < 1e-6
    assert len(f.strata) == 3 and set(f.strata) <= set(WEATHERS)


def test_the_first_episodes_are_the_frames_of_those_episodes_alone():
    f = synthetic(np.random.default_rng(9), 6, strata=("clear", "fog") * 3)
    g = f.first(4)
    assert g.n_episodes == 4 and g.strata == f.strata[:4]
    counts = np.array([[1, 2, 0, 1, 0, 0]])
    np.testing.assert_allclose(g.aps(counts[:, :4]), f.aps(counts), atol=1e-12)
    np.testing.assert_allclose(g.bytes_per_frame(counts[:, :4]), f.bytes_per_frame(counts), atol=1e-9)
    with pytest.raises(ValueError, match="first"):
        f.first(7)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 12))
def test_a_draws_mean_is_the_mean_of_the_drawn_episodes_listed_out(seed, n_episodes):
    """resampled_means against a loop: each draw's mean is the plain mean of its episodes, each repeated
    as often as it was drawn."""
    rng = np.random.default_rng(seed)
    values = rng.normal(size=n_episodes)
    counts = draws(("clear",) * n_episodes, n_draws=20, seed=seed)
    got = resampled_means(values, counts)
    for d in range(len(counts)):
        listed = np.repeat(values, counts[d])
        assert got[d] == pytest.approx(listed.mean(), abs=1e-12)
    assert np.allclose(resampled_means(values, np.ones((1, n_episodes), dtype=np.int64)), values.mean())
    with pytest.raises(ValueError, match="resampled_means"):
        resampled_means(values[:-1] if n_episodes > 1 else np.zeros(2), counts)


def test_one_episode_gives_no_interval_and_no_firm_verdict_with_a_warning():
    """Hardening IV, 7: one episode printed zero-width intervals ([0.177, 0.177]) and firm verdicts."""
    one, other = (synthetic(np.random.default_rng(s), 1) for s in (1, 2))
    boot = PairedBootstrap(n_draws=200)
    with pytest.warns(UserWarning, match="no spread to resample"):
        a = boot.samples(one)
    b = boot.samples(other)
    assert np.isnan(a["ap@0.7"]).all() and np.isnan(b["bytes_per_frame"]).all()
    lo, hi = boot.interval(a["ap@0.7"] - b["ap@0.7"])
    assert fmt_interval(lo, hi) == "-" and verdict(lo, hi) == "tie"
    # raw draws of one episode (a per-episode statistic) get no interval from that bootstrap either
    assert boot.interval(resampled_means(np.array([0.4]), boot.counts(one.strata))) == (
        pytest.approx(float("nan"), nan_ok=True),
        pytest.approx(float("nan"), nan_ok=True),
    )
    two = synthetic(np.random.default_rng(3), 2)
    fresh = PairedBootstrap(n_draws=200)
    lo2, hi2 = fresh.interval(fresh.samples(two)["ap@0.7"])
    assert np.isfinite(lo2) and np.isfinite(hi2) and lo2 <= hi2


@pytest.mark.parametrize(
    ("lo", "hi"), [(0.1, float("nan")), (float("nan"), -0.1), (float("inf"), float("inf")), (-float("inf"), 0.2)]
)
def test_a_verdict_on_an_undefined_end_is_a_tie(lo, hi):
    assert verdict(lo, hi) == "tie"


def test_an_inverted_interval_level_or_draw_count_is_refused():
    with pytest.raises(ValueError, match="inverted"):
        verdict(1.0, -1.0)
    for level in (-1, 0, 1, 1.5, True, float("nan")):
        with pytest.raises(ValueError, match="level"):
            interval(np.arange(10.0), level=level)
        with pytest.raises(ValueError, match="level"):
            PairedBootstrap(level=level)
    for n in (True, False, 0, -3, 2.0, MAX_DRAWS + 1, "100"):
        with pytest.raises(ValueError, match="n_draws"):
            PairedBootstrap(n_draws=n)
        with pytest.raises(ValueError, match="n_draws"):
            draws(("clear",) * 3, n)
    assert PairedBootstrap(n_draws=np.int64(50)).n_draws == 50


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    field=st.sampled_from(["empty", "nan_score", "inf_bytes", "negative_bytes", "negative_gt", "tp_over_gt"]),
)
def test_frames_that_cannot_be_an_evaluation_fail_validate_by_name(seed, field):
    """Hardening IV, 7: empty frames, NaN scores, negative counts and more true positives than ground truth
    all passed ``validate()``."""
    rng = np.random.default_rng(seed)
    f = synthetic(rng, 3, hit=0.9)
    f.validate()
    d = dict(f.__dict__)
    if field == "empty":
        d.update(frame_episode=d["frame_episode"][:0], frame_gt=d["frame_gt"][:0], frame_bytes=d["frame_bytes"][:0],
                 scores=d["scores"][:0], tp=d["tp"][:0], pred_episode=d["pred_episode"][:0])  # fmt: skip
        match = "at least|>= 1 frame"
    elif field == "nan_score":
        if not len(d["scores"]):
            return
        d["scores"] = d["scores"].copy()
        d["scores"][rng.integers(len(d["scores"]))] = np.nan
        match = "scores: expected finite"
    elif field == "inf_bytes":
        d["frame_bytes"] = d["frame_bytes"].copy()
        d["frame_bytes"][rng.integers(len(d["frame_bytes"]))] = np.inf
        match = "frame_bytes: expected finite"
    elif field == "negative_bytes":
        d["frame_bytes"] = d["frame_bytes"].copy()
        d["frame_bytes"][rng.integers(len(d["frame_bytes"]))] = -1.0
        match = "negative"
    elif field == "negative_gt":
        d["frame_gt"] = d["frame_gt"].copy()
        d["frame_gt"][rng.integers(len(d["frame_gt"]))] = -1
        match = "negative"
    else:
        if not d["tp"].any():
            return
        d["frame_gt"] = np.zeros_like(d["frame_gt"])
        match = "more than its"
    with pytest.raises(ValueError, match=match):
        EpisodeFrames(**d).validate()
