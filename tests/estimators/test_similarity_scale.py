"""Sim(sigma) and Sim(CV) at scale: kernel sums in blocks of rows, one pass for every sigma and
fold, equal to the dense (U, U) computation they replaced."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import Similarity, SimilarityCV
from orl_cli.estimators import kernel as kernel_module
from orl_cli.estimators.base import single_task_rows, smooth, task_counts
from orl_cli.estimators.crossval import fold_indices, select_best
from orl_cli.estimators.kernel import kernel_sums, used_columns
from orl_cli.world.files import load_world
from orl_cli.world.regions import RegionMap

SIGMAS = (1.5, 3.0, 4.5, 6.0, 10.0)


def _dense_similarity(counts, obs, sigma, lam=0.25):
    """Sim(sigma) as it was computed before blocking: the whole (U, U) kernel."""
    U = len(obs)
    k = np.exp(-cdist(obs, obs, "sqeuclidean") / float(sigma) ** 2)
    table = np.empty_like(counts)
    table[:U] = smooth(np.tensordot(k, counts[:U], axes=1), lam)
    return single_task_rows(table, counts, U, lam)


def _dense_similarity_cv(ds, seed):
    """Sim(CV) as it was before: one dense kernel and one fit per sigma and fold, scored on the
    held-out transitions, the chosen sigma refitted on all the data."""
    X, y, obs, n_tasks = ds.X, ds.y, ds.observations, ds.regions.n_tasks
    folds = fold_indices(len(X), 5, seed)
    sigmas = sorted(SIGMAS, reverse=True)
    scores = np.zeros((len(sigmas), len(folds)))
    for f, (tr, te) in enumerate(folds):
        c = task_counts(X[tr, 0], X[tr, 1], y[tr], n_tasks)
        for s, sigma in enumerate(sigmas):
            t = _dense_similarity(c, obs, sigma)
            scores[s, f] = np.log(t[X[te, 0], X[te, 1], y[te]]).mean()
    cv = scores.mean(axis=1)
    best = sigmas[select_best(cv)]
    return cv, best, _dense_similarity(task_counts(X[:, 0], X[:, 1], y, n_tasks), obs, best)


def _paper_datasets():
    w = load_world()
    half = np.repeat(np.arange(w.n_learnable)[:, None], 4, axis=1)
    half[::2, 2:] = -1  # general regions: half the states' left/right pairs in no region
    general = RegionMap(half, w.n_learnable)
    return [
        sample_dataset(w, 200, 0),
        sample_dataset(w, 50, 1, obs_dim=10),
        sample_dataset(w, 2000, 2),
        sample_dataset(w, 150, 3, obs_dim=3, obs_kind="discrete"),
        sample_dataset(w, 300, 4, regions=general),
    ]


@pytest.mark.parametrize("case", range(5))
def test_sim_cv_on_the_papers_world_equals_the_dense_computation(case):
    ds = _paper_datasets()[case]
    cv_ref, best_ref, table_ref = _dense_similarity_cv(ds, seed=case)
    est = SimilarityCV(ds.observations, n_tasks=ds.regions.n_tasks, random_state=case)
    est.fit(ds.X, ds.y)
    np.testing.assert_allclose(est.cv_scores_, cv_ref, rtol=0, atol=1e-12)
    assert est.best_params_ == {"sigma": best_ref}
    np.testing.assert_allclose(est.transition_table(), table_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", range(5))
def test_sim_fixed_on_the_papers_world_equals_the_dense_computation(case):
    ds = _paper_datasets()[case]
    c = task_counts(ds.X[:, 0], ds.X[:, 1], ds.y, ds.regions.n_tasks)
    est = Similarity(ds.observations, sigma=2.5, n_tasks=ds.regions.n_tasks).fit(ds.X, ds.y)
    ref = _dense_similarity(c, ds.observations, 2.5)
    np.testing.assert_allclose(est.transition_table(), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tile", [None, (1, 1), (7, 5), (64, 13), (100, 100)])
def test_any_tiling_gives_the_whole_kernels_sums(tile):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(57, 3))
    cols = rng.poisson(0.3, size=(57, 11)).astype(float)
    sums = kernel_sums(obs, SIGMAS, cols, tile=tile)
    for s, sigma in enumerate(SIGMAS):
        dense = np.exp(-cdist(obs, obs, "sqeuclidean") / sigma**2) @ cols
        np.testing.assert_allclose(sums[s], dense, rtol=1e-13, atol=0)


def test_unused_columns_are_skipped_and_zero():
    cols = np.zeros((4, 5))
    cols[1, 3] = 2.0
    cols[2, 0] = 1.0
    np.testing.assert_array_equal(used_columns(cols), [0, 3])
    obs = np.arange(8.0).reshape(4, 2)
    ds_counts = np.zeros((4, 4, 9))
    ds_counts[0, 1, 4] = 3.0
    est = Similarity(obs, sigma=2.0)
    table = est._estimate(ds_counts, obs)
    np.testing.assert_allclose(table, _dense_similarity(ds_counts, obs, 2.0), rtol=1e-14)


def test_sim_cv_never_holds_a_regions_by_regions_matrix():
    """6000 regions: a (U, U) float64 kernel would be 288 MB; the fit's peak allocation is a
    few tiles plus a few arrays the size of the folds' counts."""
    rng = np.random.default_rng(1)
    U, n = 6000, 12000
    obs = rng.normal(size=(U, 2)) + 3.0 * (rng.random(U) < 0.3)[:, None]
    X = np.column_stack([rng.integers(0, U, n), rng.integers(0, 4, n)])
    y = np.where(rng.random(n) < 0.3, 4, 1 + 2 * X[:, 1] % 8)
    tracemalloc.start()
    try:
        est = SimilarityCV(obs, random_state=0).fit(X, y)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert est.best_params_["sigma"] in SIGMAS
    folds_counts = 5 * U * 36 * 8  # 8.6 MB: the folds' counts, or one sigma's tables
    tiles = 6 * 8 * np.prod(kernel_module.TILE)  # distances and 5 kernels: 12.6 MB
    assert peak < tiles + 10 * folds_counts < 8 * U * U / 2, peak
