"""Rewards to plan with: the world's (known), or estimated from a dataset's ``reward`` column
where the user asks (``rewards="data"``; the paper's section 2 calls sharing them
"straightforward").

Rewards that the world knows stay known: a reward column is only read when asked. Rewards of
grid worlds are paid on entering a cell, so the estimate of an outcome's reward is

1. the mean reward of the pair's own transitions with that outcome, where there are some;
2. else the mean reward of every transition that entered the same cell;
3. else the world's reward for entering it: no transition says otherwise. These outcomes are
   counted and reported (``RewardsImputedWarning``), never filled in silently.
"""

from __future__ import annotations

import warnings

import numpy as np

from orl_cli.errors import OrlError

REWARD_SOURCES = ("world", "data")


class RewardsImputedWarning(UserWarning):
    """Rewards from data: some outcomes were never seen, and kept the world's reward."""


def check_rewards(source) -> str:
    if source not in REWARD_SOURCES:
        raise OrlError(
            f"rewards {source!r}: give 'world' (the world's known rewards) or 'data' "
            "(estimated from the dataset's reward column)"
        )
    return source


def rewards_for(dataset, source: str = "world") -> np.ndarray | None:
    """The rewards planning uses for ``dataset``: None (the world's) for ``"world"``, the
    estimate of ``estimate_rewards`` for ``"data"`` (an OrlError without a reward column)."""
    if check_rewards(source) == "world":
        return None
    if dataset.rewards is None:
        raise OrlError(
            "rewards 'data': the dataset has no reward column; plan with the world's rewards "
            "(rewards 'world', the default)"
        )
    return estimate_rewards(dataset)


def estimate_rewards(dataset) -> np.ndarray | None:
    """(n_learnable, 4, 9) expected reward per outcome, or None without a reward column;
    warns (``RewardsImputedWarning``) with the number of outcomes no transition entered."""
    if dataset.rewards is None:
        return None
    world = dataset.world
    r = np.asarray(dataset.rewards, dtype=float)
    li = world.learnable_index[dataset.states]
    A, K = world.n_actions, world.n_outcomes
    cells = (li * A + dataset.actions) * K + dataset.outcomes
    shape = (world.n_learnable, A, K)
    size = int(np.prod(shape))
    own_sum = np.bincount(cells, weights=r, minlength=size).reshape(shape)
    own_n = np.bincount(cells, minlength=size).reshape(shape)
    dest_sum = np.bincount(dataset.next_states, weights=r, minlength=world.n_states)
    dest_n = np.bincount(dataset.next_states, minlength=world.n_states)
    entered = (dest_n > 0)[world.outcome_next_state][:, None, :]
    by_dest = (dest_sum / np.maximum(dest_n, 1))[world.outcome_next_state][:, None, :]
    shared = np.where(entered, by_dest, world.outcome_rewards)
    _report_unseen(world, np.broadcast_to(entered, shape), own_n > 0)
    return np.where(own_n > 0, own_sum / np.maximum(own_n, 1), shared)


def _report_unseen(world, entered: np.ndarray, seen: np.ndarray) -> None:
    """Warn with how many of the outcomes that can happen (under the world's dynamics, or seen)
    kept the world's reward."""
    possible = (world.true_outcome_probs > 0) | seen
    total = int(possible.sum())
    unseen = int((possible & ~entered).sum())
    if unseen:
        warnings.warn(
            f"rewards from the data: {unseen} of {total} outcomes of the learnable pairs lead "
            "to a cell no transition entered; they keep the world's reward",
            RewardsImputedWarning,
            stacklevel=3,
        )
