"""Reference implementations written the straightforward way, to check and time ``orl_cli``.

This is Comp(M) with softmax gating as a researcher would first write it: one restart after
another in a Python loop, the E-step posterior per region by ``scipy.special.logsumexp``, the
beta M-step in closed form and the gating M-step by scikit-learn's ``LogisticRegression``
refitted (to a tight tolerance) on every M-step, with the soft targets as sample weights.
Comp(CV) is ``GridSearchCV`` over that estimator. It climbs the same objective as
``orl_cli.estimators.components`` (DESIGN.md, Comp(M)),

    sum_u log sum_m P(m | phi(u)) prod_{t in D_u} beta_m[a_t, o_t]
        - reg/2 sum_m ||alpha_m||^2 + lambda sum_m,a,o log beta_m[a, o],

over the regions with data, from the same initial responsibilities
(``initial_responsibilities``), with the same stopping rule (gain < tol per transition) and
the same restart choice (first best). Only the M-step of the gating differs: an exact solve
here, a few safeguarded Newton steps there (a generalized EM), so both should land on the
same local optimum and their tables agree closely but not bit for bit.

Nothing here is used by ``orl``; ``benchmarks/bench.py`` imports it.
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GridSearchCV, KFold

from orl_cli.estimators.components import initial_responsibilities

N_ACTIONS, N_OUTCOMES = 4, 9


def count_table(X, y, n_tasks):
    """(n_tasks, 4, 9) counts, one transition at a time."""
    c = np.zeros((n_tasks, N_ACTIONS, N_OUTCOMES))
    for (task, action), outcome in zip(np.asarray(X), np.asarray(y), strict=True):
        c[task, action, outcome] += 1
    return c


def smooth(c, lam):
    return (c + lam) / (c.sum(axis=-1, keepdims=True) + N_OUTCOMES * lam)


class _NaiveEstimator(BaseEstimator):
    """fit(X, y) fills ``table_`` (n_tasks, 4, 9); score = mean log-likelihood (for CV)."""

    def _n_tasks(self, X):
        n = max(len(self.observations), int(self.n_tasks or 0))
        return max(n, int(np.max(X[:, 0])) + 1) if len(X) else n

    def predict_proba(self, X):
        X = np.asarray(X)
        return self.table_[X[:, 0], X[:, 1]]

    def score(self, X, y):
        p = self.predict_proba(X)[np.arange(len(y)), np.asarray(y)]
        return float(np.mean(np.log(p)))


class NaiveSingleTask(_NaiveEstimator):
    def __init__(self, observations=None, smoothing=0.25, n_tasks=None):
        self.observations = observations
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def fit(self, X, y):
        X = np.asarray(X)
        self.table_ = smooth(count_table(X, y, self._n_tasks(X)), self.smoothing)
        return self


class NaivePooled(NaiveSingleTask):
    """Comp(1): all observed regions pooled; tasks in no region by their own counts."""

    def fit(self, X, y):
        X = np.asarray(X)
        c = count_table(X, y, self._n_tasks(X))
        U = len(self.observations)
        self.table_ = smooth(c, self.smoothing)
        self.table_[:U] = smooth(c[:U].sum(axis=0), self.smoothing)
        return self


def _gating_fit(obs, R, reg, lr):
    """Gating M-step: multinomial logistic regression on soft targets R (M, U).

    Each region is repeated M times with label m and sample weight R[m, u]. scikit-learn's
    penalty is 1/(2C) ||coef||^2 (intercept free). For M >= 3 it fits the full softmax,
    penalising every class, as our objective does: C = 1/reg. For M = 2 it fits a binary
    logistic regression on the difference d = alpha_2 - alpha_1; the symmetric softmax
    optimum has alpha_1 = -d/2, alpha_2 = d/2, a penalty reg/4 ||d||^2, hence C = 2/reg.
    """
    M, U = R.shape
    Xr = np.tile(obs, (M, 1))
    yr = np.repeat(np.arange(M), U)
    lr.set_params(C=(2.0 if M == 2 else 1.0) / reg if reg > 0 else np.inf)
    lr.fit(Xr, yr, sample_weight=R.ravel())
    return lr


def _gating_log_proba(lr, X):
    """(U, M) log P(m | phi(u)), in log space (predict_log_proba is log(predict_proba))."""
    z = lr.decision_function(X)
    if z.ndim == 1:  # binary: z = d . x + b, P(m=2) = sigmoid(z)
        return np.column_stack([-np.logaddexp(0.0, z), -np.logaddexp(0.0, -z)])
    return z - logsumexp(z, axis=1, keepdims=True)


def _gating_log_prior(lr, M, reg):
    """-reg/2 sum_m ||alpha_m||^2 of the fitted gating, in the symmetric parameterisation."""
    w = lr.coef_
    if M == 2:  # coef_ is d = alpha_2 - alpha_1, alpha_{1,2} = -/+ d/2
        return -0.5 * reg * 2 * np.sum((w / 2) ** 2)
    return -0.5 * reg * np.sum(w**2)


def naive_em(
    counts,
    obs,
    M,
    reg,
    *,
    lam=0.25,
    n_init=10,
    tol=1e-6,
    max_iter=300,
    seed=None,
    region_loop=False,
):
    """Fit Comp(M) (softmax gating) by EM, one restart at a time; the best restart wins.

    counts (U, 4, 9) of the observed regions, obs (U, K). Returns a dict with beta (M, 4, 9),
    gate (U, M) prior gating of every observed region, objective, n_iter, converged.

    ``region_loop=True`` runs the E-step as a Python loop over regions, one
    ``scipy.special.logsumexp`` call each (the most literal version). With scipy 1.17 one
    call costs about 0.5 ms on this machine, which alone makes a Comp(2) fit take ~30 s and
    Comp(CV) ~30 min, so by default the same posterior is computed with one ``logsumexp``
    over the component axis of all regions; the rest (restarts, sklearn M-step) is unchanged.
    """
    U = len(obs)
    rows = np.flatnonzero(counts.reshape(U, -1).sum(axis=1) > 0)  # regions with data
    c = counts[rows]  # (Ur, 4, 9)
    X = np.asarray(obs, dtype=float)[rows]
    tol_abs = tol * max(counts.sum(), 1.0)
    R0_all = initial_responsibilities(seed, n_init, U, M)  # (n_init, M, U)
    best = None
    for r in range(n_init):
        R = R0_all[r][:, rows]  # (M, Ur)
        lr = LogisticRegression(tol=1e-10, max_iter=10_000, warm_start=True)

        def m_step(R, lr=lr):
            weighted = np.einsum("mu,uao->mao", R, c)
            beta = smooth(weighted, lam)
            if M == 1:
                return beta, None, np.zeros((len(rows), 1)), 0.0
            lr = _gating_fit(X, R, reg, lr)
            return beta, lr, _gating_log_proba(lr, X), _gating_log_prior(lr, M, reg)

        beta, lr_fit, log_gate, log_prior = m_step(R)
        prev, converged, n_iter = -np.inf, False, 0
        for it in range(1, max_iter + 1):
            # E-step: posterior over components of every region with data
            log_beta = np.log(beta)
            obj = log_prior + lam * log_beta.sum()
            if region_loop:
                for i in range(len(rows)):
                    joint = log_gate[i] + (log_beta * c[i]).sum(axis=(1, 2))  # (M,)
                    ll = logsumexp(joint)
                    R[:, i] = np.exp(joint - ll)
                    obj += ll
            else:
                joint = log_gate.T + np.einsum("mao,uao->mu", log_beta, c)  # (M, Ur)
                ll = logsumexp(joint, axis=0)
                R = np.exp(joint - ll)
                obj += ll.sum()
            n_iter = it
            if obj - prev < tol_abs:
                converged, prev = True, obj
                break
            prev = obj
            beta, lr_fit, log_gate, log_prior = m_step(R)
        if best is None or prev > best["objective"]:
            if M == 1:
                gate = np.ones((U, 1))
            else:
                gate = np.exp(_gating_log_proba(lr_fit, np.asarray(obs, dtype=float)))
            best = dict(beta=beta, gate=gate, objective=prev, n_iter=n_iter, converged=converged)
    return best


class NaiveComponentModel(_NaiveEstimator):
    """Comp(M), softmax gating, prior predictive (eq. 4); scikit-learn compatible."""

    def __init__(
        self,
        observations=None,
        n_components=2,
        reg=1e-3,
        n_init=10,
        tol=1e-6,
        max_iter=300,
        smoothing=0.25,
        random_state=None,
        n_tasks=None,
        region_loop=False,
    ):
        self.observations = observations
        self.n_components = n_components
        self.reg = reg
        self.n_init = n_init
        self.tol = tol
        self.max_iter = max_iter
        self.smoothing = smoothing
        self.random_state = random_state
        self.n_tasks = n_tasks
        self.region_loop = region_loop

    def fit(self, X, y):
        X = np.asarray(X)
        obs = np.asarray(self.observations, dtype=float)
        U = len(obs)
        c = count_table(X, y, self._n_tasks(X))
        res = naive_em(
            c[:U],
            obs,
            int(self.n_components),
            float(self.reg),
            lam=self.smoothing,
            n_init=self.n_init,
            tol=self.tol,
            max_iter=self.max_iter,
            seed=self.random_state,
            region_loop=self.region_loop,
        )
        self.beta_, self.gate_ = res["beta"], res["gate"]
        self.lower_bound_, self.n_iter_ = res["objective"], res["n_iter"]
        self.converged_ = res["converged"]
        self.table_ = smooth(c, self.smoothing)  # tasks in no region: single task
        self.table_[:U] = np.einsum("um,mao->uao", self.gate_, self.beta_)
        return self


def naive_component_cv(
    X,
    y,
    observations,
    n_tasks=None,
    seed=None,
    n_components_grid=(1, 2, 3),
    regs=(1e-3, 1e-1, 1.0),
    n_init=10,
    n_folds=5,
    tol=1e-6,
    max_iter=300,
):
    """Comp(CV) by GridSearchCV (5-fold KFold shuffled with the seed, refit on all data).

    The grid lists M ascending and reg descending, so that GridSearchCV's first-best rule
    sends ties to the simpler model, as orl's does. Returns the fitted GridSearchCV.
    """
    est = NaiveComponentModel(
        observations=observations,
        n_init=n_init,
        tol=tol,
        max_iter=max_iter,
        random_state=seed,
        n_tasks=n_tasks,
    )
    grid = {"n_components": sorted(n_components_grid), "reg": sorted(regs, reverse=True)}
    cv = KFold(n_splits=n_folds, shuffle=True, random_state=seed)
    return GridSearchCV(est, grid, cv=cv, refit=True, error_score="raise").fit(X, y)


def sklearn_similarity_cv(
    X, y, observations, n_tasks=None, seed=None, sigmas=(1.5, 3.0, 4.5, 6.0, 10.0), n_folds=5
):
    """Sim(CV) by GridSearchCV over ``orl_cli.estimators.Similarity`` (largest sigma first)."""
    from orl_cli.estimators import Similarity

    est = Similarity(observations=observations, n_tasks=n_tasks)
    cv = KFold(n_splits=n_folds, shuffle=True, random_state=seed)
    grid = {"sigma": sorted(sigmas, reverse=True)}
    return GridSearchCV(est, grid, cv=cv, refit=True, error_score="raise").fit(X, y)


def dense_similarity_cv(X, y, observations, n_tasks, seed, sigmas=(1.5, 3.0, 4.5, 6.0, 10.0)):
    """Sim(CV) as orl computed it before ``orl_cli/estimators/kernel.py``: the whole (U, U)
    kernel rebuilt for every sigma and fold. Returns (cv scores largest sigma first, chosen
    sigma, (n_tasks, 4, 9) refitted table)."""
    from scipy.spatial.distance import cdist

    from orl_cli.estimators.base import single_task_rows, task_counts
    from orl_cli.estimators.base import smooth as smooth_last
    from orl_cli.estimators.crossval import fold_indices, select_best

    obs, U, lam = np.asarray(observations, dtype=float), len(observations), 0.25

    def fit(counts, sigma):
        k = np.exp(-cdist(obs, obs, "sqeuclidean") / float(sigma) ** 2)
        table = np.empty_like(counts)
        table[:U] = smooth_last(np.tensordot(k, counts[:U], axes=1), lam)
        return single_task_rows(table, counts, U, lam)

    order = sorted(sigmas, reverse=True)
    folds = fold_indices(len(X), 5, seed)
    scores = np.zeros((len(order), len(folds)))
    for f, (tr, te) in enumerate(folds):
        counts = task_counts(X[tr, 0], X[tr, 1], y[tr], n_tasks)
        for s, sigma in enumerate(order):
            scores[s, f] = np.log(fit(counts, sigma)[X[te, 0], X[te, 1], y[te]]).mean()
    cv = scores.mean(axis=1)
    best = order[select_best(cv)]
    return cv, best, fit(task_counts(X[:, 0], X[:, 1], y, n_tasks), best)
