"""scikit-learn conformance: the library's estimator checks (with the expected failures of
``orl_cli/estimators/sklearn_checks.py``, strict), and what those failing checks test, on
real transitions: fit returns self, idempotent fits, pickling, order and subset invariance,
parameters untouched, dtypes and memory layouts, n_features_in_ and feature names."""

from __future__ import annotations

import pickle
import warnings
from functools import cache

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.model_selection import GridSearchCV, KFold, cross_val_score
from sklearn.utils.estimator_checks import parametrize_with_checks

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import (
    ComponentCV,
    ComponentModel,
    Pooled,
    Similarity,
    SimilarityCV,
    SingleTask,
)
from orl_cli.estimators.scoring import neg_log_loss
from orl_cli.estimators.sklearn_checks import EXPECTED_FAILED_CHECKS, expected_failed_checks
from orl_cli.world.files import load_world
from orl_cli.world.terrains import N_OUTCOMES

OBS = np.array([[1.0, 1.0], [4.0, 4.0], [1.5, 0.5]])
CHECKED = [
    Similarity(OBS),
    ComponentModel(OBS, n_init=2),
    SingleTask(OBS),
    Pooled(OBS),
    SimilarityCV(OBS),
    ComponentCV(OBS, n_init=2),
]


@parametrize_with_checks(CHECKED, expected_failed_checks=expected_failed_checks, xfail_strict=True)
def test_sklearn_estimator_checks(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning of EM on tiny random data
        check(estimator)


def test_every_expected_failure_has_a_one_line_reason():
    assert EXPECTED_FAILED_CHECKS
    for name, reason in EXPECTED_FAILED_CHECKS.items():
        assert name.startswith("check_") and reason and "\n" not in reason


@cache
def dataset(n=200, seed=0):
    return sample_dataset(load_world(), n, seed)


def make(cls, ds):
    kw = {"n_init": 2, "random_state": 0} if cls in (ComponentModel, ComponentCV) else {}
    if cls is SimilarityCV:
        kw["random_state"] = 0
    return cls(ds.observations, n_tasks=ds.regions.n_tasks, **kw)


ESTIMATORS = [Similarity, ComponentModel, SingleTask, Pooled, SimilarityCV, ComponentCV]


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_not_fitted_is_sklearns_error_and_an_orl_error(cls):
    est = make(cls, dataset())
    for method in (est.predict_proba, est.transition_table):
        with pytest.raises(NotFittedError) as info:
            method(*([dataset().X] if method == est.predict_proba else []))
        assert isinstance(info.value, OrlError) and "not fitted" in str(info.value)
    with pytest.raises(NotFittedError):
        est.score(dataset().X, dataset().y)


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_fitted_attributes_classes_and_n_features(cls):
    ds = dataset()
    est = make(cls, ds)
    assert not hasattr(est, "n_features_in_") and not hasattr(est, "classes_")
    assert est.fit(ds.X, ds.y) is est
    np.testing.assert_array_equal(est.classes_, np.arange(N_OUTCOMES))
    assert est.n_features_in_ == 2
    assert est.predict_proba(ds.X).shape == (ds.n, len(est.classes_))
    with pytest.raises(OrlError, match="X has 3 features, but .* is expecting 2 features"):
        est.predict_proba(np.c_[ds.X, ds.X[:, :1]])


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_same_numbers_whatever_the_input_container(cls):
    """dtypes, memory layouts, read-only arrays, lists and DataFrames give the same fit; a
    refit on the same data and a pickled copy predict the same; parameters are untouched."""
    ds = dataset()
    ref = make(cls, ds).fit(ds.X, ds.y).predict_proba(ds.X)
    frozen = ds.X.copy()
    frozen.flags.writeable = False
    inputs = [
        ds.X.astype(np.int32),
        ds.X.astype(np.float32),
        np.asfortranarray(ds.X),
        frozen,
        ds.X.tolist(),
    ]
    for X in inputs:
        est = make(cls, ds)
        before = {k: repr(v) for k, v in est.get_params().items()}
        est.fit(X, ds.y.tolist())
        np.testing.assert_array_equal(est.predict_proba(ds.X), ref)
        assert {k: repr(v) for k, v in est.get_params().items()} == before
    est.fit(ds.X, ds.y)  # idempotent
    np.testing.assert_array_equal(est.predict_proba(ds.X), ref)
    twin = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(twin.predict_proba(ds.X), ref)


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_predictions_are_per_row(cls):
    """Predicting a permutation or a subset of the rows gives those rows' predictions."""
    ds = dataset()
    est = make(cls, ds).fit(ds.X, ds.y)
    full = est.predict_proba(ds.X)
    order = np.random.default_rng(0).permutation(ds.n)
    np.testing.assert_array_equal(est.predict_proba(ds.X[order]), full[order])
    np.testing.assert_array_equal(est.predict_proba(ds.X[:7]), full[:7])


def test_dataframe_feature_names_are_kept_and_checked():
    ds = dataset()
    df = pd.DataFrame(ds.X, columns=["task", "action"])
    est = Similarity(ds.observations).fit(df, ds.y)
    np.testing.assert_array_equal(est.feature_names_in_, ["task", "action"])
    swapped = df[["action", "task"]]
    with pytest.raises(OrlError, match="feature names"):
        est.predict_proba(swapped)


@pytest.mark.parametrize(
    "X, y, pattern",
    [
        (lambda X: X.astype(float) * [np.inf, 1], None, "Input X contains infinity"),
        (lambda X: X.astype(complex), None, "Complex data not supported"),
        (lambda X: X[:0], lambda y: y[:0], None),  # no transitions: a valid (empty) dataset
        (lambda X: X[:, :0], None, r"0 feature\(s\)"),
        (lambda X: X[:, :1], None, "n_features = 1"),
        (lambda X: X[:, 0], None, "Expected 2D array"),
        (lambda X: X - 1, None, "Negative values in data passed to X"),
        (None, lambda y: None, "requires y to be passed"),
    ],
)
def test_sklearn_worded_input_errors(X, y, pattern):
    ds = dataset(n=50)
    X = ds.X if X is None else X(ds.X)
    y = ds.y if y is None else y(ds.y)
    est = SingleTask(ds.observations)
    if pattern is None:
        assert est.fit(X, y).predict_proba([[0, 0]]).shape == (1, N_OUTCOMES)
        return
    with pytest.raises(OrlError, match=pattern) as info:
        est.fit(X, y)
    assert "\n" not in str(info.value)


def test_sparse_input_is_refused_as_sklearn_does():
    from scipy import sparse

    ds = dataset(n=50)
    with pytest.raises(TypeError, match="Sparse data") as info:
        SingleTask(ds.observations).fit(sparse.csr_array(ds.X), ds.y)
    assert isinstance(info.value, OrlError)


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_repr_shows_the_observations_shape_not_their_values(cls):
    ds = dataset()
    text = repr(make(cls, ds))
    assert f"observations=<array of shape {ds.observations.shape}, dtype float64>" in text
    assert f"{ds.observations[0, 0]:.4f}"[:5] not in text and len(text) < 400
    assert repr(cls()) == f"{cls.__name__}()"


def test_neg_log_loss_scoring():
    """The default scoring is the mean log-likelihood; orl's neg_log_loss equals it, where
    the string 'neg_log_loss' cannot name the outcomes a fold lacks (NaN)."""
    ds = dataset()
    est = Similarity(ds.observations, n_tasks=ds.regions.n_tasks)
    cv = KFold(5, shuffle=True, random_state=0)
    default = cross_val_score(est, ds.X, ds.y, cv=cv)
    np.testing.assert_allclose(
        cross_val_score(est, ds.X, ds.y, cv=cv, scoring=neg_log_loss), default
    )
    assert np.isfinite(default).all()
    search = GridSearchCV(est, {"sigma": [1.0, 2.5]}, cv=cv, scoring=neg_log_loss).fit(ds.X, ds.y)
    assert search.best_params_["sigma"] in (1.0, 2.5) and np.isfinite(search.best_score_)
    assert clone(search.best_estimator_).get_params()["sigma"] == search.best_params_["sigma"]
