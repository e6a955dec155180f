"""Transition estimators (paper section 4): EM, limits, paper-like ordering, scikit-learn
compatibility, general regions (section 3.2), Naive Bayes gating, bad inputs, warnings, and
method-name parsing."""

from __future__ import annotations

import dataclasses
import warnings
from functools import cache

import numpy as np
import pytest
from scipy.special import logsumexp
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV, KFold

import orl_cli.estimators.components as components
from orl_cli.datasets.dataset import sample_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import (
    ComponentCV,
    ComponentModel,
    Pooled,
    Similarity,
    SimilarityCV,
    SingleTask,
    fit_dataset,
    parse_method,
)
from orl_cli.estimators.base import task_counts
from orl_cli.planning.metrics import kl_divergence
from orl_cli.world.files import load_world
from orl_cli.world.regions import RegionMap
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

LAM = 0.25
SMALL_INIT = 3  # restarts where a test does not need the default 10


@cache
def world():
    return load_world()


@cache
def dataset(n=200, seed=0, dim=2, kind="gaussian"):
    return sample_dataset(world(), n, seed, obs_dim=dim, obs_kind=kind)


def region_counts(ds):
    """(1, U, 36) counts of the observed regions, as em_fit takes them."""
    U = len(ds.observations)
    return task_counts(ds.X[:, 0], ds.X[:, 1], ds.y, ds.regions.n_tasks)[:U].reshape(1, U, -1)


def smooth_by_hand(c):
    c = np.asarray(c, dtype=float)
    return (c + LAM) / (c.sum(axis=-1, keepdims=True) + N_OUTCOMES * LAM)


def pair_counts(ds):
    """(n_learnable, 4, 9) raw counts of every learnable pair, computed from the transitions."""
    c = np.zeros((ds.world.n_learnable, N_ACTIONS, N_OUTCOMES))
    np.add.at(c, (ds.world.learnable_index[ds.states], ds.actions, ds.outcomes), 1)
    return c


def mean_kl(method, seeds, **kw):
    kls = []
    for s in seeds:
        ds = dataset(seed=s, **kw)
        probs, _ = fit_dataset(ds, method, seed=s)
        kls.append(kl_divergence(ds.world.true_outcome_probs, probs))
    return float(np.mean(kls))


# --- EM ------------------------------------------------------------------------------------
@pytest.mark.parametrize("M", [2, 3])
@pytest.mark.parametrize("dim", [2, 10])
@pytest.mark.parametrize(
    "kind, gating, regs",
    [("gaussian", "softmax", [1e-3, 1.0]), ("discrete", "naive_bayes", [0.1, 1.0])],
)
def test_em_penalised_objective_never_decreases(kind, gating, regs, dim, M):
    for seed in range(3):
        ds = dataset(seed=seed, dim=dim, kind=kind)
        res = components.em_fit(
            region_counts(ds),
            ds.observations,
            M,
            regs,
            gating=gating,
            n_init=SMALL_INIT,
            seed=seed,
            record=True,
        )
        hist = np.array(res.history)  # (iterations, F, P)
        assert hist.shape[1:] == (1, len(regs) * SMALL_INIT) and len(hist) >= 2
        assert np.isfinite(hist).all()
        step = np.diff(hist, axis=0)
        slack = 1e-9 * np.maximum(1.0, np.abs(hist[1:]))
        assert (step >= -slack).all(), f"objective fell by {-step.min():.3g} (seed {seed})"
        assert (hist[-1] > hist[0]).any(), "EM never improved on its start"
        # the reported fit is the best restart of each grid point, at its final objective
        best = hist[-1].reshape(1, len(regs), SMALL_INIT).max(axis=-1)
        np.testing.assert_array_equal(res.lower_bound, best)


def test_em_objective_is_monotone_in_the_batched_cv_path():
    ds = dataset(seed=1)
    U = len(ds.observations)
    folds = KFold(5, shuffle=True, random_state=1).split(ds.X)
    counts = np.stack(
        [task_counts(ds.X[tr, 0], ds.X[tr, 1], ds.y[tr], U).reshape(U, -1) for tr, _ in folds]
    )
    res = components.em_fit(counts, ds.observations, 2, [1e-3, 0.1], n_init=2, seed=1, record=True)
    hist = np.array(res.history)
    assert hist.shape[1:] == (5, 4)
    assert (np.diff(hist, axis=0) >= -1e-9 * np.abs(hist[1:])).all()


def test_em_objective_is_the_penalised_likelihood():
    """With a tiny reg, the lower bound is sum_u log sum_m P(m|u) prod beta + lam sum log beta
    (the Dirichlet log-prior); the L2 penalty can only lower it, by little."""
    ds = dataset(seed=3)
    c = region_counts(ds)
    reg = 1e-4
    res = components.em_fit(c, ds.observations, 2, [reg], gating="softmax", n_init=3, seed=0)
    log_beta = np.log(res.beta[0, 0])  # (M, 36)
    joint = res.log_gate[0, 0] + log_beta @ c[0].T  # (M, U)
    has_data = c[0].sum(axis=1) > 0
    by_hand = logsumexp(joint, axis=0)[has_data].sum() + LAM * log_beta.sum()
    lb = res.lower_bound[0, 0]
    assert lb <= by_hand + 1e-9
    assert by_hand - lb < 1e-2


@pytest.mark.parametrize("kind", ["gaussian", "discrete"])
def test_best_of_restarts_is_the_best_single_restart(kind, monkeypatch):
    """Restart r of an n_init fit starts from initial_responsibilities(seed, n_init, U, M)[r];
    fitting each start alone must give the same objectives, and the n_init fit the best one."""
    ds = dataset(seed=5, kind=kind)
    c, obs, n_init, M = region_counts(ds), ds.observations, 6, 3
    starts = components.initial_responsibilities(7, n_init, len(obs), M)
    full = components.em_fit(c, obs, M, [0.1], n_init=n_init, seed=7, record=True)
    singles = []
    for r in range(n_init):
        monkeypatch.setattr(
            components, "initial_responsibilities", lambda *a, r=r: starts[r : r + 1]
        )
        singles.append(components.em_fit(c, obs, M, [0.1], n_init=1, seed=7))
    monkeypatch.undo()
    bounds = np.array([s.lower_bound[0, 0] for s in singles])
    np.testing.assert_allclose(full.history[-1][0], bounds, rtol=1e-12)
    assert full.lower_bound[0, 0] == pytest.approx(bounds.max(), rel=1e-12)
    best = singles[int(bounds.argmax())]
    np.testing.assert_allclose(full.beta, best.beta, rtol=1e-10)
    np.testing.assert_allclose(full.log_gate, best.log_gate, atol=1e-10)
    assert np.ptp(bounds) > 0, "restarts should reach different optima on this data"


@pytest.mark.parametrize("kind", ["gaussian", "discrete"])
def test_fit_twice_gives_identical_results(kind):
    ds = dataset(seed=6, kind=kind)
    est = ComponentModel(ds.observations, 2, n_init=SMALL_INIT, random_state=11)
    first = est.fit(ds.X, ds.y).transition_table().copy()
    lb, beta = est.lower_bound_, est.beta_.copy()
    np.testing.assert_array_equal(est.fit(ds.X, ds.y).transition_table(), first)
    assert est.lower_bound_ == lb
    np.testing.assert_array_equal(est.beta_, beta)
    np.testing.assert_array_equal(clone(est).fit(ds.X, ds.y).transition_table(), first)
    cv = ComponentCV(ds.observations, (1, 2), (0.1, 1.0), n_init=2, random_state=3)
    a = cv.fit(ds.X, ds.y).transition_table().copy()
    scores = cv.cv_scores_.copy()
    np.testing.assert_array_equal(cv.fit(ds.X, ds.y).transition_table(), a)
    np.testing.assert_array_equal(cv.cv_scores_, scores)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize(
    "kind, grid, regs",
    [("gaussian", (2, 3), (1e-3, 1.0)), ("discrete", (1, 2), (0.1, 1.0))],
)
def test_batched_cv_equals_fold_by_fold_fits(kind, grid, regs):
    """ComponentCV scores every candidate in one batched EM; the same numbers must come out
    of ComponentModel fitted on each fold's training data with the same seed."""
    seed = 4
    ds = dataset(seed=seed, kind=kind)
    obs = ds.observations
    cv = ComponentCV(obs, grid, regs, n_init=2, random_state=seed).fit(ds.X, ds.y)
    assert [(c["M"], c["reg"]) for c in cv.candidates_] == [
        (m, r) for m in sorted(grid) for r in sorted(regs, reverse=True)
    ]
    folds = list(KFold(5, shuffle=True, random_state=seed).split(ds.X))
    by_hand = []
    for cand in cv.candidates_:
        one = ComponentModel(obs, cand["M"], reg=cand["reg"], n_init=2, random_state=seed)
        scores = [one.fit(ds.X[tr], ds.y[tr]).score(ds.X[te], ds.y[te]) for tr, te in folds]
        by_hand.append(np.mean(scores))
    np.testing.assert_allclose(cv.cv_scores_, by_hand, rtol=0, atol=1e-10)
    assert cv.best_params_ == cv.candidates_[int(np.argmax(by_hand))]
    refit = ComponentModel(
        obs, cv.best_params_["M"], reg=cv.best_params_["reg"], n_init=2, random_state=seed
    ).fit(ds.X, ds.y)
    np.testing.assert_allclose(cv.transition_table(), refit.transition_table(), atol=1e-12)
    assert cv.lower_bound_ == pytest.approx(refit.lower_bound_, rel=1e-12)
    gating = "naive-bayes" if obs.dtype.kind in "iu" else "softmax"
    assert cv.chosen_params() == {**cv.best_params_, "gating": gating} == refit.chosen_params()


def test_cv_ties_go_to_the_simpler_candidate():
    ds = dataset(n=100, seed=0)
    same = np.zeros_like(ds.observations)  # every sigma gives the pooled model
    sim = SimilarityCV(same, sigmas=(1.5, 10.0, 3.0), random_state=0).fit(ds.X, ds.y)
    assert np.ptp(sim.cv_scores_) < 1e-12
    assert sim.best_params_ == {"sigma": 10.0}  # the widest kernel is the simplest
    comp = ComponentCV(ds.observations, (1,), (0.1, 1e-3, 1.0), n_init=2, random_state=0)
    comp.fit(ds.X, ds.y)
    assert np.ptp(comp.cv_scores_) < 1e-12  # one component: reg cannot matter
    assert comp.best_params_ == {"M": 1, "reg": 1.0}  # the strongest penalty is the simplest


# --- limits --------------------------------------------------------------------------------
def test_similarity_limits_are_single_task_and_pooled():
    ds = dataset(seed=0)
    obs, X, y = ds.observations, ds.X, ds.y
    single = SingleTask(obs).fit(X, y).transition_table()
    pooled = Pooled(obs).fit(X, y).transition_table()
    narrow = Similarity(obs, sigma=1e-8).fit(X, y).transition_table()
    wide = Similarity(obs, sigma=1e8).fit(X, y).transition_table()
    np.testing.assert_allclose(narrow, single, rtol=1e-12)
    np.testing.assert_allclose(wide, pooled, rtol=1e-9)
    assert np.abs(single - pooled).max() > 0.1  # the two limits really differ here
    middle = Similarity(obs, sigma=2.5).fit(X, y).transition_table()
    assert np.abs(middle - single).max() > 0.01 and np.abs(middle - pooled).max() > 0.01


def test_pooled_is_the_smoothed_sum_of_all_counts():
    ds = dataset(seed=8)
    pooled = smooth_by_hand(pair_counts(ds).sum(axis=0))  # (4, 9)
    probs, est = fit_dataset(ds, "Comp(1)")
    assert isinstance(est, Pooled)
    np.testing.assert_allclose(probs, np.broadcast_to(pooled, probs.shape), rtol=1e-12)
    # Comp(M=1) through EM is the same model, prior and posterior predictive alike
    for predictive in ("prior", "posterior"):
        one = ComponentModel(ds.observations, 1, n_init=2, predictive=predictive, random_state=0)
        np.testing.assert_allclose(one.fit(ds.X, ds.y).transition_table(), probs, rtol=1e-10)


def test_single_task_is_each_pairs_smoothed_counts():
    ds = dataset(seed=8)
    probs, _ = fit_dataset(ds, "Single task")
    np.testing.assert_allclose(probs, smooth_by_hand(pair_counts(ds)), rtol=1e-12)


@pytest.mark.parametrize("kind", ["gaussian", "discrete"])
def test_huge_reg_makes_the_gating_constant(kind):
    ds = dataset(seed=1, kind=kind)
    small = ComponentModel(ds.observations, 2, reg=0.1, n_init=SMALL_INIT, random_state=0)
    huge = ComponentModel(ds.observations, 2, reg=1e7, n_init=SMALL_INIT, random_state=0)
    small.fit(ds.X, ds.y)
    huge.fit(ds.X, ds.y)
    assert huge.gate_.shape == (len(ds.observations), 2)
    np.testing.assert_allclose(huge.gate_.sum(axis=1), 1.0)
    assert np.ptp(huge.gate_, axis=0).max() < 1e-3
    assert np.ptp(small.gate_, axis=0).max() > 0.5  # the gating is informative otherwise


ALL_METHODS = [
    "Single task",
    "Comp(1)",
    "Comp(2)",
    "Comp(3)",
    "Comp(CV)",
    "Comp(M=2, reg=0.1)",
    "Sim(fixed)",
    "Sim(CV)",
    "Sim(sigma=3)",
    "Comp-post(2)",
    "Comp-post(CV)",
]


@pytest.mark.parametrize("method", ALL_METHODS)
def test_probabilities_are_positive_and_sum_to_one(method):
    ds = dataset(n=100, seed=2)
    probs, est = fit_dataset(ds, method, seed=2)
    assert probs.shape == (ds.world.n_learnable, N_ACTIONS, N_OUTCOMES)
    assert (probs > 0).all()
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0, rtol=1e-12)
    assert est.predict_proba(ds.X).shape == (ds.n, N_OUTCOMES)
    assert np.isfinite(est.score(ds.X, ds.y)) and est.score(ds.X, ds.y) < 0


@pytest.mark.parametrize("method", ["Single task", "Comp(1)", "Comp(2)", "Sim(fixed)"])
def test_no_transitions_give_the_uniform_model(method):
    """N = 0 is a valid dataset (orl data -n 0): smoothing alone gives 1/9 everywhere."""
    ds = dataset(n=0, seed=0)
    probs, _ = fit_dataset(ds, method, seed=0)
    np.testing.assert_allclose(probs, 1.0 / N_OUTCOMES)


# --- the paper's ordering on the default world ------------------------------------------------
def test_kl_ordering_on_the_default_world_2d():
    seeds = range(5)
    kl = {m: mean_kl(m, seeds) for m in ["Single task", "Comp(1)", "Comp(2)", "Sim(fixed)"]}
    assert kl["Comp(2)"] < kl["Comp(1)"] < kl["Single task"], kl
    assert kl["Sim(fixed)"] < kl["Comp(1)"], kl
    # near the paper's Table 1 at N = 200 (1.526, 0.244, 0.080, 0.125)
    assert 1.4 < kl["Single task"] < 1.65 and 0.2 < kl["Comp(1)"] < 0.3
    assert kl["Comp(2)"] < 0.15 and kl["Sim(fixed)"] < 0.17


# --- scikit-learn compatibility ---------------------------------------------------------------
ESTIMATORS = [SingleTask, Pooled, Similarity, ComponentModel, SimilarityCV, ComponentCV]


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_clone_get_params_set_params(cls):
    ds = dataset(n=100, seed=0)
    est = cls(observations=ds.observations, n_tasks=ds.regions.n_tasks)
    params = est.get_params()
    assert params["observations"] is ds.observations  # stored untouched
    assert set(params) == set(cls().get_params())
    twin = clone(est)
    assert twin is not est and not hasattr(twin, "table_")
    for k, v in params.items():
        np.testing.assert_equal(twin.get_params()[k], v)
    assert est.set_params(smoothing=0.5) is est and est.smoothing == 0.5
    if "n_init" in params:
        est.set_params(n_init=2)
    assert est.fit(ds.X, ds.y) is est
    assert hasattr(est, "table_") and hasattr(est, "n_tasks_") and not hasattr(twin, "table_")
    # the new smoothing is used: Single task with lambda = 0.5 by hand
    if cls is SingleTask:
        c = pair_counts(ds)
        np.testing.assert_allclose(
            est.predict_proba(ds.pair_tasks()).reshape(c.shape),
            (c + 0.5) / (c.sum(-1)[..., None] + 4.5),
        )


def test_set_params_changes_the_fit():
    ds = dataset(seed=0)
    est = Similarity(ds.observations, sigma=1.0).fit(ds.X, ds.y)
    t1 = est.transition_table().copy()
    t3 = est.set_params(sigma=3.0).fit(ds.X, ds.y).transition_table()
    np.testing.assert_allclose(t3, Similarity(ds.observations, sigma=3.0).fit(ds.X, ds.y).table_)
    assert np.abs(t1 - t3).max() > 1e-3


def test_params_are_stored_untouched():
    sigmas, grid, regs = (3.0, 1.5), [2, 1], (0.1,)
    assert SimilarityCV(sigmas=sigmas).sigmas is sigmas
    cv = ComponentCV(n_components_grid=grid, regs=regs)
    assert cv.n_components_grid is grid and cv.regs is regs
    cm = ComponentModel(n_components=np.int64(2), reg=1)
    assert type(cm.n_components) is np.int64 and cm.reg == 1 and type(cm.reg) is int


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_gridsearchcv_over_similarity_matches_similarity_cv(seed):
    ds = dataset(seed=seed)
    obs = ds.observations
    cv = SimilarityCV(obs, random_state=seed).fit(ds.X, ds.y)
    grid = [c["sigma"] for c in cv.candidates_]
    assert sorted(grid) == [1.5, 3.0, 4.5, 6.0, 10.0]
    gs = GridSearchCV(
        Similarity(obs),
        {"sigma": grid},
        cv=KFold(5, shuffle=True, random_state=seed),
        error_score="raise",
    ).fit(ds.X, ds.y)
    assert gs.best_params_["sigma"] == cv.best_params_["sigma"]
    scores = dict(
        zip(
            [p["sigma"] for p in gs.cv_results_["params"]],
            gs.cv_results_["mean_test_score"],
            strict=True,
        )
    )
    np.testing.assert_allclose(cv.cv_scores_, [scores[s] for s in grid], rtol=0, atol=1e-8)
    np.testing.assert_allclose(gs.best_estimator_.transition_table(), cv.transition_table())


def test_gridsearchcv_over_component_model_matches_component_cv():
    seed = 4
    ds = dataset(seed=seed)
    obs = ds.observations
    cv = ComponentCV(obs, n_init=2, random_state=seed).fit(ds.X, ds.y)
    gs = GridSearchCV(
        ComponentModel(obs, n_init=2, random_state=seed),
        {"n_components": [1, 2, 3], "reg": [1e-3, 1e-1, 1.0]},
        cv=KFold(5, shuffle=True, random_state=seed),
        error_score="raise",
    ).fit(ds.X, ds.y)
    chosen = gs.best_params_
    assert {"M": chosen["n_components"], "reg": chosen["reg"]} == cv.best_params_
    scores = {
        (p["n_components"], p["reg"]): s
        for p, s in zip(gs.cv_results_["params"], gs.cv_results_["mean_test_score"], strict=True)
    }
    mine = [scores[(c["M"], c["reg"])] for c in cv.candidates_]
    np.testing.assert_allclose(cv.cv_scores_, mine, rtol=0, atol=1e-8)
    np.testing.assert_allclose(gs.best_estimator_.transition_table(), cv.transition_table())


def test_gridsearchcv_over_reg_runs_with_few_restarts():
    ds = dataset(n=100, seed=1)
    gs = GridSearchCV(
        ComponentModel(ds.observations, n_init=1, random_state=0),
        {"reg": [1e-3, 1.0]},
        cv=KFold(3, shuffle=True, random_state=0),
        error_score="raise",
    ).fit(ds.X, ds.y)
    assert gs.best_params_["reg"] in (1e-3, 1.0)
    assert np.isfinite(gs.cv_results_["mean_test_score"]).all()


# --- general regions (paper 3.2) --------------------------------------------------------------
def general_regions(w):
    """Regions of three states over actions up/down; per-state regions over left/right for
    every fourth state; every other pair in no region."""
    L = w.n_learnable
    region = np.full((L, N_ACTIONS), -1)
    ids = np.arange(L)
    multi = ids % 4 != 0
    region[multi, 0] = region[multi, 1] = ids[multi] // 3
    side = ids % 4 == 1
    region[side, 2] = region[side, 3] = L + ids[side]
    used, region_flat = np.unique(region[region >= 0], return_inverse=True)
    out = np.full_like(region, -1)
    out[region >= 0] = region_flat
    return RegionMap(out, len(used))


@cache
def general_dataset(seed=0, n=400):
    w = world()
    return sample_dataset(w, n, seed, regions=general_regions(w))


def test_general_region_map_has_every_kind_of_pair():
    rm = general_dataset().regions
    sizes = np.bincount(rm.region[rm.region >= 0])
    assert (sizes > 0).all() and sizes.max() == 6  # 3 states x 2 actions
    assert (rm.region < 0).sum() > 100  # pairs in no region
    partial = [(r >= 0).any() and (r < 0).any() for r in rm.region]
    assert any(partial)  # states whose actions are only partly in regions
    assert rm.n_tasks == rm.n_regions + (rm.region < 0).sum()


@pytest.mark.parametrize(
    "method",
    ["Single task", "Comp(1)", "Comp(2)", "Comp(CV)", "Sim(fixed)", "Sim(CV)", "Comp-post(2)"],
)
def test_general_regions_end_to_end(method):
    ds = general_dataset()
    rm = ds.regions
    probs, _ = fit_dataset(ds, method, seed=1)
    assert (probs > 0).all()
    np.testing.assert_allclose(probs.sum(-1), 1.0)
    counts = pair_counts(ds)
    none = rm.region < 0
    # pairs in no region: the single-task estimate of their own data, whatever the method
    np.testing.assert_allclose(probs[none], smooth_by_hand(counts[none]), rtol=1e-12)
    # pairs of one region with the same action share one estimate
    for u in range(0, rm.n_regions, 7):
        li, a = np.nonzero(rm.region == u)
        for act in np.unique(a):
            rows = probs[li[a == act], act]
            np.testing.assert_allclose(rows, np.broadcast_to(rows[0], rows.shape), rtol=1e-12)
    if method == "Single task":  # a region pools the counts of all its pairs, per action
        for u in range(rm.n_regions):
            li, a = np.nonzero(rm.region == u)
            for act in np.unique(a):
                pooled = counts[li[a == act], act].sum(axis=0)
                np.testing.assert_allclose(probs[li[a == act][0], act], smooth_by_hand(pooled))
    if method == "Comp(1)":  # all observed regions pooled, per action; nothing from the rest
        for act in range(N_ACTIONS):
            inside = rm.region[:, act] >= 0
            pooled = counts[inside, act].sum(axis=0)
            np.testing.assert_allclose(
                probs[inside, act],
                np.broadcast_to(smooth_by_hand(pooled), probs[inside, act].shape),
            )


def test_general_regions_sharing_helps_the_observed_pairs():
    ds = general_dataset()
    inside = ds.regions.region >= 0
    truth = ds.world.true_outcome_probs
    kl = {}
    for m in ("Single task", "Comp(2)"):
        probs, _ = fit_dataset(ds, m, seed=0)
        kl[m] = kl_divergence(truth[inside], probs[inside])
    assert kl["Comp(2)"] < 0.5 * kl["Single task"], kl


# --- Naive Bayes gating and the posterior predictive ------------------------------------------
def test_naive_bayes_is_the_auto_gating_for_discrete_observations():
    ds = dataset(seed=2, kind="discrete")
    assert ds.observations.dtype.kind in "iu"
    kw = dict(n_components=2, n_init=SMALL_INIT, random_state=0)
    auto = ComponentModel(ds.observations, **kw).fit(ds.X, ds.y).transition_table()
    nb = ComponentModel(ds.observations, gating="naive_bayes", **kw).fit(ds.X, ds.y)
    soft = ComponentModel(ds.observations, gating="softmax", **kw).fit(ds.X, ds.y)
    np.testing.assert_array_equal(auto, nb.transition_table())
    assert np.abs(auto - soft.transition_table()).max() > 1e-6


def test_naive_bayes_beats_pooled_on_discrete_observations():
    seeds = range(5)
    kl1 = mean_kl("Comp(1)", seeds, kind="discrete")
    kl2 = mean_kl("Comp(2)", seeds, kind="discrete")
    assert kl2 < kl1 - 0.03, (kl2, kl1)


@pytest.mark.parametrize("kind", ["gaussian", "discrete"])
def test_posterior_predictive_is_its_own_method(kind):
    ds = dataset(seed=3, kind=kind)
    prior_m, post_m = parse_method("Comp(2)"), parse_method("Comp-post(2)")
    assert post_m.label == "Comp-post(2)" != prior_m.label
    assert post_m.params["predictive"] == "posterior"
    assert prior_m.params.get("predictive", "prior") == "prior"
    prior, est_prior = fit_dataset(ds, prior_m, seed=0)
    post, est = fit_dataset(ds, post_m, seed=0)
    np.testing.assert_array_equal(est.beta_, est_prior.beta_)  # same fit, other predictive
    assert np.abs(prior - post).max() > 1e-3
    # the posterior is Bayes' rule: gate x likelihood of the region's own data
    U = len(ds.observations)
    c = region_counts(ds)[0]  # (U, 36)
    log_lik = c @ np.log(est.beta_.reshape(2, -1)).T  # (U, M)
    bayes = np.exp(
        np.log(est.gate_) + log_lik - logsumexp(np.log(est.gate_) + log_lik, axis=1, keepdims=True)
    )
    np.testing.assert_allclose(est.posterior_, bayes, atol=1e-8)
    assert est.posterior_.shape == (U, 2)
    # regions without data have nothing to condition on: posterior = prior predictive
    empty = c.sum(axis=1) == 0
    assert empty.any() and (~empty).any()
    tasks = ds.regions.tasks
    for u in np.flatnonzero(empty)[:5]:
        li = np.nonzero(tasks == u)[0]
        np.testing.assert_allclose(post[li], prior[li], atol=1e-12)


# --- bad inputs -------------------------------------------------------------------------------
BAD_PARAMS = [
    (lambda o: Similarity(o, sigma=0), "sigma"),
    (lambda o: Similarity(o, sigma=-1.0), "sigma"),
    (lambda o: SimilarityCV(o, sigmas=(1.0, 0.0)), "sigma"),
    (lambda o: SimilarityCV(o, sigmas=()), "sigmas"),
    (lambda o: ComponentModel(o, n_components=0), "n_components"),
    (lambda o: ComponentModel(o, n_components=1.5), "n_components"),
    (lambda o: ComponentModel(o, reg=-0.1), "reg"),
    (lambda o: ComponentModel(o, n_init=0), "n_init"),
    (lambda o: ComponentModel(o, max_iter=0), "max_iter"),
    (lambda o: ComponentModel(o, gating="logistic"), "gating"),
    (lambda o: ComponentModel(o, predictive="both"), "predictive"),
    (lambda o: ComponentModel(o, gating="naive_bayes"), "integer"),
    (lambda o: ComponentCV(o, n_components_grid=(0, 2)), "n_components"),
    (lambda o: ComponentCV(o, regs=(-1.0,)), "reg"),
    (lambda o: ComponentCV(o, n_init=0), "n_init"),
    (lambda o: ComponentCV(o, n_folds=1), "folds"),
    (lambda o: SingleTask(o, smoothing=0), "smoothing"),
]


@pytest.mark.parametrize("make, word", BAD_PARAMS)
def test_bad_parameters_raise_orl_error(make, word):
    ds = dataset(n=50, seed=0)
    with pytest.raises(OrlError, match=word):
        make(ds.observations).fit(ds.X, ds.y)


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_bad_observations_raise_orl_error(cls):
    ds = dataset(n=50, seed=0)
    nan = ds.observations.copy()
    nan[5, 1] = np.nan
    with pytest.raises(OrlError, match="NaN"):
        cls(nan).fit(ds.X, ds.y)
    with pytest.raises(OrlError, match="2-D"):
        cls(ds.observations[:, 0]).fit(ds.X, ds.y)
    with pytest.raises(OrlError, match="numeric"):
        cls(np.full((3, 2), "a")).fit(ds.X, ds.y)


@pytest.mark.parametrize("rows", [-1, +1])
def test_fit_dataset_refuses_observations_that_do_not_match_the_regions(rows):
    """One observation row per region: a missing or extra row would silently turn a region
    into a single-task pair (or a pair in no region into a phantom region)."""
    ds = general_dataset()
    obs = ds.observations[:rows] if rows < 0 else np.vstack([ds.observations, [[0.0, 0.0]]])
    with pytest.raises(OrlError, match="region"):
        fit_dataset(dataclasses.replace(ds, observations=obs), "Sim(fixed)")


def test_fit_dataset_with_nan_observations_raises():
    ds = dataset(n=50, seed=0)
    obs = ds.observations.copy()
    obs[0, 0] = np.nan
    with pytest.raises(OrlError, match="NaN"):
        fit_dataset(dataclasses.replace(ds, observations=obs), "Comp(2)")


@pytest.mark.parametrize(
    "X, y, word",
    [
        (lambda X: X[:, 0], lambda y: y, "shape"),
        (lambda X: np.c_[X, X[:, :1]], lambda y: y, "shape"),
        (lambda X: X + 0.5, lambda y: y, "integer"),
        (lambda X: np.where(np.arange(len(X))[:, None] == 0, -1, X), lambda y: y, "negative"),
        (lambda X: X * [1, 0] + [0, 4], lambda y: y, "action"),
        (lambda X: X, lambda y: np.where(np.arange(len(y)) == 3, 9, y), "0..8"),
        (lambda X: X, lambda y: np.where(np.arange(len(y)) == 3, -1, y), "0..8"),
        (lambda X: X, lambda y: y + 0.5, "0..8"),
        (lambda X: X, lambda y: y[:-1], "inconsistent numbers of samples"),
        (lambda X: X, lambda y: y[:, None] * [1, 1], "1d array"),
        (lambda X: X.astype(float) * [np.nan, 1], lambda y: y, "Input X contains NaN"),
        (lambda X: X, lambda y: y * np.inf, "Input y contains"),
    ],
)
@pytest.mark.parametrize("cls", [SingleTask, ComponentModel, ComponentCV])
def test_bad_X_or_y_raise_orl_error(cls, X, y, word):
    ds = dataset(n=50, seed=0)
    with pytest.raises(OrlError, match=word):
        cls(ds.observations).fit(X(ds.X), y(ds.y))


def test_prediction_errors():
    ds = dataset(n=50, seed=0)
    with pytest.raises(OrlError, match="not fitted"):
        Similarity(ds.observations).predict_proba(ds.X)
    est = Pooled(ds.observations).fit(ds.X, ds.y)
    with pytest.raises(OrlError, match="task 999"):
        est.predict_proba([[999, 0]])
    with pytest.raises(OrlError, match="too few"):
        SimilarityCV(ds.observations).fit(ds.X[:3], ds.y[:3])
    with pytest.raises(OrlError, match="at least one region"):
        ComponentModel(None).fit(ds.X, ds.y)


def test_model_of_another_world_is_refused(tmp_path):
    from orl_cli.datasets.modelfile import read_model, write_model
    from orl_cli.world.worlds import World

    ds = dataset(n=50, seed=0)
    probs, est = fit_dataset(ds, "Sim(fixed)")
    path = tmp_path / "m.parquet"
    write_model(path, ds.world, probs, "Sim(fixed)", est.chosen_params())
    back, meta = read_model(path, ds.world)
    np.testing.assert_allclose(back, probs)
    assert meta["method"] == "Sim(fixed)" and meta["params"] == {"sigma": 2.5}
    other = World(("######", "#...G#", "#.~~.#", "#S...#", "######"))
    with pytest.raises(OrlError, match="another world"):
        read_model(path, other)


@pytest.mark.parametrize("reg", [0.0, 1e-6])
def test_tiny_or_zero_reg_fits(reg):
    """reg >= 0 is accepted (unpenalised gating at 0), so it must fit, not crash in Newton."""
    ds = dataset(seed=0)
    est = ComponentModel(ds.observations, 2, reg=reg, n_init=SMALL_INIT, random_state=0)
    table = est.fit(ds.X, ds.y).transition_table()
    assert np.isfinite(table).all() and (table > 0).all()
    np.testing.assert_allclose(table.sum(-1), 1.0)


# --- convergence warnings ---------------------------------------------------------------------
def _convergence_warnings(fit):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit()
    return [w for w in caught if issubclass(w.category, ConvergenceWarning)]


@pytest.mark.parametrize(
    "cls, kw", [(ComponentModel, {}), (ComponentCV, {"n_components_grid": (2, 3)})]
)
def test_convergence_warning_once_when_max_iter_is_tiny(cls, kw):
    ds = dataset(n=100, seed=0)
    est = cls(ds.observations, n_init=2, max_iter=2, random_state=0, **kw)
    caught = _convergence_warnings(lambda: est.fit(ds.X, ds.y))
    assert len(caught) == 1
    assert "max_iter" in str(caught[0].message)
    assert caught[0].filename == __file__  # points at the caller's fit, not into orl_cli
    assert est.converged_ is False and est.n_iter_ == 2
    fine = cls(ds.observations, n_init=2, random_state=0, **kw)
    assert _convergence_warnings(lambda: fine.fit(ds.X, ds.y)) == []
    assert fine.converged_ is True and 2 < fine.n_iter_ < fine.max_iter


# --- method names ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, label, cls, params",
    [
        ("Single task", "Single task", SingleTask, {}),
        ("  SINGLE   TASK ", "Single task", SingleTask, {}),
        ("comp(1)", "Comp(1)", Pooled, {}),
        ("Comp(M=1)", "Comp(1)", Pooled, {}),
        ("COMP(2)", "Comp(2)", ComponentModel, {"n_components": 2, "reg": 1e-3}),
        ("Comp(3)", "Comp(3)", ComponentModel, {"n_components": 3, "reg": 1e-3}),
        ("comp(cv)", "Comp(CV)", ComponentCV, {}),
        (
            "Comp(M=2, reg=0.1)",
            "Comp(M=2, reg=0.1)",
            ComponentModel,
            {"n_components": 2, "reg": 0.1},
        ),
        (
            "comp(m=2,REG=0.1)",
            "Comp(M=2, reg=0.1)",
            ComponentModel,
            {"n_components": 2, "reg": 0.1},
        ),
        ("Comp(M=2, reg=1e-3)", "Comp(2)", ComponentModel, {"n_components": 2, "reg": 1e-3}),
        ("Comp(M=3)", "Comp(3)", ComponentModel, {"n_components": 3, "reg": 1e-3}),
        ("sim(FIXED)", "Sim(fixed)", Similarity, {"sigma": 2.5}),
        ("Sim(cv)", "Sim(CV)", SimilarityCV, {}),
        ("Sim(sigma=3)", "Sim(sigma=3)", Similarity, {"sigma": 3.0}),
        ("SIM(Sigma=3.0)", "Sim(sigma=3)", Similarity, {"sigma": 3.0}),
        ("Sim(3)", "Sim(sigma=3)", Similarity, {"sigma": 3.0}),
        (
            "Comp-post(2)",
            "Comp-post(2)",
            ComponentModel,
            {"n_components": 2, "predictive": "posterior"},
        ),
        ("comp-post(cv)", "Comp-post(CV)", ComponentCV, {"predictive": "posterior"}),
        # gating, and the folds and grids of the CV methods (defaults left out of the label)
        (
            "Comp(2, gating=naive_bayes)",
            "Comp(M=2, gating=naive-bayes)",
            ComponentModel,
            {"n_components": 2, "reg": 1e-3, "gating": "naive-bayes"},
        ),
        ("Comp(M=2, reg=0.001, gating=auto)", "Comp(2)", ComponentModel, {"n_components": 2}),
        ("Comp(M=1, gating=softmax)", "Comp(1)", Pooled, {}),
        (
            "comp(cv,folds=3,m=1..4,reg=[1,0.01])",
            "Comp(CV, folds=3, M=1..4, reg=[0.01, 1])",
            ComponentCV,
            {"n_folds": 3, "n_components_grid": (1, 2, 3, 4), "regs": (0.01, 1.0)},
        ),
        ("Comp(CV, folds=5, M=[1, 2, 3], reg=[1, 0.1, 0.001])", "Comp(CV)", ComponentCV, {}),
        ("Comp(CV, M=[1, 3])", "Comp(CV, M=[1, 3])", ComponentCV, {"n_components_grid": (1, 3)}),
        (
            "Comp-post(CV, reg=0.1, gating=softmax)",
            "Comp-post(CV, reg=0.1, gating=softmax)",
            ComponentCV,
            {"regs": (0.1,), "gating": "softmax", "predictive": "posterior"},
        ),
        (
            "Sim(CV, sigma=[4, 1, 2])",
            "Sim(CV, sigma=[1, 2, 4])",
            SimilarityCV,
            {"sigmas": (1, 2, 4)},
        ),
        ("Sim(CV, folds=10)", "Sim(CV, folds=10)", SimilarityCV, {"n_folds": 10}),
        ("Sim(CV, sigma=[1.5, 3, 4.5, 6, 10])", "Sim(CV)", SimilarityCV, {}),
    ],
)
def test_parse_method(name, label, cls, params):
    m = parse_method(name)
    assert m.label == label and m.cls is cls
    assert {k: m.params[k] for k in params} == params
    assert parse_method(m.label) == m  # canonical labels parse to themselves
    est = m.make(np.zeros((2, 2)), n_tasks=5, seed=9)
    assert isinstance(est, cls) and est.n_tasks == 5
    for k, v in params.items():
        assert est.get_params()[k] == v
    if "random_state" in est.get_params():
        assert est.random_state == 9


@pytest.mark.parametrize(
    "name, word",
    [
        ("Foo", "valid forms"),
        ("Comp", "valid forms"),
        ("Comp()", "valid forms"),
        ("Comp(reg=0.1)", "valid forms"),
        ("Comp(M=2, sigma=1)", "valid forms"),
        ("Sim(x=1)", "valid forms"),
        ("Sim(sigma=abc)", "valid forms"),
        ("Comp(0)", "at least 1"),
        ("Comp(M=0)", "at least 1"),
        ("Comp(M=2.5)", "whole number"),
        ("Comp(M=2, reg=-0.1)", "non-negative"),
        ("Sim(sigma=0)", "positive"),
        ("Sim(sigma=-2)", "positive"),
        ("Sim(-2)", "positive"),
        ("Comp(M=inf)", "M"),
        ("Comp(M=nan)", "M"),
        ("Comp(M=2, gating=logit)", "unknown gating 'logit'"),
        ("Comp(2, M=3)", "valid forms"),
        ("Comp(2, folds=3)", r"folds is a setting of Comp\(CV\)"),
        ("Sim(3, folds=3)", r"folds is a setting of Sim\(CV\)"),
        ("Comp(CV, folds=1)", "at least 2"),
        ("Comp(CV, M=0..3)", "at least 1"),
        ("Comp(CV, M=3..1)", "a <= b"),
        ("Comp(CV, M=1..1000)", "too long a grid"),
        ("Comp(CV, reg=0.1..1)", "valid forms"),
        ("Comp(CV, reg=1..3)", "a list"),
        ("Comp(CV, reg=[])", "empty grid"),
        ("Comp(CV, reg=[0.1, 0.1])", "twice"),
        ("Comp(CV, reg=[0.1, -1])", "non-negative"),
        ("Comp(CV, M=[1, 2)", "valid forms"),
        ("Sim(CV, sigma=[1, 0])", "positive"),
        ("Sim(CV, sigma=[1, 2], sigma=3)", "twice"),
        ("Sim(fixed, sigma=2)", "valid forms"),
    ],
)
def test_parse_method_errors(name, word):
    with pytest.raises(OrlError, match=word) as info:
        parse_method(name)
    assert "\n" not in str(info.value)
    assert repr(name) in str(info.value)


@pytest.mark.parametrize("offset, reg", [(1e4, 0.0), (1e5, 1e-6), (1e6, 1e-4)])
def test_badly_scaled_observations_do_not_break_the_gating_newton_step(offset, reg):
    """A large common offset makes the gating Hessian huge and near singular: the ridge is
    relative to its scale, and a singular system falls back to the bound step."""
    ds = dataset(n=2000, seed=3)
    est = ComponentModel(ds.observations + offset, 4, reg=reg, n_init=3, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        table = est.fit(ds.X, ds.y).transition_table()
    assert np.isfinite(est.lower_bound_) and np.all(table > 0)
    np.testing.assert_allclose(table.sum(axis=-1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("max_iter", [2, 7, 100])
def test_reported_posterior_and_bound_belong_to_the_returned_parameters(max_iter):
    """Stopped at max_iter or converged, the posterior (and so the objective and the choice of
    restart) is the E-step of the returned beta and gating, not of the step before."""
    ds = dataset(n=200, seed=2)
    U = len(ds.observations)
    counts = task_counts(ds.X[:, 0], ds.X[:, 1], ds.y, ds.regions.n_tasks)[:U].reshape(1, U, -1)
    res = components.em_fit(counts, ds.observations, 3, [1e-3], n_init=3, seed=0, max_iter=max_iter)
    joint = np.log(res.beta[0, 0]) @ counts[0].T + res.log_gate[0, 0]  # (M, U)
    seen = counts[0].sum(-1) > 0
    post = np.exp(joint - logsumexp(joint, axis=0))
    np.testing.assert_allclose(res.posterior[0, 0][:, seen], post[:, seen], atol=1e-10)
