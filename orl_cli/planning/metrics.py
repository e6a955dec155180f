"""Metrics of DESIGN.md: KL divergence to the true model and the value of the planned policy."""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from orl_cli.utils.kept import kept
from orl_cli.world.worlds import World

from .solve import PLANNERS, SparseModel, check_ties, evaluate_policy, sparse_model

KEPT_PLANS = 2  # a model's and the truth's: what eval and compare ask for again
KEPT_OPTIMA = 8  # the optimum of each truth a process plans on (a sweep: one per spec)
_plans: OrderedDict = OrderedDict()
_true_models: OrderedDict = OrderedDict()
_optima: OrderedDict = OrderedDict()


def kl_divergence(p_true: np.ndarray, p_hat: np.ndarray, world: World | None = None) -> float:
    """Mean over state-action pairs of KL(p_true || p_hat) between next-state distributions,
    natural log (DESIGN.md).

    Both arrays have the outcome axis last; 0 log 0 = 0; an outcome of positive true
    probability that the estimate gives 0 makes the KL infinite (reported, never hidden). With
    ``world``, outcomes that lead to the same next state are merged in both first
    (``World.merge_outcomes``): the KL of a transition model is over next states, whichever
    command computes it. Without it, each outcome is taken as a next state of its own.
    """
    from scipy.special import rel_entr  # here: plans and values alone do not need it (~0.05 s)

    p_true = np.asarray(p_true, dtype=float)
    p_hat = np.asarray(p_hat, dtype=float)
    if p_true.shape != p_hat.shape:
        raise ValueError(f"shape mismatch: true {p_true.shape} vs estimate {p_hat.shape}")
    if world is not None:
        p_true, p_hat = world.merge_outcomes(p_true), world.merge_outcomes(p_hat)
    per_pair = rel_entr(p_true, p_hat).sum(axis=-1)
    return float(per_pair.mean())


def planned(
    world: World,
    outcome_probs: np.ndarray,
    planner: str = "policy-iteration",
    rewards=None,
    ties: str = "first",
    tie_seed: int | None = None,
) -> tuple[SparseModel, np.ndarray, np.ndarray]:
    """(model, V, policy): the sparse model of ``outcome_probs`` (with ``rewards`` where given),
    its planned greedy policy (near-ties broken by ``ties``, ``random`` seeded by ``tie_seed``,
    default 0: ``planning.tie_priority``) and that policy's exact value under it.

    The last KEPT_PLANS plans are kept, by content: ``orl eval`` and ``orl compare`` ask for
    a model's plan, its value and the truth's optimum, and on a 200x200 world one plan costs
    seconds. The same arrays give the same numbers with or without the cache."""
    check_ties(ties)
    seed = None if ties == "first" else (0 if tie_seed is None else int(tie_seed))
    key = (world.fingerprint, planner, _digest(outcome_probs), _digest(rewards), ties, seed)

    def build():
        model = sparse_model(world, outcome_probs, rewards)
        V, policy = PLANNERS[planner](model, ties=ties, rng=seed)
        if planner != "policy-iteration":  # policy iteration's V is already the exact value
            V = evaluate_policy(model, policy)
        return model, V, policy

    return kept(_plans, key, build, KEPT_PLANS)


def _digest(a) -> str:
    if a is None:
        return "none"
    a = np.ascontiguousarray(a, dtype=float)
    return f"{a.shape}:{hashlib.blake2b(a.tobytes(), digest_size=16).hexdigest()}"


def optimal_value(world: World, planner: str = "policy-iteration", truth=None) -> float:
    """Value from S of the optimal policy of the true model (``truth``: a (n_learnable, 4, 9)
    true model other than the world's own, e.g. a dataset's truth.parquet).

    Kept per process by world, planner and the truth's content (the last KEPT_OPTIMA): every
    task of a sweep asks for its truth's optimum, whose plan ``planned`` no longer holds by
    then (it keeps the last KEPT_PLANS)."""
    probs = world.true_outcome_probs if truth is None else truth
    key = (world.fingerprint, planner, _digest(probs))
    return kept(_optima, key, lambda: model_value(world, probs, planner), KEPT_OPTIMA)


def policy_value(
    world: World,
    outcome_probs: np.ndarray,
    planner: str = "policy-iteration",
    truth=None,
    rewards=None,
    ties: str = "first",
    tie_seed: int | None = None,
):
    """Plan on the estimated model (with estimated ``rewards`` where given; near-ties broken
    by ``ties``/``tie_seed`` as in ``planned``), evaluate the greedy policy exactly on the true
    model (the world's, or ``truth``) with the true rewards."""
    return plan_value(
        world, outcome_probs, planner, rewards, ties, tie_seed, true_model(world, truth)
    )


def true_model(world: World, truth=None) -> SparseModel:
    """The sparse model of the true dynamics (the world's, or ``truth``) with the true
    rewards; the last KEPT_PLANS are kept by content, since a sweep task evaluates the
    policy of every method on one truth (the same arrays: the same numbers)."""
    probs = world.true_outcome_probs if truth is None else truth
    key = (world.fingerprint, _digest(probs))
    return kept(_true_models, key, lambda: sparse_model(world, probs), KEPT_PLANS)


def model_value(
    world: World,
    outcome_probs,
    planner="policy-iteration",
    rewards=None,
    ties: str = "first",
    tie_seed: int | None = None,
) -> float:
    """Value from S of the policy planned on a model (ties as in ``planned``), under that
    same model: what can be known of a policy when no true model is."""
    return plan_value(world, outcome_probs, planner, rewards, ties, tie_seed)


def plan_value(world, outcome_probs, planner, rewards, ties, tie_seed, judge=None) -> float:
    """Value from S of the greedy policy planned on a model (``planned``), evaluated exactly
    on ``judge`` (a sparse model: the truth), or on the planning model itself (None)."""
    model, V, policy = planned(world, outcome_probs, planner, rewards, ties, tie_seed)
    if judge is None:
        return float(V[model.start])
    return float(evaluate_policy(judge, policy)[judge.start])


def evaluate_model(
    world: World,
    outcome_probs: np.ndarray,
    planner: str = "policy-iteration",
    truth=None,
    rewards=None,
    ties: str = "first",
    tie_seed: int | None = None,
):
    """The metrics of one estimated model, as a dict (kl, value, optimal_value), against the
    world's true model or ``truth``; ``ties``/``tie_seed`` break the near-ties of the model's
    plan (the optimum does not depend on them: every greedy policy of the true Q is optimal)."""
    p_true = world.true_outcome_probs if truth is None else truth
    return {
        "kl": kl_divergence(p_true, outcome_probs, world),
        "value": policy_value(world, outcome_probs, planner, truth, rewards, ties, tie_seed),
        "optimal_value": optimal_value(world, planner, truth=truth),
    }
