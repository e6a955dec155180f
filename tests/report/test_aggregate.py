"""rliable's aggregate statistics (report/aggregate.py) on fixed numbers, against values
computed by hand from its published definitions (Agarwal et al. 2021; rliable's metrics.py):
IQM pools all runs and tasks, the stratified bootstrap resamples runs within each task,
P(X > Y) counts ties 1/2 and averages over tasks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from orl_cli.errors import OrlError
from orl_cli.report.aggregate import (
    iqm,
    percentile_interval,
    performance_profile,
    performance_profile_ci,
    probability_of_improvement,
    probability_of_improvement_ci,
    stratified_bootstrap,
    stratified_resample,
)


def test_iqm_by_hand():
    # 8 scores: 2 cut at each end, mean of 3, 4, 5, 6
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # 5 scores: floor(5 / 4) = 1 cut at each end; the mean would be 20, the median 0
    assert iqm([0, 0, 0, 0, 100]) == pytest.approx(0.0)
    assert iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)


def test_iqm_pools_runs_and_tasks():
    # (runs, tasks): pooled 1 2 3 4 10 20 30 40, middle half 3 4 10 20 -> 9.25; the mean of
    # the per-task IQMs would be (2.5 + 25) / 2 = 13.75
    scores = np.array([[1, 10], [2, 20], [3, 30], [4, 40]])
    assert iqm(scores) == pytest.approx(9.25)
    assert iqm(scores) == pytest.approx(stats.trim_mean(scores.ravel(), 0.25))


def test_probability_of_improvement_by_hand():
    # pairs (3,1) 1, (3,3) 1/2, (4,1) 1, (4,3) 1 -> 3.5 / 4; ties as 0 would give 0.75
    assert probability_of_improvement([3, 4], [1, 3]) == pytest.approx(0.875)
    assert probability_of_improvement([1, 3], [3, 4]) == pytest.approx(0.125)
    assert probability_of_improvement([2, 2], [2, 2]) == pytest.approx(0.5)
    x, y = [1.0, 2.0, 3.0, 5.0], [2.0, 2.0, 4.0]
    u = stats.mannwhitneyu(x, y).statistic  # scipy's U of x counts ties 1/2
    assert probability_of_improvement(x, y) == pytest.approx(u / (len(x) * len(y)))


def test_probability_of_improvement_averages_over_tasks():
    # task 1: 0.875 as above, task 2: x 0 0 below y 1 1 -> 0; the mean 0.4375 (pooling the
    # tasks' runs would give 7.5 / 16 = 0.46875)
    x = np.array([[3, 0], [4, 0]])
    y = np.array([[1, 1], [3, 1]])
    assert probability_of_improvement(x, y) == pytest.approx(0.4375)
    with pytest.raises(OrlError, match="same tasks"):
        probability_of_improvement(x, y[:, :1])


def test_stratified_resample_stays_within_each_task():
    scores = np.array([[1, 10], [2, 20], [3, 30]], dtype=float)
    rng = np.random.default_rng(0)
    crossed = False
    for _ in range(50):
        r = stratified_resample(scores, rng)
        assert r.shape == scores.shape
        assert set(r[:, 0]) <= {1, 2, 3} and set(r[:, 1]) <= {10, 20, 30}
        crossed |= bool(np.any(r[:, 1] != 10 * r[:, 0]))  # tasks drawn independently
    assert crossed


def test_stratified_bootstrap_interval():
    # a constant task: every replicate is the same, so is the interval
    value, (lo, hi) = stratified_bootstrap([0.5] * 10, seed=1)
    assert value == lo == hi == pytest.approx(0.5)
    x = np.arange(20.0)
    value, (lo, hi) = stratified_bootstrap(x, seed=1)
    assert value == pytest.approx(9.5) and lo < 9.5 < hi
    # the batched IQM replicates are the loop's: the same draws, the same statistic
    loop = stratified_bootstrap(x, lambda a: iqm(a), reps=200, seed=7)
    assert stratified_bootstrap(x, reps=200, seed=7) == loop
    # a seed decides it
    assert stratified_bootstrap(x, seed=3) == stratified_bootstrap(x, seed=3)


def test_percentile_interval_and_profiles():
    lo, hi = percentile_interval(np.arange(101.0))
    assert (lo, hi) == pytest.approx((2.5, 97.5))
    prof = performance_profile([0.1, 0.5, 0.9, 0.5], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(prof, [1.0, 0.25, 0.0])  # strictly above tau


def test_profile_band_by_hand():
    # scores 0 and 1, tau 0.5: a replicate holds 0, 1 or 2 copies of the 1 with probability
    # 1/4, 1/2, 1/4, so its profile is 0, 1/2 or 1 and the 95 % interval runs from 0 to 1
    prof, lo, hi = performance_profile_ci([0.0, 1.0], [0.5], reps=4000, seed=2)
    assert (prof[0], lo[0], hi[0]) == (0.5, 0.0, 1.0)
    # one run or equal scores: every replicate is the data, the band is the profile
    for scores in ([0.7], [0.7, 0.7, 0.7]):
        prof, lo, hi = performance_profile_ci(scores, [0.0, 0.7, 1.0], reps=50, seed=0)
        np.testing.assert_array_equal(prof, [1.0, 0.0, 0.0])  # strictly above tau
        np.testing.assert_array_equal(lo, prof)
        np.testing.assert_array_equal(hi, prof)
    # the replicates resample each task's runs: a task of 0s and a task of 1s always give
    # one half of all scores above 0.5, however the runs are drawn
    tasks = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    prof, lo, hi = performance_profile_ci(tasks, [0.5], reps=200, seed=1)
    assert prof[0] == lo[0] == hi[0] == 0.5
    x = np.linspace(0, 1, 20)
    prof, lo, hi = performance_profile_ci(x, [0.25, 0.5, 0.75], seed=3)
    np.testing.assert_allclose(prof, performance_profile(x, [0.25, 0.5, 0.75]))
    assert (lo <= prof).all() and (prof <= hi).all() and (lo < hi).all()
    with pytest.raises(OrlError, match="thresholds"):
        performance_profile_ci(x, [])


def test_improvement_interval_covers_the_estimate():
    p, (lo, hi) = probability_of_improvement_ci([3, 4, 5, 6], [1, 2, 3, 4], seed=0)
    # x = 3: 1 + 1 + 1/2 + 0, x = 4: 1 + 1 + 1 + 1/2, x = 5, 6: 4 each -> 14 / 16
    assert p == pytest.approx(14 / 16)
    assert 0 <= lo <= p <= hi <= 1


def test_when_bold_cannot_resolve():
    from orl_cli.report.significance import detectable_difference, smallest_rank_p

    # 10 runs, every sign alike: 2 / 2**10 = 0.00195 > 0.001 (docs/online.md says 0.002)
    assert smallest_rank_p(10) == pytest.approx(0.001953125)
    assert smallest_rank_p(10) > 0.001 > smallest_rank_p(11)
    assert stats.binomtest(10, 10).pvalue == pytest.approx(smallest_rank_p(10))
    # differences 1, 2, 3: sd 1, so t_{0.9995, 2} / sqrt(3)
    d = detectable_difference([2.0, 4.0, 6.0], [1.0, 2.0, 3.0], 0.001)
    assert d == pytest.approx(stats.t.ppf(0.9995, 2) / np.sqrt(3))
    assert detectable_difference([1.0], [2.0], 0.001) is None
