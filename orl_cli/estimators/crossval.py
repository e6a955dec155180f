"""Cross-validation of Sim(sigma) and Comp(M, reg) (DESIGN.md: 5-fold over transitions).

Folds are those of scikit-learn's ``KFold(shuffle=True, random_state=seed)`` (made here, the
same indices, so that a fit does not import scikit-learn); the score of a candidate
is the mean over folds of the mean held-out log-likelihood of its predictive distribution, as
``GridSearchCV(est, grid, cv=KFold(...))`` computes it; the best wins, ties going to the
simpler candidate (candidates are listed simplest first). Every fold and grid point is fitted
in one batched pass (for Comp, one EM loop per M; for Sim, one pass over the kernel for every
sigma and fold); then the chosen candidate alone is refitted on all the data, as
``GridSearchCV(refit=True)`` does. ``benchmarks/bench.py`` shows why this path exists. The
candidates' tables are scored one candidate at a time, so that no more than one candidate's
(F, n_tasks, 4, 9) tables are held at once.
"""

from __future__ import annotations

import numbers

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.threads import single_threaded
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

from .base import (
    SMOOTHING,
    TransitionEstimator,
    check_observations,
    check_positive,
    single_task_rows,
    smooth,
    with_own_rows,
)
from .components import (
    MAX_ITER,
    N_INIT,
    TOL,
    ComponentModel,
    check_em_params,
    em_fit,
    em_options,
    mixture_counts,
    usable_init,
)
from .kernel import kernel_sums, used_columns
from .similarity import Similarity, kernel_counts

TIE_RTOL = 1e-9
# DESIGN.md's CV: 5 folds; Sim(CV) sigma grid; Comp(CV) M and reg grids
N_FOLDS = 5
SIGMA_GRID = (1.5, 3.0, 4.5, 6.0, 10.0)
M_GRID = (1, 2, 3)
REG_GRID = (1e-3, 1e-1, 1.0)


def fold_indices(n: int, n_folds: int, seed):
    """(train, test) index pairs of a shuffled K-fold split: those of scikit-learn's
    ``KFold(n_folds, shuffle=True, random_state=seed).split`` (sorted indices; the first
    ``n % n_folds`` test folds one longer)."""
    check_positive(n_folds, "n_folds", integer=True)
    if n_folds < 2:
        raise OrlError(f"n_folds = {n_folds}: cross-validation needs at least 2 folds")
    if n < n_folds:
        raise OrlError(f"{n} transitions are too few for {n_folds}-fold cross-validation")
    n_folds = int(n_folds)
    order = np.arange(n)
    _random_state(seed).shuffle(order)
    sizes = np.full(n_folds, n // n_folds)
    sizes[: n % n_folds] += 1
    folds, start = [], 0
    for size in sizes:
        test = np.zeros(n, dtype=bool)
        test[order[start : start + size]] = True
        folds.append((np.flatnonzero(~test), np.flatnonzero(test)))
        start += size
    return folds


def _random_state(seed) -> np.random.RandomState:
    """scikit-learn's ``check_random_state``: None is NumPy's global RandomState."""
    if seed is None:
        return np.random.mtrand._rand
    if isinstance(seed, numbers.Integral):
        return np.random.RandomState(seed)
    if isinstance(seed, np.random.RandomState):
        return seed
    raise OrlError(f"random_state = {seed!r} is invalid: give an integer seed or None")


def select_best(scores: np.ndarray) -> int:
    """Index of the best score; near-ties go to the earliest (simplest) candidate."""
    scores = np.asarray(scores)
    best = np.nanmax(scores)
    return int(np.flatnonzero(scores >= best - TIE_RTOL * max(1.0, abs(best)))[0])


class _CrossValidated(TransitionEstimator):
    """Shared fit: per-fold counts -> candidate tables (hook) -> held-out scores -> choice."""

    def _candidates(self) -> list[dict]:
        raise NotImplementedError

    def _tables(self, counts, obs, candidates):
        """Iterate over the candidates in order: the (F, n_tasks, 4, 9) tables of each on the
        F folds."""
        raise NotImplementedError

    def _refit(self, counts, obs, best: dict):
        """(n_tasks, 4, 9) table of the chosen candidate on all the data."""
        raise NotImplementedError

    @single_threaded
    def fit(self, X, y):
        obs, X, y = self._prepare(X, y)
        folds = fold_indices(len(X), self.n_folds, self.random_state)
        counts = np.stack([self._counts(X[tr], y[tr]) for tr, _ in folds])
        cands = self._candidates()
        scores = np.zeros((len(cands), len(folds)))
        for c, tables in enumerate(self._tables(counts, obs, cands)):
            for f, (_, te) in enumerate(folds):
                scores[c, f] = np.log(tables[f, X[te, 0], X[te, 1], y[te]]).mean()
        self.candidates_ = cands
        self.cv_scores_ = scores.mean(axis=1)
        best = select_best(self.cv_scores_)
        self.best_params_ = cands[best]
        self.counts_ = self._counts(X, y)
        self.table_ = self._refit(self.counts_, obs, self.best_params_)
        return self

    def chosen_params(self):
        return dict(self.best_params_)


class SimilarityCV(_CrossValidated):
    """Sim(CV): sigma chosen by K-fold CV from ``sigmas`` (larger sigma = simpler)."""

    def __init__(
        self,
        observations=None,
        sigmas=SIGMA_GRID,
        n_folds=N_FOLDS,
        smoothing=SMOOTHING,
        random_state=None,
        n_tasks=None,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.sigmas = sigmas
        self.n_folds = n_folds
        self.smoothing = smoothing
        self.random_state = random_state
        self.n_tasks = n_tasks

    def _check_params(self):
        super()._check_params()
        if len(self.sigmas) == 0:
            raise OrlError("sigmas is empty: give at least one kernel width")
        for s in self.sigmas:
            check_positive(s, "sigma", strict=True)

    def _candidates(self):
        return [{"sigma": float(s)} for s in sorted(self.sigmas, reverse=True)]

    def _tables(self, counts, obs, candidates):
        """One pass over the kernel for every sigma and fold: the folds' counts side by side
        as the columns of ``kernel_sums``. Eq. 2 is linear in the counts and every transition
        is in F - 1 training folds, so the full data's weighted counts, for the refit, are the
        folds' sum over F - 1."""
        F, U, lam = len(counts), len(obs), self.smoothing
        C = counts.shape[-2] * counts.shape[-1]  # the cells: A actions x K outcomes
        cols = np.moveaxis(counts[:, :U].reshape(F, U, C), 0, 1).reshape(U, F * C)
        used = used_columns(cols)
        sigmas = [c["sigma"] for c in candidates]
        sums = kernel_sums(obs, sigmas, cols[:, used])  # (S, U, used)
        self._full_sums = {}
        for s, sigma in enumerate(sigmas):
            weighted = np.zeros((U, F * C))
            weighted[:, used] = sums[s]
            weighted = weighted.reshape(U, F, counts.shape[-2], -1)
            self._full_sums[sigma] = weighted.sum(axis=1) / (F - 1)
            tables = np.empty(counts.shape)
            for f in range(F):
                tables[f, :U] = smooth(weighted[:, f], lam)
                single_task_rows(tables[f], counts[f], U, lam)
            yield tables

    def _refit(self, counts, obs, best):
        full = (getattr(self, "_full_sums", None) or {}).get(best["sigma"])
        self._full_sums = None
        if full is None:  # no cross-validation pass before (not in fit)
            return Similarity(sigma=best["sigma"], smoothing=self.smoothing)._estimate(counts, obs)
        table = np.empty(counts.shape)
        table[: len(obs)] = smooth(full, self.smoothing)
        return single_task_rows(table, counts, len(obs), self.smoothing)

    def shared_counts(self):
        self._check_fitted()
        obs = check_observations(self.observations)
        sigma = self.best_params_["sigma"]
        return with_own_rows(kernel_counts(self.counts_, obs, sigma), self.counts_)


class ComponentCV(_CrossValidated):
    """Comp(CV): M and reg chosen by K-fold CV (simpler = fewer components, then larger reg).

    Parameters as ``ComponentModel``, with the grids ``n_components_grid`` and ``regs``;
    with ``warm_start`` every fold and grid point starts from its solution in the previous fit
    (one EM run each instead of ``n_init`` restarts), and the refit of the chosen candidate
    from its previous refit (or, when the choice changed, from its fit on the first fold).
    Attributes ``converged_``, ``n_iter_``, ``lower_bound_``, ``beta_``, ``gate_``,
    ``posterior_`` are those of the chosen fit; ``gating_`` is the gating used ('softmax' or
    'naive-bayes', ``gating='auto'`` resolved); ``cv_solutions_`` maps M to the folds' and
    grid points' solutions (an ``EMInit``).
    """

    def __init__(
        self,
        observations=None,
        n_components_grid=M_GRID,
        regs=REG_GRID,
        n_folds=N_FOLDS,
        gating="auto",
        predictive="prior",
        n_init=N_INIT,
        tol=TOL,
        max_iter=MAX_ITER,
        smoothing=SMOOTHING,
        random_state=None,
        n_tasks=None,
        warm_start=False,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.n_components_grid = n_components_grid
        self.regs = regs
        self.n_folds = n_folds
        self.gating = gating
        self.predictive = predictive
        self.n_init = n_init
        self.tol = tol
        self.max_iter = max_iter
        self.smoothing = smoothing
        self.random_state = random_state
        self.n_tasks = n_tasks
        self.warm_start = warm_start

    def _check_params(self):
        super()._check_params()
        check_em_params(self)
        if not len(self.n_components_grid) or not len(self.regs):
            raise OrlError("the grids n_components_grid and regs must not be empty")
        for m in self.n_components_grid:
            check_positive(m, "n_components (M)", integer=True)
        for r in self.regs:
            check_positive(r, "reg", strict=False)

    def _candidates(self):
        return [
            {"M": int(m), "reg": float(r)}
            for m in sorted(set(self.n_components_grid))
            for r in sorted(set(self.regs), reverse=True)
        ]

    def _tables(self, counts, obs, candidates):
        U = len(obs)
        if U == 0:
            raise OrlError("Comp(CV) needs observations of at least one region")
        F, shape = counts.shape[0], counts.shape[1:]
        base = np.empty((F, *shape))
        for f in range(F):
            single_task_rows(base[f], counts[f], U, self.smoothing)
        solutions = {}
        previous = getattr(self, "cv_solutions_", {}) if self.warm_start else {}
        for m in sorted({c["M"] for c in candidates}):
            regs = [c["reg"] for c in candidates if c["M"] == m]
            res = em_fit(
                counts[:, :U].reshape(F, U, -1),
                obs,
                m,
                regs,
                init=usable_init(previous.get(m), F, len(regs), self, obs, M=m),
                n_outcomes=counts.shape[-1],
                **em_options(self),
            )
            solutions[m] = res.solution
            region = res.region_tables(self.predictive).reshape(F, len(regs), U, *shape[1:])
            for g in range(len(regs)):
                t = base.copy()
                t[:, :U] = region[:, g]
                yield t
        self.cv_solutions_ = solutions

    def _refit_init(self, obs, best):
        """The warm start of the chosen candidate's refit: its previous refit if it was
        chosen last time too, else its fit on the first fold of this cross-validation; None
        (random restarts) on the first fit."""
        if not hasattr(self, "em_solution_params_"):
            return None
        if self.em_solution_params_ == best:
            init = usable_init(self.em_solution_, 1, 1, self, obs, M=best["M"])
            if init is not None:
                return init
        regs = [c["reg"] for c in self.candidates_ if c["M"] == best["M"]]
        g = regs.index(best["reg"])
        return self.cv_solutions_[best["M"]].select(slice(0, 1), slice(g, g + 1))

    def _refit(self, counts, obs, best):
        """ComponentModel with the chosen M and reg; its warning, if any, is the fit's."""
        shared = ("gating", "predictive", "n_init", "tol", "max_iter", "smoothing", "random_state")
        params = {k: getattr(self, k) for k in shared}
        one = ComponentModel(n_components=best["M"], reg=best["reg"], **params)
        init = self._refit_init(obs, best) if self.warm_start else None
        table = one._estimate(counts, obs, init=init)
        self.converged_, self.n_iter_ = one.converged_, one.n_iter_
        self.lower_bound_, self.gating_ = one.lower_bound_, one.gating_
        self.beta_, self.gate_, self.posterior_ = one.beta_, one.gate_, one.posterior_
        self.em_solution_, self.em_solution_params_ = one.em_solution_, dict(best)
        return table

    def chosen_params(self):
        return {**self.best_params_, "gating": self.gating_}

    def shared_counts(self):
        self._check_fitted()
        return mixture_counts(self.counts_, self.gate_, self.posterior_, self.predictive)
