"""The baselines of the paper's Table 1: Single task (eq. 1) and Comp(1) (all regions pooled)."""

from __future__ import annotations

import numpy as np

from .base import SMOOTHING, TransitionEstimator, single_task_rows, smooth


class SingleTask(TransitionEstimator):
    """Each task from its own (smoothed) counts only, eq. 1; ignores the observations."""

    def __init__(self, observations=None, smoothing=SMOOTHING, n_tasks=None):
        self.observations = observations
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def _estimate(self, counts, obs):
        return smooth(counts, self.smoothing)


class Pooled(TransitionEstimator):
    """Comp(1): the counts of all observed regions pooled into one model."""

    def __init__(self, observations=None, smoothing=SMOOTHING, n_tasks=None):
        self.observations = observations
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def _estimate(self, counts, obs):
        U = len(obs)
        table = np.empty_like(counts)
        table[:U] = smooth(counts[:U].sum(axis=0), self.smoothing)
        return single_task_rows(table, counts, U, self.smoothing)
