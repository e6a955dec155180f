"""Warm-started EM (Comp(M), Comp(CV)): refits from the previous solution, cold fits unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import ComponentCV, ComponentModel
from orl_cli.estimators.components import em_fit
from orl_cli.planning.metrics import kl_divergence


@pytest.fixture(scope="module")
def data(default_world):
    return sample_dataset(default_world, 600, 4)


def _make(cls, ds, **kw):
    return cls(observations=ds.observations, random_state=0, n_tasks=ds.regions.n_tasks, **kw)


def _kl(est, ds):
    w = ds.world
    p = est.predict_proba(ds.pair_tasks()).reshape(w.n_learnable, 4, 9)
    return kl_divergence(w.true_outcome_probs, p)


@pytest.mark.parametrize("cls", [ComponentModel, ComponentCV])
def test_first_warm_fit_is_the_cold_fit(data, cls):
    cold = _make(cls, data).fit(data.X, data.y)
    warm = _make(cls, data, warm_start=True).fit(data.X, data.y)
    np.testing.assert_array_equal(cold.table_, warm.table_)
    assert cold.lower_bound_ == warm.lower_bound_
    again = _make(cls, data).fit(data.X, data.y)  # and warm_start=False does not carry over
    np.testing.assert_array_equal(again.fit(data.X, data.y).table_, cold.table_)


def test_warm_refit_on_the_same_data_stays_at_the_optimum(data):
    est = _make(ComponentModel, data, warm_start=True).fit(data.X, data.y)
    first = est.lower_bound_
    est.fit(data.X, data.y)
    assert est.n_iter_ <= 3  # one E-step at the start, one M-step, converged
    assert est.lower_bound_ >= first - 1e-6 * len(data.X)


@pytest.mark.parametrize("cls", [ComponentModel, ComponentCV])
def test_warm_refit_on_grown_data_matches_a_cold_fit(data, cls):
    est = _make(cls, data, warm_start=True).fit(data.X[:400], data.y[:400])
    iters = []
    for n in (450, 500, 550, 600):
        est.fit(data.X[:n], data.y[:n])
        iters.append(est.n_iter_)
    cold = _make(cls, data).fit(data.X, data.y)
    assert _kl(est, data) == pytest.approx(_kl(cold, data), abs=0.01)
    if est.chosen_params() == cold.chosen_params():  # else the objectives differ
        assert est.lower_bound_ >= cold.lower_bound_ - 1e-3 * len(data.X)
    assert max(iters) < cold.n_iter_ + 5


def test_warm_start_falls_back_to_cold_when_the_shape_changes(data):
    est = _make(ComponentModel, data, warm_start=True).fit(data.X, data.y)
    est.set_params(n_components=3).fit(data.X, data.y)
    cold = _make(ComponentModel, data, n_components=3).fit(data.X, data.y)
    np.testing.assert_array_equal(est.table_, cold.table_)
    assert clone(est).get_params()["warm_start"] is True


def test_em_fit_from_its_own_solution_converges_at_once(data):
    from orl_cli.estimators.base import task_counts

    U = len(data.observations)
    c = task_counts(data.tasks, data.actions, data.outcomes, data.regions.n_tasks)[:U]
    counts = c.reshape(1, U, 36)
    cold = em_fit(counts, data.observations, 2, [1e-3, 1e-1], seed=0)
    warm = em_fit(counts, data.observations, 2, [1e-3, 1e-1], seed=0, init=cold.solution)
    assert (warm.n_iter <= 2).all() and warm.converged.all()
    np.testing.assert_allclose(warm.beta, cold.beta, atol=1e-3)  # cold stopped at tol
    assert (warm.lower_bound >= cold.lower_bound - 1e-6 * counts.sum()).all()


def test_cv_warm_start_keeps_every_fold_and_grid_point(data):
    est = _make(ComponentCV, data, warm_start=True).fit(data.X[:300], data.y[:300])
    sol = est.cv_solutions_
    assert sorted(sol) == [1, 2, 3]
    assert sol[2].beta.shape == (5, 3, 2, 36) and sol[2].theta[0].shape[:3] == (5, 3, 2)
    est.fit(data.X[:330], data.y[:330])
    assert est.em_solution_params_ == est.best_params_


def test_naive_bayes_gating_warm_start(default_world):
    ds = sample_dataset(default_world, 400, 2, obs_kind="discrete")
    est = _make(ComponentModel, ds, warm_start=True).fit(ds.X[:300], ds.y[:300])
    est.fit(ds.X, ds.y)
    cold = _make(ComponentModel, ds).fit(ds.X, ds.y)
    assert _kl(est, ds) == pytest.approx(_kl(cold, ds), abs=0.02)
