"""Planning (value/policy iteration, exact evaluation) and the metrics (KL, policy value)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from orl_cli.planning.metrics import evaluate_model, kl_divergence, optimal_value, policy_value
from orl_cli.planning.solve import (
    evaluate_policy,
    greedy_policy,
    plan,
    policy_iteration,
    q_values,
    sparse_model,
    value_iteration,
)
from orl_cli.world.terrains import STAY
from orl_cli.world.worlds import World


@pytest.fixture(scope="module")
def true_model(default_world):
    return sparse_model(default_world, default_world.true_outcome_probs)


@pytest.fixture(scope="module")
def vi(true_model):
    return value_iteration(true_model)


@pytest.fixture(scope="module")
def pi(true_model):
    return policy_iteration(true_model)


def _random_probs(world, seed):
    return np.random.default_rng(seed).dirichlet(np.full(9, 0.5), size=(world.n_learnable, 4))


# --- the sparse model ---------------------------------------------------------------------
def test_sparse_model_folds_terminal_mass_into_rewards(small_world):
    w = small_world
    m = sparse_model(w, w.true_outcome_probs)
    assert m.P.shape == (w.n_learnable * 4, w.n_learnable)
    assert m.start == w.learnable_index[w.start]
    # S = (3, 1): left and down enter the edge with 0.85 (reward -1, mass leaves the chain)
    row = m.start * 4
    assert m.r[row + 2] == pytest.approx(-0.85) and m.r[row + 1] == pytest.approx(-0.85)
    assert m.P[row + 2].sum() == pytest.approx(0.15)
    assert m.r[row + 0] == 0.0 and m.P[row + 0].sum() == pytest.approx(1.0)
    # (1, 3) is left of G: right enters G with 0.85 (reward +1)
    gl = w.learnable_index[1 * 6 + 3]
    assert m.r[gl * 4 + 3] == pytest.approx(0.85)
    assert m.P[gl * 4 + 3, gl] == pytest.approx(0.15)


# --- value iteration, policy iteration, exact evaluation ----------------------------------
def test_value_iteration_reaches_fixed_point(true_model, vi):
    V, policy = vi
    np.testing.assert_allclose(q_values(true_model, V).max(axis=1), V, atol=1e-9)
    np.testing.assert_array_equal(policy, greedy_policy(q_values(true_model, V)))


def test_optimal_policy_value_equals_vi_value(true_model, vi):
    V, policy = vi
    np.testing.assert_allclose(evaluate_policy(true_model, policy), V, atol=1e-6)


def test_policy_and_value_iteration_agree(true_model, vi, pi):
    V_vi, pol_vi = vi
    V_pi, pol_pi = pi
    np.testing.assert_allclose(V_pi, V_vi, atol=1e-6)
    np.testing.assert_array_equal(pol_pi, pol_vi)  # same tie rule
    np.testing.assert_allclose(evaluate_policy(true_model, pol_pi), V_pi, atol=1e-10)
    np.testing.assert_array_equal(plan(true_model, "value-iteration"), pol_vi)
    np.testing.assert_array_equal(plan(true_model), pol_pi)


def test_optimal_value_beats_every_other_policy(true_model, pi):
    V, policy = pi
    rng = np.random.default_rng(0)
    for _ in range(20):
        other = policy.copy()
        flip = rng.random(len(policy)) < 0.2
        other[flip] = rng.integers(0, 4, size=flip.sum())
        assert (evaluate_policy(true_model, other) <= V + 1e-9).all()


def test_corridor_has_the_analytic_value(corridor_world):
    # S -> . -> G, moves fail with f, reward +1 on entering G
    w, f, g = corridor_world, 0.15, 0.99
    v_dot = (1 - f) / (1 - f * g)
    v_s = (1 - f) * g * v_dot / (1 - f * g)
    V, policy = policy_iteration(sparse_model(w, w.true_outcome_probs))
    np.testing.assert_allclose(V, [v_s, v_dot], rtol=1e-12)
    np.testing.assert_array_equal(policy, [3, 3])  # right, right
    assert optimal_value(w) == pytest.approx(v_s, rel=1e-12)


def test_discount_is_used(corridor_world):
    w = World(corridor_world.layout, gamma=0.5)
    v_dot = 0.85 / (1 - 0.15 * 0.5)
    assert optimal_value(w) == pytest.approx(0.85 * 0.5 * v_dot / (1 - 0.15 * 0.5))


def _dense_ddp_arrays(w):
    """R (n, 4) and Q (n, 4, n) over all cells; terminal cells absorb with reward 0."""
    n = w.n_states
    R, Q = np.zeros((n, 4)), np.zeros((n, 4, n))
    for s in np.flatnonzero(w.terminal):
        Q[s, :, s] = 1.0
    for li, s in enumerate(w.learnable_states):
        for a in range(4):
            for o in range(9):
                p = w.true_outcome_probs[li, a, o]
                s2 = w.outcome_next_state[li, o]
                Q[s, a, s2] += p
                R[s, a] += p * w.rewards[s2]
    return R, Q


def test_optimal_value_matches_quantecon(default_world, pi):
    from quantecon.markov import DiscreteDP

    w = default_world
    R, Q = _dense_ddp_arrays(w)
    ddp = DiscreteDP(R, Q, w.gamma)
    # quantecon's own value iteration from 0, then its policy iteration started there (exact
    # optimum, independent of orl's planners; starting from 0 takes ~250 dense solves)
    res_vi = ddp.solve(method="value_iteration", epsilon=1e-10)
    res = ddp.solve(method="policy_iteration", v_init=res_vi.v)
    np.testing.assert_allclose(res_vi.v, res.v, atol=1e-8)
    V, policy = pi
    np.testing.assert_allclose(res.v[w.learnable_states], V, atol=1e-8)
    np.testing.assert_allclose(res.v[w.terminal], 0.0, atol=1e-12)
    assert res.v[w.start] == pytest.approx(optimal_value(w), abs=1e-8)
    # quantecon's greedy policy is optimal too (it may break exact ties differently)
    qe_pol = res.sigma[w.learnable_states]
    m = sparse_model(w, w.true_outcome_probs)
    np.testing.assert_allclose(evaluate_policy(m, qe_pol), V, atol=1e-8)


def test_default_world_optimal_value(default_world):
    v = optimal_value(default_world)
    assert 0.7 < v < 0.9
    assert optimal_value(default_world, "value-iteration") == pytest.approx(v, abs=1e-9)


def test_default_optimal_route_avoids_the_slippery_patch(default_world, pi):
    """Follow the intended moves of the optimal policy from S: they reach G on normal cells."""
    w = default_world
    _, policy = pi
    deltas = {0: -w.width, 1: w.width, 2: -1, 3: 1}
    s, path = w.start, []
    while s != w.goal and len(path) < w.n_states:
        path.append(s)
        s += deltas[int(policy[w.learnable_index[s]])]
        assert not (w.terminal[s] and s != w.goal), "optimal route runs into an edge"
    assert s == w.goal
    assert not w.slippery[path].any()


# --- metrics ------------------------------------------------------------------------------
def test_policy_value_of_true_model_is_optimal(default_world):
    w = default_world
    res = evaluate_model(w, w.true_outcome_probs)
    assert res["kl"] == 0.0
    assert res["value"] == pytest.approx(res["optimal_value"], abs=1e-12)
    assert res["optimal_value"] == pytest.approx(optimal_value(w))


def test_estimated_models_never_beat_the_optimum(default_world):
    w = default_world
    opt = optimal_value(w)
    values = [policy_value(w, _random_probs(w, seed)) for seed in range(3)]
    assert all(v <= opt + 1e-9 for v in values)
    assert min(values) < opt - 0.05  # a random model plans a clearly worse policy


def test_policy_value_is_evaluated_on_the_true_model(default_world, true_model):
    """A model where nothing ever moves: every action ties at 0, the greedy policy is 'up'
    everywhere, and on the true world that policy walks S into the top edge."""
    w = default_world
    stay = np.zeros_like(w.true_outcome_probs)
    stay[:, :, STAY] = 1.0
    V_self, policy = policy_iteration(sparse_model(w, stay))
    assert (policy == 0).all() and (V_self == 0).all()
    expected = evaluate_policy(true_model, policy)[true_model.start]
    assert expected < -0.5
    assert policy_value(w, stay) == pytest.approx(expected, abs=1e-12)
    assert policy_value(w, stay, "value-iteration") == pytest.approx(expected, abs=1e-12)


def test_stay_model_gives_kl_of_the_moves(small_world):
    w = small_world
    probs = np.zeros_like(w.true_outcome_probs)
    probs[:, :, STAY] = 0.5
    probs[:, :, [1, 7, 3, 5]] = 0.125  # move in any direction
    f = np.where(w.slippery[w.learnable_states], 0.8, 0.15)[:, None]
    expected = f * np.log(f / 0.5) + (1 - f) * np.log((1 - f) / 0.125)
    assert kl_divergence(w.true_outcome_probs, probs) == pytest.approx(
        np.broadcast_to(expected, (w.n_learnable, 4)).mean()
    )


def test_kl_known_value_and_errors():
    assert kl_divergence(np.array([0.5, 0.5]), np.array([0.25, 0.75])) == pytest.approx(
        0.5 * np.log(2) + 0.5 * np.log(2 / 3)
    )
    # mean over pairs
    p = np.array([[1.0, 0.0], [0.5, 0.5]])
    q = np.array([[0.5, 0.5], [0.5, 0.5]])
    assert kl_divergence(p, q) == pytest.approx(np.log(2) / 2)
    with pytest.raises(ValueError, match="shape mismatch"):
        kl_divergence(np.ones((2, 9)) / 9, np.ones((3, 9)) / 9)


def _dist(n=9):
    return arrays(np.float64, n, elements=st.floats(0.0, 1.0)).filter(lambda x: x.sum() > 1e-3)


@settings(max_examples=60, deadline=None)
@given(p=_dist(), q=_dist())
def test_kl_properties(p, q):
    p, q = p / p.sum(), q / q.sum()
    assert kl_divergence(p, p) == pytest.approx(0.0, abs=1e-12)
    kl = kl_divergence(p, q)
    assert kl >= -1e-12
    if ((p > 0) & (q == 0)).any():
        assert kl == np.inf
    else:
        assert np.isfinite(kl)


@settings(max_examples=30, deadline=None)
@given(p=_dist(), k=st.integers(0, 8))
def test_kl_is_infinite_when_estimate_misses_support(p, k):
    p = p.copy()
    p[k] = max(p[k], 0.1)
    p /= p.sum()
    q = np.full(9, 1.0)
    q[k] = 0.0
    q /= q.sum()
    assert kl_divergence(np.stack([p, p]), np.stack([p, q])) == np.inf


def test_the_true_model_is_built_once_per_truth(default_world):
    from orl_cli.planning.metrics import true_model

    p = default_world.true_outcome_probs
    a, b = true_model(default_world), true_model(default_world, p.copy())
    assert a is b  # by content, not by identity of the array
    other = p.copy()
    other[0, 0] = np.roll(other[0, 0], 1)
    c = true_model(default_world, other)
    assert c is not a and (c.P != a.P).nnz > 0
