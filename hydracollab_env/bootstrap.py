"""Paired bootstrap over test episodes: an interval for every AP, bytes and difference.

Methods are compared on the same replayed episodes, so their differences are paired: one
draw resamples the episodes with replacement (within each weather where the preset draws
it), every method's dataset-level AP is recomputed from the pooled frames of that draw, and
the statistic (an AP, a difference, a margin over a front) is read per draw. The interval is
the 2.5th to 97.5th percentile of the draws (Efron & Tibshirani, *An Introduction to the
Bootstrap*, 1993, ch. 13: the percentile interval).

A draw is counts (E,) over the E episodes; an episode drawn twice counts its frames twice,
so a draw's AP is the AP of the concatenated frames (held equal to that reference,
:func:`resampled_ap_reference`, where no two different predictions share a score).
"""

from __future__ import annotations

import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from .atomic import atomic_write
from .reward.metrics import metric_names, thresholds_of, voc_ap

N_DRAWS = 1000  # resamples, unless --bootstrap N says otherwise
#: the most resamples a script takes (--bootstrap): 1000 give a 95 % interval's ends to within ~0.1 of the
#: draws' spread; a draw holds (E,) counts and each method's (K,) APs, so 100,000 draws of 32 episodes
#: stay within ~30 MB a method
MAX_DRAWS = 100_000
MIN_EPISODES = 2  # fewer episodes than this have no spread to resample: no interval, no firm verdict
SEED = 0  # the draws' seed: the same episodes draw the same resamples in every script
LEVEL = 0.95  # the interval's coverage


@dataclass(frozen=True)
class EpisodeFrames:
    """What the bootstrap needs of one evaluation: its pooled receiver-frames and their episodes.

    N predictions over F receiver-frames of E episodes, K AP thresholds."""

    scores: np.ndarray  # (N,) float64: every prediction's score, frames in the order pooled
    tp: np.ndarray  # (N, K) bool: matched at each threshold
    pred_episode: np.ndarray  # (N,) int64: the episode (0..E-1) of each prediction
    frame_episode: np.ndarray  # (F,) int64: the episode of each receiver-frame
    frame_gt: np.ndarray  # (F,) int64: ground-truth boxes per receiver-frame
    frame_bytes: np.ndarray  # (F,) float64: delivered bytes per receiver-frame
    strata: tuple  # (E,) str: each episode's stratum (its weather)
    metric: str = "iou"  # "iou" | "distance": the thresholds are ``thresholds_of(metric)``

    @property
    def n_episodes(self) -> int:
        return len(self.strata)

    def validate(self) -> None:
        """Shapes, episode indices, finite scores and bytes, ground-truth counts >= 0, and no episode with
        more true positives at a threshold than it has ground truth; else a ValueError naming the field."""
        n, k, f, e = len(self.scores), len(thresholds_of(self.metric)), len(self.frame_episode), len(self.strata)
        if e < 1 or f < 1:
            raise ValueError(f"EpisodeFrames: expected >= 1 episode and >= 1 frame, got {e} episodes, {f} frames")
        for name, arr, shape in (
            ("tp", self.tp, (n, k)),
            ("pred_episode", self.pred_episode, (n,)),
            ("frame_gt", self.frame_gt, (f,)),
            ("frame_bytes", self.frame_bytes, (f,)),
        ):
            if arr.shape != shape:
                raise ValueError(f"EpisodeFrames.{name}: expected shape {shape}, got {arr.shape}")
        for name, arr in (("pred_episode", self.pred_episode), ("frame_episode", self.frame_episode)):
            if len(arr) and (arr.min() < 0 or arr.max() >= e):
                raise ValueError(f"EpisodeFrames.{name}: expected episodes in [0, {e}), got {arr.min()}..{arr.max()}")
        for name, arr in (("scores", self.scores), ("frame_bytes", self.frame_bytes)):
            if not np.isfinite(arr).all():
                raise ValueError(
                    f"EpisodeFrames.{name}: expected finite values, got {int((~np.isfinite(arr)).sum())} not"
                )
        if (self.frame_bytes < 0).any() or (self.frame_gt < 0).any():
            raise ValueError("EpisodeFrames.frame_bytes / frame_gt: expected values >= 0, got a negative one")
        gt = np.bincount(self.frame_episode, weights=self.frame_gt, minlength=e)
        tp = np.stack([np.bincount(self.pred_episode, weights=self.tp[:, j], minlength=e) for j in range(k)], axis=1)
        over = np.nonzero((tp > gt[:, None]).any(axis=1))[0]
        if len(over):
            ep = int(over[0])
            raise ValueError(
                f"EpisodeFrames.tp: episode {ep} has {int(tp[ep].max())} true positives at a threshold, "
                f"more than its {int(gt[ep])} ground-truth boxes"
            )

    def save(self, path: Path) -> None:
        """Written atomically (npz)."""
        with atomic_write(Path(path), suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(
                    f, scores=self.scores, tp=self.tp, pred_episode=self.pred_episode,
                    frame_episode=self.frame_episode, frame_gt=self.frame_gt, frame_bytes=self.frame_bytes,
                    strata=np.array(self.strata, dtype=str), metric=np.array(self.metric),
                )  # fmt: skip

    @classmethod
    def load(cls, path: Path) -> EpisodeFrames:
        """The frames :meth:`save` wrote at `path`, validated; anything else there (truncated, random, a
        zip of other arrays, a pickle) is a ValueError naming the file (no pickle is ever loaded)."""
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                out = cls(
                    scores=z["scores"].astype(np.float64), tp=z["tp"].astype(bool),
                    pred_episode=z["pred_episode"].astype(np.int64),
                    frame_episode=z["frame_episode"].astype(np.int64), frame_gt=z["frame_gt"].astype(np.int64),
                    frame_bytes=z["frame_bytes"].astype(np.float64), strata=tuple(str(s) for s in z["strata"]),
                    metric=str(z["metric"]),
                )  # fmt: skip
            out.validate()
        except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not the pooled frames of an evaluation ({type(exc).__name__}: {exc})") from None
        return out

    def first(self, n: int) -> EpisodeFrames:
        """The frames of the first `n` episodes only (e.g. a smaller test split's)."""
        if not 1 <= n <= self.n_episodes:
            raise ValueError(f"EpisodeFrames.first: expected 1 <= n <= {self.n_episodes}, got {n}")
        p, f = self.pred_episode < n, self.frame_episode < n
        return EpisodeFrames(
            scores=self.scores[p], tp=self.tp[p], pred_episode=self.pred_episode[p],
            frame_episode=self.frame_episode[f], frame_gt=self.frame_gt[f], frame_bytes=self.frame_bytes[f],
            strata=self.strata[:n], metric=self.metric,
        )  # fmt: skip

    def aps(self, counts: np.ndarray) -> np.ndarray:
        """(B, K) dataset-level AP per draw (counts (B, E)); NaN where a draw holds no ground truth."""
        counts = np.asarray(counts, dtype=np.float64).reshape(-1, self.n_episodes)
        order = np.argsort(-self.scores, kind="stable")  # voc_ap's order of the pooled predictions
        gt_per_episode = np.bincount(self.frame_episode, weights=self.frame_gt, minlength=self.n_episodes)
        return _weighted_aps(self.tp[order], self.pred_episode[order], counts, counts @ gt_per_episode)

    def named(self, counts: np.ndarray) -> dict:
        """{AP column name (``metric_names``): (B,) per draw}, the distance mAP the mean of its thresholds."""
        ap = self.aps(counts)
        names = metric_names(self.metric)
        out = {n: ap[:, k] for k, n in enumerate(names[: ap.shape[1]])}
        if self.metric == "distance":
            out["map"] = ap.mean(axis=1)
        return out

    def bytes_per_frame(self, counts: np.ndarray) -> np.ndarray:
        """(B,) mean delivered bytes per receiver-frame per draw."""
        counts = np.asarray(counts, dtype=np.float64).reshape(-1, self.n_episodes)
        w = counts[:, self.frame_episode]  # (B, F)
        return (w @ self.frame_bytes) / np.maximum(w.sum(axis=1), 1e-12)


@numba.njit(cache=True)
def _weighted_aps(tp: np.ndarray, episode: np.ndarray, counts: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """VOC all-points AP (as :func:`~hydracollab_env.reward.metrics.voc_ap`) of predictions in falling
    score order (tp (N, K), episode (N,)) weighted by each draw's episode counts (B, E), against n_gt (B,)."""
    n, k_thr = tp.shape
    n_draws = counts.shape[0]
    out = np.empty((n_draws, k_thr))
    rec = np.empty(n)
    prec = np.empty(n)
    for b in range(n_draws):
        for k in range(k_thr):
            if n_gt[b] <= 0:
                out[b, k] = np.nan
                continue
            ctp = 0.0
            cfp = 0.0
            for i in range(n):
                w = counts[b, episode[i]]
                if tp[i, k]:
                    ctp += w
                else:
                    cfp += w
                rec[i] = ctp / n_gt[b]
                prec[i] = ctp / max(ctp + cfp, 1e-12)
            area = 0.0
            envelope = 0.0
            for i in range(n - 1, -1, -1):
                envelope = max(envelope, prec[i])
                before = rec[i - 1] if i > 0 else 0.0
                area += (rec[i] - before) * envelope
            out[b, k] = area
    return out


def resampled_ap_reference(frames: EpisodeFrames, counts: np.ndarray) -> np.ndarray:
    """Plain reference of one draw (counts (E,)): the episodes' predictions concatenated as often as
    drawn, scored with ``voc_ap`` -> (K,)."""
    scores, tp, n_gt = [], [], 0
    for e, c in enumerate(np.asarray(counts, dtype=int)):
        mine = frames.pred_episode == e
        for _ in range(c):
            scores.append(frames.scores[mine])
            tp.append(frames.tp[mine])
            n_gt += int(frames.frame_gt[frames.frame_episode == e].sum())
    s = np.concatenate(scores) if scores else np.zeros(0)
    t = np.concatenate(tp) if tp else np.zeros((0, frames.tp.shape[1]), dtype=bool)
    return np.array([voc_ap(s, t[:, k], n_gt) for k in range(t.shape[1])])


def draws(strata: tuple, n_draws: int = N_DRAWS, seed: int = SEED) -> np.ndarray:
    """(n_draws, E) episode counts: each draw resamples the E episodes with replacement, within each
    stratum (its size kept) where every stratum holds >= 2 episodes, else over all of them (a stratum of
    one episode has no spread to resample). The same strata and seed give the same draws."""
    check_draws(n_draws)
    strata = tuple(strata)
    n = len(strata)
    groups = [np.array([e for e, s in enumerate(strata) if s == name]) for name in sorted(set(strata))]
    if not stratified(strata):
        groups = [np.arange(n)]
    rng = np.random.default_rng(seed)
    counts = np.zeros((n_draws, n), dtype=np.int64)
    rows = np.arange(n_draws)[:, None]
    for g in groups:
        picked = g[rng.integers(0, len(g), size=(n_draws, len(g)))]
        np.add.at(counts, (np.broadcast_to(rows, picked.shape), picked), 1)
    return counts


def check_draws(n_draws) -> int:
    """`n_draws` if it is an int in [1, :data:`MAX_DRAWS`] (not a bool), else a ValueError."""
    if isinstance(n_draws, (bool, np.bool_)) or not isinstance(n_draws, (int, np.integer)):
        raise ValueError(f"bootstrap n_draws: expected an int, got {n_draws!r} ({type(n_draws).__name__})")
    if not 1 <= n_draws <= MAX_DRAWS:
        raise ValueError(f"bootstrap n_draws: expected 1 <= n <= {MAX_DRAWS} (MAX_DRAWS), got {n_draws}")
    return int(n_draws)


def check_level(level) -> float:
    """`level` if it is a coverage in (0, 1), else a ValueError."""
    if isinstance(level, (bool, np.bool_)) or not isinstance(level, (int, float, np.floating)) or not 0 < level < 1:
        raise ValueError(f"bootstrap level: expected a coverage in (0, 1), got {level!r}")
    return float(level)


def resampled_means(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(n_draws,) the mean of per-episode `values` (E,) in each draw of `counts` (n_draws, E) (:func:`draws`):
    an episode drawn twice counts twice. For per-episode statistics (an episode's mean reward)."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape != counts.shape[1:]:
        raise ValueError(f"resampled_means: {values.shape[0] if values.ndim else 0} values, draws of {counts.shape[1]}")
    return counts @ values / counts.sum(axis=1)


def stratified(strata: tuple) -> bool:
    """Whether :func:`draws` resamples within strata (every stratum >= 2 episodes, more than one stratum)."""
    names = set(strata)
    return len(names) > 1 and all(list(strata).count(s) >= 2 for s in names)


def interval(samples: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    """The percentile interval of the draws (NaN draws left out; (nan, nan) if none is left)."""
    check_level(level)
    x = np.asarray(samples, dtype=np.float64)
    x = x[np.isfinite(x)]
    if not len(x):
        return (float("nan"), float("nan"))
    lo, hi = np.percentile(x, [50 * (1 - level), 50 * (1 + level)])
    return (float(lo), float(hi))


def verdict(lo: float, hi: float, threshold: float = 0.0) -> str:
    """A claim "statistic > threshold" on its interval [lo, hi]: "holds" (all of it above), "fails"
    (all of it below) or "tie" (it spans the threshold, or is undefined: an end NaN). An inverted
    interval (lo > hi) is a ValueError."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "tie"
    if lo > hi:
        raise ValueError(f"verdict: an inverted interval [{lo}, {hi}]")
    if lo > threshold:
        return "holds"
    if hi < threshold:
        return "fails"
    return "tie"


def joint_verdict(verdicts: list) -> str:
    """Every part of a claim: "holds" if all hold, "fails" if any fails, else "tie"."""
    if any(v == "fails" for v in verdicts):
        return "fails"
    return "holds" if verdicts and all(v == "holds" for v in verdicts) else "tie"


class PairedBootstrap:
    """The draws shared by every method evaluated on the same episodes, and each method's samples.

    ``samples(frames)`` -> {AP column name or "bytes_per_frame": (n_draws,)}, the draws those of
    ``frames.strata``: methods on the same episodes get the same draws (paired). Fewer than
    :data:`MIN_EPISODES` episodes have no spread to resample: their samples are NaN, and once the
    bootstrap has been asked for such draws every :meth:`interval` is (nan, nan) (printed "-", the
    verdict "tie"), with a warning."""

    def __init__(self, n_draws: int = N_DRAWS, seed: int = SEED, level: float = LEVEL):
        try:
            check_draws(n_draws)
            check_level(level)
        except ValueError as exc:
            raise ValueError(f"PairedBootstrap: {exc}") from None
        self.n_draws, self.seed, self.level = int(n_draws), seed, float(level)
        self._draws: dict = {}
        self.too_few = False  # some draws were of fewer than MIN_EPISODES episodes

    def counts(self, strata: tuple) -> np.ndarray:
        key = tuple(strata)
        if len(key) < MIN_EPISODES and not self.too_few:
            self.too_few = True
            warnings.warn(
                f"paired bootstrap over {len(key)} episode(s): no spread to resample, so no interval "
                f"and no verdict (at least {MIN_EPISODES} episodes are needed)",
                stacklevel=2,
            )
        if key not in self._draws:
            self._draws[key] = draws(key, self.n_draws, self.seed)
        return self._draws[key]

    def samples(self, frames: EpisodeFrames) -> dict:
        c = self.counts(frames.strata)
        out = {**frames.named(c), "bytes_per_frame": frames.bytes_per_frame(c)}
        if frames.n_episodes < MIN_EPISODES:
            out = {k: np.full_like(v, np.nan, dtype=np.float64) for k, v in out.items()}
        return out

    def interval(self, samples: np.ndarray) -> tuple[float, float]:
        if self.too_few:
            return (float("nan"), float("nan"))
        return interval(samples, self.level)


def fmt_interval(lo: float, hi: float, signed: bool = False, digits: int = 3) -> str:
    """``[lo, hi]`` (``-`` if undefined), with signs for a difference."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "-"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    return "[" + f.format(lo) + ", " + f.format(hi) + "]"
