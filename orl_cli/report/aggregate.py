"""Aggregate statistics of runs as rliable reports them (Agarwal et al. 2021, "Deep RL at the
edge of the statistical precipice"), implemented here from the definitions: rliable itself
does not import beside pandas 3.

Scores are a matrix ``(n_runs, n_tasks)`` (a vector is one task). The definitions, as in
rliable's ``metrics.py`` and ``library.py``:

- **interquartile mean** (``iqm``): the mean of the middle 50 % of all scores pooled across
  runs and tasks, ``scipy.stats.trim_mean(scores, 0.25, axis=None)`` (``floor(n / 4)``
  scores cut at each end);
- **stratified bootstrap** (``stratified_bootstrap``): each replicate resamples the runs
  with replacement *within each task* (the tasks stay fixed); the interval is the percentile
  interval of the replicates (rliable's default, 95 %);
- **probability of improvement** (``probability_of_improvement``): P(X > Y), per task the
  Mann-Whitney statistic over all pairs of runs, 1 if x > y, 1/2 if tied, 0 otherwise,
  divided by ``n_x * n_y``, then averaged over tasks; its interval resamples the runs of X
  and Y independently within each task;
- **performance profile** (``performance_profile``): the fraction of runs (pooled over
  tasks) whose score is above tau, for each tau; its band (``performance_profile_ci``) is
  the percentile interval, at each tau, of the profiles of stratified bootstrap replicates
  (rliable's ``create_performance_profile``).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import trim_mean

from orl_cli.errors import OrlError

CONFIDENCE = 0.95
REPS = 2000


def _scores(x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    a = a[:, None] if a.ndim == 1 else a
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise OrlError(f"scores of shape {a.shape}: give a (runs, tasks) matrix of numbers")
    return a


def iqm(scores) -> float:
    """The interquartile mean of all scores, pooled across runs and tasks."""
    return float(trim_mean(_scores(scores), 0.25, axis=None))


def stratified_resample(scores, rng: np.random.Generator) -> np.ndarray:
    """One bootstrap replicate: each task's runs drawn with replacement from its own runs."""
    a = _scores(scores)
    idx = rng.integers(0, a.shape[0], size=a.shape)
    return np.take_along_axis(a, idx, axis=0)


def percentile_interval(replicates, confidence: float = CONFIDENCE) -> tuple[float, float]:
    tail = (1 - confidence) / 2
    lo, hi = np.quantile(np.asarray(replicates, dtype=float), [tail, 1 - tail])
    return float(lo), float(hi)


def stratified_bootstrap(scores, statistic=iqm, *, reps=REPS, seed=0, confidence=CONFIDENCE):
    """``(statistic(scores), (low, high))``: the point estimate and its stratified bootstrap
    percentile interval (``reps`` replicates from ``seed``)."""
    a = _scores(scores)
    rng = np.random.default_rng(seed)
    if statistic is iqm:  # the same replicates, drawn at once
        idx = rng.integers(0, a.shape[0], size=(reps, *a.shape))
        pooled = np.take_along_axis(a[None], idx, axis=1).reshape(reps, -1)
        reps_ = trim_mean(pooled, 0.25, axis=1)
    else:
        reps_ = [statistic(stratified_resample(a, rng)) for _ in range(reps)]
    return float(statistic(a)), percentile_interval(reps_, confidence)


def probability_of_improvement(x, y) -> float:
    """P(X > Y): per task the fraction of (x run, y run) pairs with x > y, ties counting
    1/2, averaged over tasks. Higher scores are better."""
    a, b = _scores(x), _scores(y)
    if a.shape[1] != b.shape[1]:
        raise OrlError(f"scores of {a.shape[1]} and {b.shape[1]} tasks: give the same tasks")
    d = a[:, None, :] - b[None, :, :]  # (n_x, n_y, tasks)
    per_task = ((d > 0) + 0.5 * (d == 0)).mean(axis=(0, 1))
    return float(per_task.mean())


def probability_of_improvement_ci(x, y, *, reps=REPS, seed=0, confidence=CONFIDENCE):
    """``(P(X > Y), (low, high))``: X's and Y's runs resampled independently within each
    task (rliable's ``StratifiedIndependentBootstrap``)."""
    a, b = _scores(x), _scores(y)
    rng = np.random.default_rng(seed)
    reps_ = [
        probability_of_improvement(stratified_resample(a, rng), stratified_resample(b, rng))
        for _ in range(reps)
    ]
    return probability_of_improvement(a, b), percentile_interval(reps_, confidence)


def performance_profile(scores, taus) -> np.ndarray:
    """For each tau, the fraction of runs (pooled over tasks) whose score is above tau."""
    a = _scores(scores)
    return np.array([float(np.mean(a > t)) for t in np.asarray(taus, dtype=float)])


def performance_profile_ci(scores, taus, *, reps=REPS, seed=0, confidence=CONFIDENCE):
    """``(profile, low, high)`` at each tau: the performance profile and the percentile
    interval of the profiles of ``reps`` stratified bootstrap replicates (from ``seed``)."""
    a = _scores(scores)
    taus = np.asarray(taus, dtype=float)
    if taus.ndim != 1 or not taus.size:
        raise OrlError(f"taus of shape {taus.shape}: give a list of thresholds")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.shape[0], size=(reps, *a.shape))  # the runs, within each task
    pooled = np.take_along_axis(a[None], idx, axis=1).reshape(reps, -1)
    # one tau at a time: a (reps, scores, taus) array would grow with runs x taus
    profiles = np.column_stack([(pooled > t).mean(axis=1) for t in taus])
    tail = (1 - confidence) / 2
    low, high = np.quantile(profiles, [tail, 1 - tail], axis=0)
    return performance_profile(a, taus), low, high


__all__ = [
    "iqm",
    "percentile_interval",
    "performance_profile",
    "performance_profile_ci",
    "probability_of_improvement",
    "probability_of_improvement_ci",
    "stratified_bootstrap",
    "stratified_resample",
]
