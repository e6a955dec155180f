"""Reward models estimated from data (the paper's section 2 calls sharing them "straightforward").

When transitions carry a ``reward`` column, planning uses an estimate of the expected reward of
each outcome of each state-action pair instead of the world's rewards. Rewards of grid worlds
are paid on entering a cell, so the estimate is shared by the cell an outcome leads to:

1. the mean reward of the pair's own transitions with that outcome, where there are some;
2. else the mean reward of every transition that entered the same cell;
3. else the mean of all rewards (0 without data).
"""

from __future__ import annotations

import numpy as np

from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES


def estimate_rewards(dataset) -> np.ndarray | None:
    """(n_learnable, 4, 9) expected reward per outcome, or None without a reward column."""
    if dataset.rewards is None:
        return None
    world = dataset.world
    r = np.asarray(dataset.rewards, dtype=float)
    li = world.learnable_index[dataset.states]
    cells = (li * N_ACTIONS + dataset.actions) * N_OUTCOMES + dataset.outcomes
    size = world.n_learnable * N_ACTIONS * N_OUTCOMES
    shape = (world.n_learnable, N_ACTIONS, N_OUTCOMES)
    own_sum = np.bincount(cells, weights=r, minlength=size).reshape(shape)
    own_n = np.bincount(cells, minlength=size).reshape(shape)
    dest_sum = np.bincount(dataset.next_states, weights=r, minlength=world.n_states)
    dest_n = np.bincount(dataset.next_states, minlength=world.n_states)
    overall = float(r.mean()) if len(r) else 0.0
    by_dest = np.where(dest_n > 0, dest_sum / np.maximum(dest_n, 1), overall)
    shared = np.broadcast_to(by_dest[world.outcome_next_state][:, None, :], shape)
    return np.where(own_n > 0, own_sum / np.maximum(own_n, 1), shared)
