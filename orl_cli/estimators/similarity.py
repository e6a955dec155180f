"""Similarity-based ORL (paper section 4.1, eq. 2-3).

Region u is estimated from the counts of every observed region v weighted by the Gaussian
kernel k_u(v) = exp(-||phi(u) - phi(v)||^2 / sigma^2), so k_u(u) = 1. The weighted counts are
computed in tiles of the kernel (``kernel.py``), never with the whole (U, U) matrix.
"""

from __future__ import annotations

import numpy as np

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
from .kernel import kernel_sums, used_columns


def kernel_counts(counts: np.ndarray, obs: np.ndarray, sigma: float) -> np.ndarray:
    """(U, 4, 9) eq. 2's weighted counts of the U observed regions: sum_v k_u(v) n_v."""
    U = len(obs)
    flat = counts[:U].reshape(U, -1)
    out = np.zeros(flat.shape)
    used = used_columns(flat)
    out[:, used] = kernel_sums(obs, [sigma], flat[:, used])[0]
    return out.reshape(counts[:U].shape)


class Similarity(TransitionEstimator):
    """Sim(sigma): kernel-weighted counts of all observed regions (eq. 2)."""

    def __init__(
        self,
        observations=None,
        sigma=2.5,
        smoothing=SMOOTHING,
        n_tasks=None,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.sigma = sigma
        self.smoothing = smoothing
        self.n_tasks = n_tasks

    def _check_params(self):
        super()._check_params()
        check_positive(self.sigma, "sigma", strict=True)

    def _estimate(self, counts, obs):
        U = len(obs)
        table = np.empty_like(counts)
        table[:U] = smooth(kernel_counts(counts, obs, self.sigma), self.smoothing)
        return single_task_rows(table, counts, U, self.smoothing)

    def shared_counts(self):
        self._check_fitted()
        obs = check_observations(self.observations)
        return with_own_rows(kernel_counts(self.counts_, obs, self.sigma), self.counts_)

    def chosen_params(self):
        return {"sigma": float(self.sigma)}
