"""The gating's numerical pieces (gating.py): the blockwise sum of logs, the Newton step's
reduced Hessian, and the gate's log-normaliser against plain log-softmax."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import log_softmax

from orl_cli.estimators.gating import SoftmaxGating, params, set_params, sum_log


@settings(max_examples=60, deadline=None)
@given(
    B=st.integers(1, 4),
    U=st.integers(0, 700),
    cap=st.sampled_from([1.0, 2.0, 3.0, 10.0, 2.0**200]),
    seed=st.integers(0, 2**31 - 1),
)
def test_sum_log_is_the_weighted_sum_of_logs(B, U, cap, seed):
    """Blocks of every length, a remainder or none, zero weights, x at both ends of [1, cap]."""
    rng = np.random.default_rng(seed)
    x = np.exp(rng.uniform(0.0, np.log(cap), size=(B, 1, U)))
    x[..., : U // 7] = cap
    w = (rng.random((B, 1, U)) < 0.8).astype(float)
    want = (w * np.log(x)).sum(axis=(-2, -1))
    np.testing.assert_allclose(sum_log(x, w, cap), want, rtol=1e-12, atol=1e-9)


def test_sum_log_never_overflows_at_the_cap():
    x = np.full((2, 1, 5000), 3.0)
    got = sum_log(x, np.ones_like(x), 3.0)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, 5000 * np.log(3.0), rtol=1e-12)


def gating(M, seed=0, B=3, U=40, K=2):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(U, K))
    has_data = rng.random((1, U)) < 0.7
    regs = rng.choice([0.0, 1e-3, 1.0], size=B)
    gate = SoftmaxGating(obs, regs, has_data, np.zeros(B, dtype=int), M)
    alpha = rng.normal(size=(B, M, K + 1))
    set_params(gate, gate._at(alpha - alpha.mean(axis=1, keepdims=True)))  # sum-to-zero
    R = rng.dirichlet(np.ones(M), size=(B, U)).swapaxes(-1, -2)
    return gate, R


@pytest.mark.parametrize("M", [2, 3, 4])
def test_gate_log_normaliser_matches_log_softmax(M):
    gate, _ = gating(M)
    _, z, p, ln, lp = gate._at(gate.alpha)
    full = log_softmax(gate.alpha @ gate.X.T, axis=-2)
    np.testing.assert_allclose(z - z.max(axis=-2, keepdims=True), z, atol=0)
    np.testing.assert_allclose(np.log(p), full, atol=1e-12)
    log_z = (z - full)[:, :1]  # the per-region constant log Z_u
    np.testing.assert_allclose(ln, (gate.w * log_z).sum(axis=(-2, -1)), rtol=1e-12)
    w = gate.alpha[..., 1:]  # intercepts are not penalised
    np.testing.assert_allclose(lp, -0.5 * gate.reg[:, 0, 0] * (w**2).sum(axis=(1, 2)), rtol=1e-12)


@pytest.mark.parametrize("M", [2, 3, 4])
def test_newton_step_solves_the_reduced_hessian_of_q(M):
    """alpha + T H^-1 T' g with H = T' (X' W (diag p - p p') X + reg pen) T built by hand,
    T the map from the first M-1 classes to all M (alpha_M = -sum of the others)."""
    gate, R = gating(M, seed=M)
    alpha, p = gate.alpha, gate._at(gate.alpha)[2]
    grad = gate._grad(alpha, R, p)
    got = gate._newton(alpha, grad, p)
    d = gate.X.shape[1]
    T = np.kron(np.vstack([np.eye(M - 1), -np.ones((1, M - 1))]), np.eye(d))
    for b in range(len(alpha)):
        w, pb = gate.w[b, 0], p[b]
        H = np.zeros((M * d, M * d))
        for m in range(M):
            for n in range(M):
                s = w * pb[m] * ((m == n) - pb[n])
                H[m * d : (m + 1) * d, n * d : (n + 1) * d] = gate.X.T @ (s[:, None] * gate.X)
        H += np.kron(np.eye(M), gate.reg[b, 0, 0] * gate.pen)
        Hr = T.T @ H @ T
        step = T @ np.linalg.solve(Hr, T.T @ grad[b].ravel())
        np.testing.assert_allclose(got[b], alpha[b] + step.reshape(M, d), rtol=1e-7, atol=1e-9)


def test_shorter_step_raises_q_where_the_full_step_would_lower_it():
    """An overshooting step (30 Newton steps long) lowers Q; the fallback takes a fraction of
    it or the bound step, raises Q for every problem, and never returns the overshoot."""
    gate, R = gating(3, seed=7, B=4)
    old = params(gate)
    grad = gate._grad(gate.alpha, R, gate._p)
    newton = gate._newton(gate.alpha, grad, gate._p)
    far = gate.alpha + 30.0 * (newton - gate.alpha)
    assert np.all(gate._gain(R, old, gate._at(far)) < 0)  # the case the fallback is for
    got = gate._shorter_step(R, old, far, grad)
    assert np.all(gate._gain(R, old, got) > 0)
    bound = gate.alpha + grad @ np.swapaxes(gate.step, -1, -2)
    for b in range(len(R)):
        options = [gate.alpha[b] + t * (far[b] - gate.alpha[b]) for t in (0.5, 0.25, 0.125)]
        assert any(np.allclose(got[0][b], x) for x in [*options, bound[b]])


# --- the gating parameter of Comp(M) and Comp(CV) ---------------------------------------------
def _gating_fit(obs, gating, cls=None, **kw):
    from orl_cli.datasets.dataset import sample_dataset
    from orl_cli.estimators import ComponentModel
    from orl_cli.world.files import load_world

    ds = sample_dataset(load_world(), 200, 4, obs_kind="discrete")
    cls = cls or ComponentModel
    est = cls(obs(ds.observations), gating=gating, n_init=3, random_state=0, **kw)
    return est.fit(ds.X, ds.y)


def test_auto_gating_is_the_dtype_rule_exactly():
    """'auto' is Naive Bayes for an integer array, softmax for a float one; the explicit
    names (and the old spelling naive_bayes) give the very same fit."""
    as_int, as_float = (lambda o: o), (lambda o: o.astype(float))
    nb = _gating_fit(as_int, "auto")
    assert nb.gating_ == "naive-bayes" and nb.chosen_params()["gating"] == "naive-bayes"
    for name in ("naive-bayes", "naive_bayes"):
        twin = _gating_fit(as_int, name)
        np.testing.assert_array_equal(twin.transition_table(), nb.transition_table())
    soft = _gating_fit(as_float, "auto")
    assert soft.gating_ == "softmax"
    np.testing.assert_array_equal(
        _gating_fit(as_float, "softmax").transition_table(), soft.transition_table()
    )
    assert np.abs(soft.transition_table() - nb.transition_table()).max() > 1e-3


def test_one_float_column_no_longer_decides_the_gating_silently():
    """Integer features with one column stored as float: 'auto' goes to softmax (the dtype
    rule, documented), and gating='naive-bayes' fits exactly the all-integer model."""

    def mixed(o):
        return np.column_stack([o[:, :1].astype(float), o[:, 1:]])

    nb = _gating_fit(lambda o: o, "naive-bayes")
    assert _gating_fit(mixed, "auto").gating_ == "softmax"
    explicit = _gating_fit(mixed, "naive-bayes")
    assert explicit.gating_ == "naive-bayes"
    np.testing.assert_array_equal(explicit.transition_table(), nb.transition_table())


def test_comp_cv_reports_its_gating():
    from orl_cli.estimators import ComponentCV

    cv = _gating_fit(lambda o: o, "auto", cls=ComponentCV, n_components_grid=(1, 2))
    assert cv.gating_ == "naive-bayes"
    assert cv.chosen_params() == {**cv.best_params_, "gating": "naive-bayes"}


@pytest.mark.parametrize(
    "obs, gating, message",
    [
        (lambda o: o, "logistic", "unknown gating 'logistic': use auto, softmax, naive-bayes"),
        (lambda o: o + 0.5, "naive-bayes", "gating='softmax'"),
        (lambda o: o - 1, "naive-bayes", "non-negative integer-coded"),
    ],
)
def test_bad_gating_is_a_one_line_error(obs, gating, message):
    from orl_cli.errors import OrlError

    with pytest.raises(OrlError, match=re.escape(message)):
        _gating_fit(obs, gating)
