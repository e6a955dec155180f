"""Metrics of DESIGN.md: KL divergence to the true model and the value of the planned policy."""

from __future__ import annotations

import numpy as np
from scipy.special import rel_entr

from .planning import evaluate_policy, plan, sparse_model
from .worlds import World


def kl_divergence(p_true: np.ndarray, p_hat: np.ndarray) -> float:
    """Mean over state-action pairs of KL(p_true || p_hat), natural log.

    Both arrays have the outcome axis last; 0 log 0 = 0; an outcome of positive true
    probability that the estimate gives 0 makes the KL infinite (reported, never hidden).
    """
    p_true = np.asarray(p_true, dtype=float)
    p_hat = np.asarray(p_hat, dtype=float)
    if p_true.shape != p_hat.shape:
        raise ValueError(f"shape mismatch: true {p_true.shape} vs estimate {p_hat.shape}")
    per_pair = rel_entr(p_true, p_hat).sum(axis=-1)
    return float(per_pair.mean())


def optimal_value(world: World, planner: str = "policy-iteration") -> float:
    """Value from S of the optimal policy of the true model."""
    return policy_value(world, world.true_outcome_probs, planner)


def policy_value(world: World, outcome_probs: np.ndarray, planner: str = "policy-iteration"):
    """Plan on the estimated model, evaluate the greedy policy exactly on the true model."""
    policy = plan(sparse_model(world, outcome_probs), planner)
    true = sparse_model(world, world.true_outcome_probs)
    return float(evaluate_policy(true, policy)[true.start])


def evaluate_model(world: World, outcome_probs: np.ndarray, planner: str = "policy-iteration"):
    """The metrics of one estimated model, as a dict (kl, value, optimal_value)."""
    return {
        "kl": kl_divergence(world.true_outcome_probs, outcome_probs),
        "value": policy_value(world, outcome_probs, planner),
        "optimal_value": optimal_value(world, planner),
    }
