"""Planning at scale: the action-major Bellman sweep, the size-chosen start of policy
iteration, and agreement with QuantEcon's DiscreteDP on the same model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from orl_cli.planning import solve as planning
from orl_cli.planning.solve import (
    SMALL_WORLD_STATES,
    TIE_TOL,
    WARM_SWEEPS,
    bellman_sweeps,
    evaluate_policy,
    greedy_policy,
    initial_policy,
    policy_iteration,
    q_values,
    sparse_model,
    value_iteration,
)
from orl_cli.world.layouts import random_layout
from orl_cli.world.terrains import STAY
from orl_cli.world.worlds import World


@pytest.fixture(scope="module")
def large_world():
    """40x40: 1444 learnable states, above SMALL_WORLD_STATES."""
    w = World(random_layout(40, 3))
    assert w.n_learnable > SMALL_WORLD_STATES
    return w


def _random_model(world, seed):
    probs = np.random.default_rng(seed).dirichlet(np.full(9, 0.3), size=(world.n_learnable, 4))
    return sparse_model(world, probs)


def _reference_value_iteration(model, tol):
    """Value iteration as written before the action-major sweep (state-major rows)."""
    V = np.zeros(model.n_states)
    while True:
        V_new = q_values(model, V).max(axis=1)
        done = np.max(np.abs(V_new - V)) < tol
        V = V_new
        if done:
            return V


def _quantecon(model):
    """DiscreteDP in state-action form: our learnable states plus one absorbing 'ended' state
    that takes the mass our sub-stochastic rows lose (its value stays 0 from v_init = 0)."""
    from quantecon.markov import DiscreteDP

    n = model.n_states
    leak = np.maximum(1.0 - np.asarray(model.P.sum(axis=1)).ravel(), 0.0)
    Q = sp.vstack(
        [
            sp.hstack([model.P, sp.csr_matrix(leak[:, None])]),
            sp.csr_matrix(([1.0], ([0], [n])), shape=(1, n + 1)),
        ]
    ).tocsr()
    s = np.append(np.repeat(np.arange(n), 4), n)
    a = np.append(np.tile(np.arange(4), n), 0)
    return DiscreteDP(np.append(model.r, 0.0), Q, model.gamma, s_indices=s, a_indices=a)


@pytest.mark.parametrize("seed", [0, 1])
def test_value_iteration_is_value_for_value_the_state_major_one(large_world, seed):
    m = _random_model(large_world, seed)
    V, policy = value_iteration(m, tol=1e-8)
    np.testing.assert_array_equal(V, _reference_value_iteration(m, 1e-8))
    np.testing.assert_array_equal(policy, greedy_policy(q_values(m, V)))


def test_value_iteration_matches_quantecon_with_the_same_stop_rule(large_world):
    m = sparse_model(large_world, large_world.true_outcome_probs)
    tol = 1e-10
    ddp = _quantecon(m)
    # quantecon stops when the sup-norm change is below epsilon (1 - beta) / (2 beta)
    res = ddp.value_iteration(
        v_init=np.zeros(m.n_states + 1), epsilon=tol * 2 * m.gamma / (1 - m.gamma), max_iter=10**6
    )
    V, policy = value_iteration(m, tol=tol)
    _, sweeps = bellman_sweeps(m, np.zeros(m.n_states), tol, 10**6)
    assert res.num_iter == sweeps
    np.testing.assert_allclose(V, res.v[:-1], rtol=0, atol=1e-12)
    assert res.v[-1] == 0.0


def test_bellman_sweeps_with_zero_tol_run_exactly_max_sweeps(default_world):
    m = sparse_model(default_world, default_world.true_outcome_probs)
    V, n = bellman_sweeps(m, np.zeros(m.n_states), 0.0, WARM_SWEEPS)
    assert n == WARM_SWEEPS
    ref = np.zeros(m.n_states)
    for _ in range(WARM_SWEEPS):
        ref = q_values(m, ref).max(axis=1)
    np.testing.assert_array_equal(V, ref)


def _stable(model, V, policy):
    Q = q_values(model, V)
    return not (Q.max(axis=1) > Q[np.arange(model.n_states), policy] + TIE_TOL).any()


def test_large_worlds_start_policy_iteration_from_value_iteration(large_world, monkeypatch):
    """From the value-iteration start PI needs at most 2 exact solves on a 40x40 world; from
    the small worlds' start (WARM_SWEEPS sweeps) it needs many more, and ends at the same
    policy and values."""
    m = sparse_model(large_world, large_world.true_outcome_probs)
    solves = []
    real = planning.evaluate_policy
    monkeypatch.setattr(planning, "evaluate_policy", lambda *a: solves.append(1) or real(*a))
    V, policy = policy_iteration(m)
    n_fast, solves[:] = len(solves), []
    V0, _ = bellman_sweeps(m, np.zeros(m.n_states), 0.0, WARM_SWEEPS)
    V_slow, policy_slow = policy_iteration(m, start=greedy_policy(q_values(m, V0)))
    assert n_fast <= 2 < len(solves)
    np.testing.assert_array_equal(policy, policy_slow)
    np.testing.assert_allclose(V, V_slow, rtol=0, atol=1e-12)
    np.testing.assert_allclose(evaluate_policy(m, policy), V, rtol=0, atol=1e-12)
    assert _stable(m, V, policy)


def test_initial_policy_is_chosen_by_size(default_world, large_world):
    small = sparse_model(default_world, default_world.true_outcome_probs)
    V, _ = bellman_sweeps(small, np.zeros(small.n_states), 0.0, WARM_SWEEPS)
    np.testing.assert_array_equal(initial_policy(small), greedy_policy(q_values(small, V)))
    big = sparse_model(large_world, large_world.true_outcome_probs)
    V, n = bellman_sweeps(big, np.zeros(big.n_states), planning.START_TOL, 10**6)
    assert n > WARM_SWEEPS
    np.testing.assert_array_equal(initial_policy(big), greedy_policy(q_values(big, V)))


def test_policy_iteration_on_a_large_world_matches_quantecon(large_world):
    m = _random_model(large_world, 2)
    V, policy = policy_iteration(m)
    res = _quantecon(m).solve(method="policy_iteration", v_init=np.append(V, 0.0))
    np.testing.assert_allclose(V, res.v[:-1], rtol=0, atol=1e-9)
    assert _stable(m, V, policy)


def test_the_tie_rule_ends_policy_iteration_on_a_large_world(large_world):
    """Nothing ever moves: all actions tie at 0 everywhere; PI stops at once with 'up'."""
    stay = np.zeros_like(large_world.true_outcome_probs)
    stay[:, :, STAY] = 1.0
    V, policy = policy_iteration(sparse_model(large_world, stay))
    assert (policy == 0).all() and (V == 0).all()


def test_large_worlds_solve_in_nested_dissection_order(large_world):
    """The ordered LU without pivots gives spsolve's values (to rounding) for any policy."""
    from scipy.sparse.linalg import spsolve

    m = _random_model(large_world, 4)
    small = World(random_layout(9, 0))
    assert m.order is not None and sparse_model(small, small.true_outcome_probs).order is None
    rng = np.random.default_rng(0)
    for _ in range(3):
        policy = rng.integers(0, 4, m.n_states)
        rows = np.arange(m.n_states) * 4 + policy
        A = sp.identity(m.n_states, format="csc") - m.gamma * m.P[rows].tocsc()
        np.testing.assert_allclose(
            evaluate_policy(m, policy), spsolve(A, m.r[rows]), rtol=0, atol=1e-12
        )


def test_nested_dissection_orders_halves_before_their_separator():
    from orl_cli.planning.dissection import LEAF, nested_dissection

    rows, cols = np.divmod(np.arange(30 * 40), 40)
    order = nested_dissection(rows, cols)
    assert sorted(order) == list(range(30 * 40))
    # the last cells eliminated are the first separator: a whole line across the longer side
    last = order[-30:]
    assert len(set(cols[last])) == 1 and sorted(rows[last]) == list(range(30))
    line = cols[last][0]
    # every cell on one side comes before every cell of the line; none is next to the other side
    pos = np.empty_like(order)
    pos[order] = np.arange(len(order))
    assert pos[cols != line].max() < pos[cols == line].min()
    assert nested_dissection(rows[:LEAF], cols[:LEAF]).tolist() == list(range(LEAF))


def test_metrics_plan_each_model_once_and_by_content(default_world, monkeypatch):
    from orl_cli.planning import metrics

    w = default_world
    probs = np.random.default_rng(5).dirichlet(np.ones(9), size=(w.n_learnable, 4))
    metrics._plans.clear()
    metrics._optima.clear()
    fresh = metrics.evaluate_model(w, probs), metrics.model_value(w, probs)
    calls = []
    real = metrics.PLANNERS["policy-iteration"]
    count = lambda m, **kw: calls.append(1) or real(m, **kw)  # noqa: E731
    monkeypatch.setitem(metrics.PLANNERS, "policy-iteration", count)
    metrics._plans.clear()
    metrics._optima.clear()
    again = metrics.evaluate_model(w, probs), metrics.model_value(w, probs)
    assert again == fresh and len(calls) == 2  # the model's plan and the truth's, once each
    probs[0, 0] = probs[0, 0][::-1]  # the same array, other numbers: planned again
    metrics.model_value(w, probs)
    assert len(calls) == 3
