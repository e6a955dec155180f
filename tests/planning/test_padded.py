"""The small worlds' padded path (``planning/padded.py``) against the sparse path every larger
world takes (``PADDED_MAX_STATES = 0`` forces it), and against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from orl_cli.planning import padded as padded_mod
from orl_cli.planning import solve
from orl_cli.planning.padded import Layout, Padded, solve_banded
from orl_cli.planning.solve import (
    SparseModel,
    bellman_sweeps,
    evaluate_policy,
    policy_iteration,
    q_values,
    sparse_model,
    value_iteration,
)
from orl_cli.utils.resources import data_path
from orl_cli.world.files import load_world
from orl_cli.world.layouts import random_layout
from orl_cli.world.terrains import STAY
from orl_cli.world.worlds import World

ATOL = 1e-12  # padded against sparse values: both exact solves, they differ in rounding only


def on_both_paths(fn):
    """(fn() on the padded path, fn() on the sparse path): models built and planned there."""
    padded = fn()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(solve, "PADDED_MAX_STATES", 0)
        sparse = fn()
    return padded, sparse


def _dirichlet(world, seed, alpha=0.3):
    shape = world.true_outcome_probs.shape
    return np.random.default_rng(seed).dirichlet(np.full(shape[-1], alpha), size=shape[:-1])


def _single_task_like(world):
    """Unseen pairs of a sparse dataset: one estimate for all, hence exactly tied Q."""
    probs = np.tile(world.true_outcome_probs.mean(axis=(0, 1)), world.true_outcome_probs.shape[:2])
    probs = probs.reshape(world.true_outcome_probs.shape)
    probs[::7] = world.true_outcome_probs[::7]
    return world.merge_outcomes(probs)


WORLDS = {
    "default": lambda: load_world(),
    "random-22": lambda: World(random_layout(22, 1)),
    "terrains-3": lambda: load_world(data_path("worlds", "terrains-3.toml")),
    "frozenlake-8x8": lambda: load_world(data_path("worlds", "frozenlake-8x8.toml")),
}


@pytest.fixture(scope="module", params=list(WORLDS))
def world(request):
    return WORLDS[request.param]()


@pytest.mark.parametrize("kind", ["truth", "dirichlet", "ties"])
@pytest.mark.parametrize("ties", [("first", None), ("random", 3)])
def test_padded_plans_equal_the_sparse_paths(world, kind, ties):
    probs = {
        "truth": world.true_outcome_probs,
        "dirichlet": world.merge_outcomes(_dirichlet(world, 1)),
        "ties": _single_task_like(world),
    }[kind]
    rule, seed = ties

    def plans():
        m = sparse_model(world, probs)
        assert m.small == (solve.PADDED_MAX_STATES > 0)
        return policy_iteration(m, ties=rule, rng=seed), value_iteration(m, ties=rule, rng=seed)

    ((V_p, pol_p), (W_p, vi_p)), ((V_s, pol_s), (W_s, vi_s)) = on_both_paths(plans)
    np.testing.assert_array_equal(pol_p, pol_s)
    np.testing.assert_array_equal(vi_p, vi_s)
    np.testing.assert_allclose(V_p, V_s, rtol=0, atol=ATOL)
    np.testing.assert_allclose(W_p, W_s, rtol=0, atol=ATOL)


def test_padded_evaluation_equals_superlu_for_any_policy(world):
    probs = world.merge_outcomes(_dirichlet(world, 2))
    policies = np.random.default_rng(0).integers(0, world.n_actions, (4, world.n_learnable))

    def values():
        m = sparse_model(world, probs)
        return [evaluate_policy(m, policy) for policy in policies]

    for a, b in zip(*on_both_paths(values), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)


def test_estimated_rewards_take_the_padded_path_too(default_world):
    w = default_world
    probs = _dirichlet(w, 4)
    rewards = np.random.default_rng(5).normal(size=probs.shape)

    def plans():
        m = sparse_model(w, probs, rewards)
        return m.r, policy_iteration(m)

    (r_p, (V_p, pol_p)), (r_s, (V_s, pol_s)) = on_both_paths(plans)
    np.testing.assert_array_equal(r_p, r_s)
    np.testing.assert_array_equal(pol_p, pol_s)
    np.testing.assert_allclose(V_p, V_s, rtol=0, atol=ATOL)


def test_the_papers_world_sweeps_are_the_sparse_ones_to_the_bit(default_world):
    """The action-major CSR built from the slots is ``P[order]`` entry for entry, so the
    warm start and every Q value are the sparse path's, bit for bit."""
    w = default_world
    probs = _dirichlet(w, 6)
    m = sparse_model(w, probs)
    assert "P" not in m.__dict__  # no CSR of P built to plan
    built, _ = m.by_action
    order = np.arange(len(m.r)).reshape(-1, 4).T.ravel()
    ref = m.P[order]  # P built now, as sparse_model builds a large world's
    for name in ("data", "indices", "indptr"):
        np.testing.assert_array_equal(getattr(built, name), getattr(ref, name))

    def sweeps():
        m = sparse_model(w, probs)
        V, _ = bellman_sweeps(m, np.zeros(m.n_states), 0.0, solve.WARM_SWEEPS)
        return V, q_values(m, V)

    (V_p, Q_p), (V_s, Q_s) = on_both_paths(sweeps)
    np.testing.assert_array_equal(V_p, V_s)
    np.testing.assert_array_equal(Q_p, Q_s)


def _three_states() -> SparseModel:
    """gamma 1/2. State 2: a0 stays (reward 1), a1 ends. State 1: a0 to 2, a1 (reward 0.2)
    to 0 or the end, 1/2 each. State 0: a0 to 1, a1 (reward 0.1) stays or ends, 1/2 each."""
    P = sp.csr_matrix(
        np.array(
            [
                [0.0, 1.0, 0.0],  # 0, a0
                [0.5, 0.0, 0.0],  # 0, a1
                [0.0, 0.0, 1.0],  # 1, a0
                [0.5, 0.0, 0.0],  # 1, a1
                [0.0, 0.0, 1.0],  # 2, a0
                [0.0, 0.0, 0.0],  # 2, a1
            ]
        )
    )
    r = np.array([0.0, 0.1, 0.0, 0.2, 1.0, 0.0])
    return SparseModel(P, r, 0.5, 0, n_actions=2)


def test_a_three_state_mdp_has_the_values_worked_out_by_hand():
    """V(2) = 1 / (1 - 1/2) = 2, V(1) = V(2) / 2 = 1, V(0) = V(1) / 2 = 1/2 by a0 everywhere;
    a1 everywhere: V(2) = 0, V(0) = 0.1 + V(0) / 4 = 2/15, V(1) = 0.2 + V(0) / 4 = 7/30."""
    m = _three_states()
    assert m.small
    V, policy = policy_iteration(m)
    assert policy.tolist() == [0, 0, 0]
    np.testing.assert_allclose(V, [0.5, 1.0, 2.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        evaluate_policy(m, np.ones(3, int)), [2 / 15, 7 / 30, 0.0], rtol=0, atol=1e-15
    )
    assert m.padded.layout.band[:2] == (1, 1)  # 1 -> 0 below the diagonal, 0 -> 1 above


def test_a_model_from_padded_rows_builds_its_csr_and_plans_alike():
    ref = _three_states()
    nxt = np.array([[1, -1], [0, -1], [2, -1], [0, -1], [2, -1], [-1, -1]])
    probs = np.array([[1.0, 0], [0.5, 0], [1.0, 0], [0.5, 0], [1.0, 0], [0, 0]])
    m = SparseModel(None, ref.r, 0.5, 0, n_actions=2, padded=Padded(Layout(nxt, 2), probs))
    assert (m.P != ref.P).nnz == 0 and m.n_states == 3
    np.testing.assert_array_equal(policy_iteration(m)[1], policy_iteration(ref)[1])
    np.testing.assert_allclose(policy_iteration(m)[0], [0.5, 1.0, 2.0], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="needs"):
        SparseModel(None, ref.r, 0.5, 0, n_actions=2)


def test_banded_solve_equals_a_dense_solve_with_far_jumps():
    """Random rows, jumps of up to 5 states either way (kl != ku): gbsv's layout against
    numpy's dense solve of I - gamma P_pi."""
    rng = np.random.default_rng(8)
    n, A, K, gamma = 9, 3, 4, 0.9
    here = np.repeat(np.arange(n), A)[:, None]
    nxt = np.clip(here + rng.integers(-5, 3, (n * A, K)), -1, n - 1)
    probs = np.where(nxt >= 0, rng.dirichlet(np.ones(K), n * A) * 0.95, 0.0)
    pad = Padded(Layout(nxt, A), probs)
    kl, ku, _ = pad.layout.band
    assert kl != ku
    P = pad.state_major_csr().toarray()
    for seed in range(5):
        rows = np.arange(n) * A + np.random.default_rng(seed).integers(0, A, n)
        b = rng.normal(size=n)
        dense = np.linalg.solve(np.eye(n) - gamma * P[rows], b)
        np.testing.assert_allclose(solve_banded(pad, rows, b.copy(), gamma), dense, atol=1e-12)


def test_a_wide_band_goes_to_superlu(default_world, monkeypatch):
    """Above BAND_MAX (Taxi's 80 + 80) the padded path solves by SuperLU: the same values."""
    w = default_world
    base = sparse_model(w, _dirichlet(w, 9))
    policy = policy_iteration(base)[1]
    monkeypatch.setattr(padded_mod, "BAND_MAX", 4)
    wide = SparseModel(base.P, base.r, base.gamma, base.start)  # its own layout, band now
    assert wide.small and wide.padded.layout.band is None
    np.testing.assert_allclose(
        evaluate_policy(wide, policy), evaluate_policy(base, policy), rtol=0, atol=ATOL
    )
    np.testing.assert_array_equal(policy_iteration(wide)[1], policy)


def test_taxi_plans_alike_on_both_paths():
    w = load_world(data_path("worlds", "taxi-v4.json"))
    assert w.n_learnable <= solve.PADDED_MAX_STATES and solve.world_slots(w).layout.band is None

    def plans():
        return policy_iteration(sparse_model(w, w.true_outcome_probs))

    (V_p, pol_p), (V_s, pol_s) = on_both_paths(plans)
    np.testing.assert_array_equal(pol_p, pol_s)
    np.testing.assert_allclose(V_p, V_s, rtol=0, atol=ATOL)


def test_a_state_that_earns_nothing_is_worth_plus_zero(default_world):
    stay = np.zeros_like(default_world.true_outcome_probs)
    stay[:, :, STAY] = 1.0
    V, policy = policy_iteration(sparse_model(default_world, stay))
    assert (policy == 0).all() and (V == 0).all() and not np.signbit(V).any()


def test_large_worlds_keep_the_sparse_path():
    w = World(random_layout(40, 3))
    m = sparse_model(w, w.true_outcome_probs)
    assert not m.small and m.order is not None and "padded" not in m.__dict__


def test_the_performance_page_quotes_the_small_world_benchmark():
    """docs/performance.md's small-world planning table is benchmarks/results.json's
    ``small_world_planning`` (plan + evaluation to 3 digits, one solve to 2 decimals, ms)."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    rows = json.loads((root / "benchmarks" / "results.json").read_text())
    rows = rows["small_world_planning"]["rows"]
    doc = (root / "docs" / "performance.md").read_text()
    doc = doc[doc.index("## Small worlds' planning") : doc.index("## The compiled EM loop")]

    def cells(key, fmt):
        return [
            " / ".join(fmt(r[path][key]["median"] * 1e3) for r in rows) + " ms"
            for path in ("padded", "sparse")
        ]

    want = cells("plan_eval", lambda x: f"{x:.3g}" if x >= 10 else f"{x:.2f}")
    want += cells("eval", lambda x: f"{x:.2f}")
    assert [w for w in want if w not in doc] == []
