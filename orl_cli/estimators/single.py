"""The baselines of the paper's Table 1: Single task (eq. 1) and Comp(1) (all regions pooled)."""

from __future__ import annotations

import numpy as np

from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

from .base import SMOOTHING, TransitionEstimator, single_task_rows, smooth, with_own_rows


class SingleTask(TransitionEstimator):
    """Each task from its own (smoothed) counts only, eq. 1; ignores the observations."""

    def __init__(
        self,
        observations=None,
        smoothing=SMOOTHING,
        n_tasks=None,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def _estimate(self, counts, obs):
        return smooth(counts, self.smoothing)

    def shared_counts(self):
        self._check_fitted()
        return self.counts_.copy()


class Pooled(TransitionEstimator):
    """Comp(1): the counts of all observed regions pooled into one model."""

    def __init__(
        self,
        observations=None,
        smoothing=SMOOTHING,
        n_tasks=None,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def _estimate(self, counts, obs):
        U = len(obs)
        table = np.empty_like(counts)
        table[:U] = smooth(counts[:U].sum(axis=0), self.smoothing)
        return single_task_rows(table, counts, U, self.smoothing)

    def shared_counts(self):
        """Every observed region has the pooled counts of all of them."""
        self._check_fitted()
        pooled = self.counts_[: self.n_regions_].sum(axis=0)
        return with_own_rows(
            np.broadcast_to(pooled, (self.n_regions_, *pooled.shape)), self.counts_
        )
