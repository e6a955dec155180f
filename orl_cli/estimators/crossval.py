"""Cross-validation of Sim(sigma) and Comp(M, reg) (DESIGN.md: 5-fold over transitions).

Folds are scikit-learn's ``KFold(shuffle=True, random_state=seed)``; the score of a candidate
is the mean over folds of the mean held-out log-likelihood of its predictive distribution, as
``GridSearchCV(est, grid, cv=KFold(...))`` computes it; the best wins, ties going to the
simpler candidate (candidates are listed simplest first). Every fold and grid point is fitted
in one batched pass (for Comp, one EM loop per M), and the full-data fit rides along as an
extra fold, so no refit is needed. ``benchmarks/bench.py`` shows why this path exists.
"""

from __future__ import annotations

import numpy as np
from sklearn.model_selection import KFold

from ..errors import OrlError
from ..threads import single_threaded
from .base import (
    N_CELLS,
    SMOOTHING,
    TransitionEstimator,
    check_positive,
    single_task_rows,
    task_counts,
)
from .components import (
    MAX_ITER,
    N_INIT,
    TOL,
    check_em_params,
    em_fit,
    em_options,
    warn_unconverged,
)
from .similarity import Similarity

TIE_RTOL = 1e-9


def fold_indices(n: int, n_folds: int, seed):
    """(train, test) index pairs of a shuffled K-fold split."""
    check_positive(n_folds, "n_folds", integer=True)
    if n_folds < 2:
        raise OrlError(f"n_folds = {n_folds}: cross-validation needs at least 2 folds")
    if n < n_folds:
        raise OrlError(f"{n} transitions are too few for {n_folds}-fold cross-validation")
    return list(KFold(n_splits=int(n_folds), shuffle=True, random_state=seed).split(np.arange(n)))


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
        """(n_candidates, F + 1, n_tasks, 4, 9); the last fold is the full data."""
        raise NotImplementedError

    @single_threaded
    def fit(self, X, y):
        obs, X, y = self._prepare(X, y)
        folds = fold_indices(len(X), self.n_folds, self.random_state)
        train = [tr for tr, _ in folds] + [np.arange(len(X))]
        counts = np.stack([task_counts(X[i, 0], X[i, 1], y[i], self.n_tasks_) for i in train])
        cands = self._candidates()
        tables = self._tables(counts, obs, cands)
        scores = np.zeros((len(cands), len(folds)))
        for f, (_, te) in enumerate(folds):
            p = tables[:, f, X[te, 0], X[te, 1], y[te]]
            scores[:, f] = np.log(p).mean(axis=1)
        self.candidates_ = cands
        self.cv_scores_ = scores.mean(axis=1)
        best = select_best(self.cv_scores_)
        self.best_params_ = cands[best]
        self.table_ = tables[best, -1]
        return self

    def chosen_params(self):
        return dict(self.best_params_)


class SimilarityCV(_CrossValidated):
    """Sim(CV): sigma chosen by K-fold CV from ``sigmas`` (larger sigma = simpler)."""

    def __init__(
        self,
        observations=None,
        sigmas=(1.5, 3.0, 4.5, 6.0, 10.0),
        n_folds=5,
        smoothing=SMOOTHING,
        random_state=None,
        n_tasks=None,
    ):
        self.observations = observations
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
        out = []
        for c in candidates:
            est = Similarity(sigma=c["sigma"], smoothing=self.smoothing)
            out.append([est._estimate(cf, obs) for cf in counts])
        return np.array(out)


class ComponentCV(_CrossValidated):
    """Comp(CV): M and reg chosen by K-fold CV (simpler = fewer components, then larger reg).

    Parameters as ``ComponentModel``, with the grids ``n_components_grid`` and ``regs``.
    Attributes ``converged_``, ``n_iter_``, ``lower_bound_`` are those of the chosen fit.
    """

    def __init__(
        self,
        observations=None,
        n_components_grid=(1, 2, 3),
        regs=(1e-3, 1e-1, 1.0),
        n_folds=5,
        gating="auto",
        predictive="prior",
        n_init=N_INIT,
        tol=TOL,
        max_iter=MAX_ITER,
        smoothing=SMOOTHING,
        random_state=None,
        n_tasks=None,
    ):
        self.observations = observations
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
        F1, shape = counts.shape[0], counts.shape[1:]
        base = np.empty((F1, *shape))
        for f in range(F1):
            single_task_rows(base[f], counts[f], U, self.smoothing)
        tables, self._fits = [], {}
        for m in sorted({c["M"] for c in candidates}):
            regs = [c["reg"] for c in candidates if c["M"] == m]
            res = em_fit(
                counts[:, :U].reshape(F1, U, N_CELLS),
                obs,
                m,
                regs,
                **em_options(self),
            )
            region = res.region_tables(self.predictive).reshape(F1, len(regs), U, *shape[1:])
            for g, r in enumerate(regs):
                t = base.copy()
                t[:, :U] = region[:, g]
                tables.append(t)
                self._fits[(m, r)] = (res, g)
        return np.array(tables)

    def fit(self, X, y):
        super().fit(X, y)
        res, g = self._fits.pop((self.best_params_["M"], self.best_params_["reg"]))
        self.converged_ = bool(res.converged[-1, g])
        self.n_iter_ = int(res.n_iter[-1, g])
        self.lower_bound_ = float(res.lower_bound[-1, g])
        self._fits = {}
        warn_unconverged(self.converged_, self.max_iter)
        return self
