"""The interface shared by every transition estimator (scikit-learn style).

Rows of ``X`` are transitions ``(task, action)``; ``y`` is the outcome class (a grid world's 9
displacements; ``n_actions`` and ``n_outcomes`` size the tables of any other world). A
*task* is an observed region (ids ``0..n_regions-1``, one row of ``observations`` each) or a
state-action pair in no region (ids from ``n_regions`` on; estimated by single task alone,
paper section 3.2). Observation vectors of every region reach the estimator through the
``observations`` parameter, so that regions without data still get a shared estimate.
"""

from __future__ import annotations

import copy

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.threads import single_threaded
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

from .params import Params
from .validation import ArraySummary, check_fitted, check_X, check_y, require_y

N_CELLS = N_ACTIONS * N_OUTCOMES
SMOOTHING = 0.25  # DESIGN.md: the Dirichlet pseudo-count lambda of every estimator


def smooth(counts: np.ndarray, lam: float) -> np.ndarray:
    """(c + lambda) / (sum_o c + K lambda) along the last axis of K outcomes (DESIGN.md)."""
    counts = np.asarray(counts, dtype=float)
    return (counts + lam) / (counts.sum(axis=-1, keepdims=True) + counts.shape[-1] * lam)


def task_counts(
    tasks: np.ndarray,
    actions: np.ndarray,
    outcomes: np.ndarray,
    n_tasks: int,
    n_actions: int = N_ACTIONS,
    n_outcomes: int = N_OUTCOMES,
):
    """(n_tasks, A, K) transition counts per task."""
    flat = (tasks * n_actions + actions) * n_outcomes + outcomes
    c = np.bincount(flat, minlength=n_tasks * n_actions * n_outcomes)
    return c.reshape(n_tasks, n_actions, n_outcomes).astype(float)


def check_observations(observations, name: str = "observations") -> np.ndarray:
    """A (n_regions, dim) finite numeric array, or an OrlError saying what is wrong."""
    if observations is None:
        return np.zeros((0, 0))
    obs = np.asarray(observations)
    if obs.ndim != 2:
        raise OrlError(f"{name} must be a 2-D array (regions x dimensions), got {obs.ndim}-D")
    if obs.dtype.kind not in "iufb":
        raise OrlError(f"{name} must be numeric, got dtype {obs.dtype}")
    if not np.isfinite(obs.astype(float)).all():
        raise OrlError(f"{name} has NaN or infinite values: drop or impute those regions")
    return obs


def check_positive(value, name: str, strict: bool = True, integer: bool = False):
    ok = isinstance(value, (int, float, np.integer, np.floating)) and np.isfinite(value)
    ok = ok and (value > 0 if strict else value >= 0)
    if integer:
        ok = ok and float(value).is_integer()
    if not ok:
        kind = ("a positive" if strict else "a non-negative") + (" integer" if integer else "")
        raise OrlError(f"{name} = {value!r} is invalid: give {kind} value")


class TransitionEstimator(Params):
    """Base class: validation, counting, prediction and scoring; subclasses estimate tables.

    scikit-learn's parameter protocol comes from ``Params`` (``params.py``), without
    importing scikit-learn.

    Subclasses implement ``_estimate(counts, obs)`` returning the (n_tasks, 4, 9) table of
    probabilities from (n_tasks, 4, 9) counts; tasks below ``len(obs)`` are observed regions;
    and ``shared_counts()``, the counts that back each prediction once the data is shared.
    """

    def _check_params(self):
        check_positive(self.smoothing, "smoothing", strict=True)
        check_positive(self.n_actions, "n_actions", strict=True, integer=True)
        check_positive(self.n_outcomes, "n_outcomes", strict=True, integer=True)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.categorical = True  # X holds ids: task and action
        tags.input_tags.positive_only = True
        tags.target_tags.required = True
        return tags

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "table_")

    def __repr__(self, **kwargs):
        """The changed parameters, with the observations array as its shape and dtype."""
        if self.observations is None:
            return super().__repr__(**kwargs)
        shown = copy.copy(self)
        shown.observations = ArraySummary(self.observations)
        return super(TransitionEstimator, shown).__repr__(**kwargs)

    def _n_tasks(self, X, obs) -> int:
        n = max(len(obs), int(self.n_tasks or 0))
        return max(n, int(X[:, 0].max()) + 1) if len(X) else n

    def _prepare(self, X, y):
        """Validate parameters and data; set n_tasks_ and n_regions_; (obs, X, y)."""
        self._check_params()
        obs = check_observations(self.observations)
        require_y(self, y)
        X = check_X(self, X, reset=True)
        y = check_y(self, y, len(X))
        self.classes_ = np.arange(int(self.n_outcomes))
        self.n_tasks_ = self._n_tasks(X, obs)
        self.n_regions_ = len(obs)
        return obs, X, y

    @single_threaded
    def fit(self, X, y):
        """Estimate the transition table from transitions X (task, action) and outcomes y."""
        obs, X, y = self._prepare(X, y)
        self.counts_ = self._counts(X, y)
        self.table_ = self._estimate(self.counts_, obs)
        return self

    def _counts(self, X, y) -> np.ndarray:
        """(n_tasks_, A, K) counts of validated transitions."""
        A, K = int(self.n_actions), int(self.n_outcomes)
        return task_counts(X[:, 0], X[:, 1], y, self.n_tasks_, A, K)

    def _check_fitted(self):
        check_fitted(self)

    def predict_proba(self, X) -> np.ndarray:
        """(n, K) outcome probabilities of each row (task, action); column k is outcome k
        (``classes_``)."""
        self._check_fitted()
        return self._lookup(check_X(self, X, reset=False))

    def _lookup(self, X: np.ndarray) -> np.ndarray:
        if len(X) and X[:, 0].max() >= self.n_tasks_:
            raise OrlError(f"X names task {X[:, 0].max()}, the model knows 0..{self.n_tasks_ - 1}")
        return self.table_[X[:, 0], X[:, 1]]

    def score(self, X, y) -> float:
        """Mean log-likelihood of the transitions (X, y) (scikit-learn's default scoring)."""
        self._check_fitted()
        X = check_X(self, X, reset=False)
        y = check_y(self, y, len(X))
        p = self._lookup(X)[np.arange(len(y)), y]
        return float(np.mean(np.log(p))) if len(y) else 0.0

    def transition_table(self) -> np.ndarray:
        """(n_tasks, 4, 9) estimated outcome distribution of every task and action."""
        self._check_fitted()
        return self.table_

    def shared_counts(self) -> np.ndarray:
        """(n_tasks, 4, 9) effective counts behind each task's prediction after sharing: a
        region's own counts plus what it borrows from the others (by similarity, pooling or
        the component mixture). Their totals are the effective sample sizes of an optimistic
        explorer, and the Dirichlet parameters of the online agent's approximate posterior
        sampling (``orl_cli/online/exploration.py``: exact for Single task only)."""
        raise NotImplementedError

    def chosen_params(self) -> dict:
        """Hyper-parameters in effect after fitting (CV estimators report their choice)."""
        return {}


def single_task_rows(table: np.ndarray, counts: np.ndarray, n_regions: int, lam: float):
    """Tasks in no region (ids >= n_regions) get their own smoothed counts (eq. 1)."""
    table[n_regions:] = smooth(counts[n_regions:], lam)
    return table


def with_own_rows(region_counts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(n_tasks, 4, 9) shared counts: ``region_counts`` for the observed regions (the first
    len(region_counts) tasks), their own counts for the tasks in no region."""
    out = counts.astype(float).copy()
    out[: len(region_counts)] = region_counts
    return out
