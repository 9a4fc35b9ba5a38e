"""Aggregates over seeds with their uncertainty, and the verdict rule for claims.

Host-side leaf (NumPy + rliable, imported on first use; the training program never imports it). Every reported result
is a set of per-seed values (one number per run: success over the last 100 episodes, crash ratio, a correlation, a
component count...). This module turns them into

- the mean and the interquartile mean (IQM, the 25% trimmed mean of Agarwal et al., NeurIPS 2021) with 95%
  stratified-bootstrap confidence intervals (`summarize_seeds`),
- the comparison of two arms: probability of improvement P(a beats b) and the difference of means, each with a
  bootstrap interval (`compare`),
- a verdict on a claim from its interval (`verdict`, `claim_row`),
- a bootstrap band over seeds for learning curves (`curve_band`),
- performance profiles (`performance_profile`),
- and, in ``rsprior_jax.stats_text``, one way to print a value with its interval ("0.80 [0.71, 0.88]":
  `fmt_interval`).

The bootstrap and the aggregates are rliable's (`rliable.library.get_interval_estimates`,
`rliable.metrics.aggregate_mean` / `aggregate_iqm` / `probability_of_improvement`,
`rliable.library.create_performance_profile`), percentile intervals. rliable's resampling draws from NumPy's global
generator whatever `random_state` it is given, so every function here seeds that generator for the call (`seed`, fixed
by default) and restores its previous state afterwards: the same values and seed give the same interval, and the
caller's global NumPy stream is left as it was.

Seeds and NaN. A run whose value is NaN (diverged, missing) is left out and counted (`n_nan`); it is never imputed.
With one finite value the interval is that value and the summary says so (`single_seed`); with 2-4 seeds the
percentile bootstrap is coarse and tends to be too narrow (it can only resample the few values seen), flagged
`few_seeds`. With fewer than 4 values the IQM trims nothing and equals the mean.

Verdict rule (fixed before any number is seen; `VERDICT_RULE_MD` is the same text for reports):

- **confirmed**: the whole 95% interval of the measured quantity lies strictly on the claimed side of the threshold;
- **refuted**: the whole interval lies strictly on the other side;
- **inconclusive**: the interval contains the threshold (touching it counts as containing),
  or an arm has fewer than 2 finite seeds (no interval), or the values are all NaN.
"""

from __future__ import annotations

import contextlib
import math
from typing import Callable, Mapping, Sequence

import numpy as np

from rsprior_jax.stats_text import fmt_interval


class _Rliable:
    """rliable, imported on first use (it pulls in arch and pandas). ``iqm``: its ``aggregate_iqm`` (scipy's trim_mean)
    without scipy's per-call argument wrapper, 80% of a bootstrap's time; the same bits (tests/test_stats.py)."""

    def __getattr__(self, name):
        import scipy.stats
        from rliable import library, metrics

        trim_mean = getattr(scipy.stats.trim_mean, "__wrapped__", None)
        self.library, self.metrics = library, metrics
        self.iqm = metrics.aggregate_iqm if trim_mean is None else lambda s: trim_mean(s, 0.25, axis=None)
        return getattr(self, name)


_rly = _Rliable()


def preload() -> None:
    """Import rliable now (a trainer does, in a thread, while it trains); without it, nothing (a statistic raises)."""
    with contextlib.suppress(ImportError):
        _rly.metrics


DEFAULT_REPS = 2000
"""Bootstrap resamples. rliable's papers use 50,000; 2,000 keeps a 17-experiment report to
seconds on a CPU, and the percentile ends then move by about 0.01 on success rates."""
DEFAULT_SEED = 0
CONFIDENCE = 0.95
FEW_SEEDS = 5
"""Below this many finite seeds an interval is flagged `few_seeds`."""
STATISTICS = ("mean", "iqm", "median", "std")
SIDES = ("above", "below")
VERDICTS = ("confirmed", "refuted", "inconclusive")

VERDICT_RULE_MD = """\
**Verdict rule** (fixed before the numbers). Each claim names a measured quantity, a
threshold and the side of the threshold it claims. The quantity's 95% interval is a
stratified bootstrap over seeds (rliable, percentile method).
- **confirmed**: the whole interval lies strictly on the claimed side of the threshold;
- **refuted**: the whole interval lies strictly on the other side;
- **inconclusive**: the interval contains (or touches) the threshold, or an arm has fewer
  than 2 finite seeds, or no finite value.

Where two arms are compared the quantity is the difference of their statistic (arm a minus
arm b) unless the row says otherwise; the probability of improvement P(a beats b) is
reported beside it, with its own interval. Runs with a NaN value are left out and counted.
"""


@contextlib.contextmanager
def _numpy_seed(seed: int):
    """Seed NumPy's global generator (which rliable's resampling uses) for one block."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _as_runs(values) -> tuple[np.ndarray, int]:
    """values [R] or [R, tasks] -> (finite runs [R', tasks] float64, number of NaN runs)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"per-seed values must be [runs] or [runs, tasks]; got shape {arr.shape}.")
    finite = np.all(np.isfinite(arr), axis=1)
    return arr[finite], int((~finite).sum())


def _statistic(name: str) -> Callable[[np.ndarray], float]:
    if name == "mean":
        return _rly.metrics.aggregate_mean
    if name == "iqm":
        return _rly.iqm
    if name == "median":
        return _rly.metrics.aggregate_median
    if name == "std":
        return lambda s: float(np.std(s))
    raise ValueError(f"statistic must be one of {STATISTICS}; got {name!r}.")


def _interval(row: np.ndarray) -> tuple[float, float]:
    return float(row[0]), float(row[1])


def _once_per_resample(func: Callable) -> Callable:
    """`func` of one bootstrap, computed once per distinct resample: a resample equal to an earlier one (the same
    values in the same order, every arm) gets that one's result. `func` is a function of its arrays alone, so the
    intervals are the same bit for bit; with few seeds most of the draws repeat (3 seeds: 27 orderings for 2,000
    draws), and the bootstrap's time is then mostly rliable's resampling."""
    results: dict = {}

    def once(*arrays):
        key = tuple((a.shape, a.dtype.str, a.tobytes()) for a in arrays)
        hit = results.get(key)
        if hit is None:
            hit = results[key] = func(*arrays)
        return hit

    return once


_CI_MEMO: dict = {}
_CI_MEMO_SIZE = 4096


def _interval_estimates(what: tuple, arms: Sequence[np.ndarray], func: Callable, reps: int,
                        seed: int) -> np.ndarray:
    """rliable's percentile intervals [2 (lo, hi), ...] of `func` under the stratified bootstrap
    of `arms` (one array, or the two arms of a comparison), NumPy's global generator seeded
    with `seed` for the call.

    Memoised on (what, the exact values and shapes, reps, seed): `what` names the statistic
    that `func` computes. The result is a function of these alone, so a repeated request
    (a report writes the same per-seed values twice; two fields of a tiny run are often equal)
    returns the same numbers without resampling again. A copy is returned.
    """
    key = (what, reps, seed) + tuple((a.shape, a.tobytes()) for a in arms)
    hit = _CI_MEMO.get(key)
    if hit is None:
        scores = arms[0] if len(arms) == 1 else list(arms)
        with _numpy_seed(seed):
            _, cis = _rly.library.get_interval_estimates(
                {"x": scores}, _once_per_resample(func), reps=reps, confidence_interval_size=CONFIDENCE)
        hit = np.asarray(cis["x"])
        if len(_CI_MEMO) >= _CI_MEMO_SIZE:
            _CI_MEMO.pop(next(iter(_CI_MEMO)))
        _CI_MEMO[key] = hit
    return hit.copy()


def summarize_seeds(values, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> dict:
    """Mean and IQM over seeds with 95% stratified-bootstrap intervals.

    values: [R] per-seed values, or [R, tasks] (the aggregates then pool every run and
    task, as rliable does). Returns a dict:
      mean, iqm: floats; mean_ci, iqm_ci: (lo, hi);
      per_seed: the R values as given (NaN kept, row means for [R, tasks]);
      n: finite runs used; n_nan: runs left out for a NaN;
      single_seed: n == 1 (interval = the value); few_seeds: 1 < n < FEW_SEEDS.
    All NaN: every aggregate is NaN and n == 0.
    """
    raw = np.atleast_1d(np.asarray(values, dtype=np.float64))
    per_seed = raw if raw.ndim == 1 else raw.reshape(raw.shape[0], -1).mean(axis=1)
    runs, n_nan = _as_runs(values)
    n = runs.shape[0]
    out = dict(per_seed=[float(v) for v in per_seed], n=n, n_nan=n_nan,
               single_seed=n == 1, few_seeds=1 < n < FEW_SEEDS)
    if n == 0:
        nan = float("nan")
        return dict(out, mean=nan, iqm=nan, mean_ci=(nan, nan), iqm_ci=(nan, nan))
    mean, iqm = float(_rly.metrics.aggregate_mean(runs)), float(_rly.iqm(runs))
    if n == 1:
        return dict(out, mean=mean, iqm=iqm, mean_ci=(mean, mean), iqm_ci=(iqm, iqm))
    both = lambda s: np.array([_rly.metrics.aggregate_mean(s), _rly.iqm(s)])
    ci = _interval_estimates(("mean", "iqm"), [runs], both, reps, seed)  # [2 (lo, hi), 2 (mean, iqm)]
    return dict(out, mean=mean, iqm=iqm, mean_ci=_interval(ci[:, 0]), iqm_ci=_interval(ci[:, 1]))


def statistic_interval(values, statistic: str = "mean", reps: int = DEFAULT_REPS,
                       seed: int = DEFAULT_SEED) -> dict:
    """One statistic (mean | iqm | median | std) of per-seed values with its 95% interval.

    Returns dict(value, ci=(lo, hi), n, n_nan). n == 1 gives ci = (value, value).
    """
    func = _statistic(statistic)
    runs, n_nan = _as_runs(values)
    n = runs.shape[0]
    if n == 0:
        return dict(value=float("nan"), ci=(float("nan"), float("nan")), n=0, n_nan=n_nan)
    value = float(func(runs))
    if n == 1:
        return dict(value=value, ci=(value, value), n=1, n_nan=n_nan)
    ci = _interval_estimates((statistic,), [runs], lambda s: np.array([func(s)]), reps, seed)
    return dict(value=value, ci=_interval(ci[:, 0]), n=n, n_nan=n_nan)


def compare(a, b, higher_is_better: bool = True, statistic: str = "mean",
            reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> dict:
    """Arm a against arm b over their seeds (independent runs; Ra and Rb may differ).

    a: [Ra] or [Ra, tasks]; b: [Rb] or [Rb, tasks] (same tasks).
    Returns dict:
      prob_improvement: P(a beats b), rliable's Mann-Whitney estimate (ties count 1/2;
        "beats" is "lower" when higher_is_better is False, e.g. for crash ratios);
      ci: its 95% interval (independent stratified bootstrap of both arms);
      mean_diff, mean_diff_ci: mean(a) - mean(b) and its interval (a signed difference
        in the quantity's own units, whatever higher_is_better says);
      diff, diff_ci: the same for `statistic` (== mean_diff for "mean");
      n_a, n_b, n_nan_a, n_nan_b.
    An arm with fewer than 2 finite seeds gives the point values and NaN intervals.
    """
    func = _statistic(statistic)
    xa, nan_a = _as_runs(a)
    xb, nan_b = _as_runs(b)
    if xa.shape[1] != xb.shape[1]:
        raise ValueError(f"arms must have the same tasks; got {xa.shape[1]} and {xb.shape[1]}.")
    out = dict(n_a=xa.shape[0], n_b=xb.shape[0], n_nan_a=nan_a, n_nan_b=nan_b)
    nan2 = (float("nan"), float("nan"))
    if xa.shape[0] == 0 or xb.shape[0] == 0:
        return dict(out, prob_improvement=float("nan"), ci=nan2, mean_diff=float("nan"),
                    mean_diff_ci=nan2, diff=float("nan"), diff_ci=nan2)
    sign = 1.0 if higher_is_better else -1.0

    def all_three(x, y):
        return np.array([_rly.metrics.probability_of_improvement(sign * x, sign * y),
                         _rly.metrics.aggregate_mean(x) - _rly.metrics.aggregate_mean(y),
                         func(x) - func(y)])

    point = all_three(xa, xb)
    out.update(prob_improvement=float(point[0]), mean_diff=float(point[1]), diff=float(point[2]))
    if xa.shape[0] < 2 or xb.shape[0] < 2:
        return dict(out, ci=nan2, mean_diff_ci=nan2, diff_ci=nan2)
    ci = _interval_estimates(("compare", statistic, sign), [xa, xb], all_three, reps, seed)
    return dict(out, ci=_interval(ci[:, 0]), mean_diff_ci=_interval(ci[:, 1]),
                diff_ci=_interval(ci[:, 2]))


def verdict(interval: Sequence[float], threshold: float, claimed_side: str) -> str:
    """The rule of the module docstring: 'confirmed' | 'refuted' | 'inconclusive'.

    interval: (lo, hi); claimed_side: 'above' (the claim says the quantity exceeds the
    threshold) or 'below'. A NaN bound gives 'inconclusive'.
    """
    if claimed_side not in SIDES:
        raise ValueError(f"claimed_side must be one of {SIDES}; got {claimed_side!r}.")
    lo, hi = float(interval[0]), float(interval[1])
    if math.isnan(lo) or math.isnan(hi):
        return "inconclusive"
    if lo > hi:
        raise ValueError(f"interval must be (lo, hi) with lo <= hi; got ({lo}, {hi}).")
    above, below = lo > threshold, hi < threshold
    if (above and claimed_side == "above") or (below and claimed_side == "below"):
        return "confirmed"
    if above or below:
        return "refuted"
    return "inconclusive"


def claim_row(claim: str, quantity: str, values_a, values_b=None, threshold: float = 0.0,
              claimed_side: str = "above", statistic: str = "mean", higher_is_better: bool = True,
              test: str = "diff", reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED,
              digits: int = 2) -> dict:
    """One row of a claims table.

    claim: the claim in words; quantity: what is measured, in words (e.g. "success(priors)
    - success(original priors), last 100 episodes").
    One arm (values_b None): the measured value is `statistic` of values_a, judged against
    `threshold`. Two arms: by default (test="diff") the measured value is statistic(a) -
    statistic(b); with test="prob_improvement" it is P(a beats b) (threshold e.g. 0.5).
    Returns dict(claim, quantity, statistic, value, ci, threshold, claimed_side, verdict,
    n_a, n_b, prob_improvement, prob_improvement_ci (None for one arm), per_seed_a,
    per_seed_b, measured (formatted "v [lo, hi]"), rule) where rule names the test.
    """
    if test not in ("diff", "prob_improvement"):
        raise ValueError(f"test must be 'diff' or 'prob_improvement'; got {test!r}.")
    per_seed_a = [float(v) for v in np.asarray(values_a, dtype=np.float64).reshape(-1)]
    row = dict(claim=claim, quantity=quantity, statistic=statistic, threshold=float(threshold),
               claimed_side=claimed_side, per_seed_a=per_seed_a, per_seed_b=None,
               prob_improvement=None, prob_improvement_ci=None)
    if values_b is None:
        if test != "diff":
            raise ValueError("test='prob_improvement' needs two arms (values_b).")
        s = statistic_interval(values_a, statistic, reps=reps, seed=seed)
        value, ci, n_a, n_b = s["value"], s["ci"], s["n"], None
        enough = n_a >= 2
    else:
        c = compare(values_a, values_b, higher_is_better=higher_is_better, statistic=statistic,
                    reps=reps, seed=seed)
        row.update(per_seed_b=[float(v) for v in np.asarray(values_b, dtype=np.float64).reshape(-1)],
                   prob_improvement=c["prob_improvement"], prob_improvement_ci=c["ci"])
        if test == "diff":
            value, ci = c["diff"], c["diff_ci"]
        else:
            value, ci = c["prob_improvement"], c["ci"]
        n_a, n_b = c["n_a"], c["n_b"]
        enough = n_a >= 2 and n_b >= 2
    word = verdict(ci, threshold, claimed_side) if enough else "inconclusive"
    side = ">" if claimed_side == "above" else "<"
    what = statistic if test == "diff" else "P(a beats b)"
    if values_b is not None and test == "diff":
        what = f"{statistic}(a) - {statistic}(b)"
    row.update(value=float(value), ci=(float(ci[0]), float(ci[1])), n_a=n_a, n_b=n_b, verdict=word,
               measured=fmt_interval(value, ci, digits),
               rule=f"{what} {side} {threshold:g}, 95% interval")
    return row


def curve_band(per_seed_curves, window: int, reps: int = DEFAULT_REPS,
               seed: int = DEFAULT_SEED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds of a learning curve, with a pointwise 95% bootstrap band.

    per_seed_curves: [R, T] (e.g. per-episode success of each seed; NaN where a seed has
    no episode). Each seed's curve is averaged over consecutive windows of `window`
    episodes (the last window may be shorter), then the seeds are resampled (rliable,
    stratified per window). Returns (mean, lo, hi), each [ceil(T / window)]; window k
    covers episodes [k * window, (k + 1) * window). With one seed lo == hi == mean.
    `window_centers(T, window)` gives the x positions.
    """
    curves = np.asarray(per_seed_curves, dtype=np.float64)
    if curves.ndim != 2:
        raise ValueError(f"per_seed_curves must be [runs, episodes]; got shape {curves.shape}.")
    if window < 1:
        raise ValueError(f"window must be >= 1; got {window}.")
    r, t = curves.shape
    n_win = -(-t // window)
    padded = np.full((r, n_win * window), np.nan)
    padded[:, :t] = curves
    with np.errstate(all="ignore"), _quiet():
        windows = np.nanmean(padded.reshape(r, n_win, window), axis=2)  # [R, W]
        mean = np.nanmean(windows, axis=0)
    if r < 2:
        return mean, mean.copy(), mean.copy()

    def col_mean(s):
        with np.errstate(all="ignore"), _quiet():
            return np.nanmean(s, axis=0)

    ci = _interval_estimates(("window_mean",), [windows], col_mean, reps, seed)
    return mean, ci[0], ci[1]


def window_centers(n_episodes: int, window: int) -> np.ndarray:
    """x positions (episode index at the middle of each window) for `curve_band`."""
    starts = np.arange(0, n_episodes, window)
    ends = np.minimum(starts + window, n_episodes)
    return (starts + ends - 1) / 2.0


@contextlib.contextmanager
def _quiet():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        yield


def performance_profile(values_by_arm: Mapping[str, Sequence[float]], taus,
                        reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> dict:
    """Score distribution (fraction of runs with value > tau) per arm, with 95% bands.

    values_by_arm: {arm: [R] or [R, tasks]}; taus: [K] thresholds. NaN runs are left out.
    Returns {arm: dict(profile [K], lo [K], hi [K], n)} (rliable's
    create_performance_profile; an arm with one run gets lo == hi == profile).
    """
    taus = np.asarray(taus, dtype=np.float64)
    runs = {k: _as_runs(v)[0] for k, v in values_by_arm.items()}
    out = {}
    for arm, x in runs.items():
        if x.shape[0] == 0:
            nan = np.full(taus.shape, np.nan)
            out[arm] = dict(profile=nan, lo=nan, hi=nan, n=0)
            continue
        if x.shape[0] == 1:
            prof = _rly.library.score_distributions(x, taus)
            out[arm] = dict(profile=prof, lo=prof.copy(), hi=prof.copy(), n=1)
            continue
        with _numpy_seed(seed):
            prof, cis = _rly.library.create_performance_profile({arm: x}, taus, reps=reps)
        out[arm] = dict(profile=prof[arm], lo=cis[arm][0], hi=cis[arm][1], n=x.shape[0])
    return out
