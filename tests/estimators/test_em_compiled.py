"""The compiled EM loop (em_compiled.py) against the NumPy loop it replaces (components.py):
the same chosen parameters, iteration counts and convergence, tables and KL equal to 1e-10,
on datasets like the shipped experiments' (the default world, N = 200, 2-D and 10-D
observations), at max_iter, warm-started, and on degenerate data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import ComponentCV, ComponentModel, parse_method
from orl_cli.estimators import components as C
from orl_cli.estimators.components import em_fit
from orl_cli.estimators.em_compiled import available, vexp
from orl_cli.planning.metrics import kl_divergence
from orl_cli.world.files import load_world

TOL = 1e-10


def _on_both(monkeypatch, fit):
    """fit() on the NumPy loop, then on the compiled one (which must have run)."""
    import orl_cli.estimators.em_compiled as E

    calls, run = [], E.run
    monkeypatch.setattr(E, "run", lambda *a, **k: calls.append(1) or run(*a, **k))
    out = []
    for engine in ("numpy", "compiled"):
        monkeypatch.setenv("ORL_EM", engine)
        n = len(calls)
        out.append(fit())
        assert (len(calls) > n) == (engine == "compiled")
    return out


def _both(monkeypatch, make, ds):
    """The estimator fitted on the NumPy loop, then on the compiled one."""
    return _on_both(monkeypatch, lambda: make().fit(ds.X, ds.y))


def _kl(est, ds):
    w = ds.world
    p = est.predict_proba(ds.pair_tasks()).reshape(w.true_outcome_probs.shape)
    return kl_divergence(w.true_outcome_probs, p, w)


def _same_fit(a, b, ds):
    assert a.chosen_params() == b.chosen_params()
    assert (a.n_iter_, a.converged_) == (b.n_iter_, b.converged_)
    np.testing.assert_allclose(b.table_, a.table_, rtol=0, atol=TOL)
    np.testing.assert_allclose(b.beta_, a.beta_, rtol=0, atol=TOL)
    assert abs(b.lower_bound_ - a.lower_bound_) <= TOL * max(1.0, abs(a.lower_bound_))
    assert abs(_kl(a, ds) - _kl(b, ds)) <= TOL


@pytest.mark.parametrize("dim", [2, 10])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("method", ["Comp(2)", "Comp(CV)", "Comp-post(3)"])
def test_compiled_fit_is_the_numpy_fit(default_world, monkeypatch, dim, seed, method):
    ds = sample_dataset(default_world, 200, seed, obs_dim=dim)
    kw = dict(observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=seed)

    def make():
        if method == "Comp(CV)":
            return ComponentCV(**kw)
        if method == "Comp(2)":
            return ComponentModel(n_components=2, **kw)
        return ComponentModel(n_components=3, predictive="posterior", **kw)

    _same_fit(*_both(monkeypatch, make, ds), ds)


WORLDS = Path(__file__).resolve().parents[2] / "orl_cli" / "data" / "worlds"


@pytest.mark.parametrize("world", ["frozenlake-8x8.toml", "terrains-3.toml", "taxi-v4.json"])
@pytest.mark.parametrize("method", ["Comp(2)", "Comp(CV)"])
def test_the_shipped_worlds(world, method, monkeypatch):
    """The Beyond experiments' worlds: other actions, outcomes and next-state merging."""
    w = load_world(WORLDS / world)
    ds = sample_dataset(w, 200, 4)
    spec = parse_method(method)

    def make():
        return spec.make(ds.observations, n_tasks=ds.regions.n_tasks, seed=4, world=w)

    _same_fit(*_both(monkeypatch, make, ds), ds)


def _other_sizes(A, K, seed, n=400, regions=12):
    """Two kinds of region with opposite outcome laws over A actions and K outcomes."""
    rng = np.random.default_rng(seed)
    kind = np.arange(regions) % 2
    obs = np.column_stack([kind * 2.0, -kind]) + rng.normal(0, 0.5, (regions, 2))
    laws = rng.dirichlet(np.full(K, 0.5), size=2)
    task = rng.integers(0, regions, n)
    action = rng.integers(0, A, n)
    y = np.array([rng.choice(K, p=laws[kind[t]]) for t in task])
    return obs, np.column_stack([task, action]), y


@pytest.mark.parametrize("A, K", [(6, 3), (2, 7), (4, 9)])
@pytest.mark.parametrize("seed", [0, 1])
def test_any_number_of_outcomes(A, K, seed, monkeypatch):
    """The compiled loop sizes its tables by n_outcomes as the NumPy loop does."""
    obs, X, y = _other_sizes(A, K, seed)
    kw = dict(n_tasks=len(obs), seed=seed, n_actions=A, n_outcomes=K)
    for method in ("Comp(3)", "Comp(CV)"):
        spec = parse_method(method)
        a, b = _on_both(monkeypatch, lambda: spec.make(obs, **kw).fit(X, y))  # noqa: B023
        assert a.chosen_params() == b.chosen_params()
        assert (a.n_iter_, a.converged_) == (b.n_iter_, b.converged_)
        assert a.table_.shape == (len(obs), A, K)
        np.testing.assert_allclose(b.table_, a.table_, rtol=0, atol=TOL)
    counts = np.stack([a.counts_.reshape(len(obs), A * K)] * 2)
    counts[1, ::3] = 0.0
    args = (counts, obs, 2, [1e-3, 1.0])
    _same_result(
        _fit("numpy", *args, seed=seed, record=True, n_outcomes=K),
        _fit("compiled", *args, seed=seed, record=True, n_outcomes=K),
    )


def _counts(default_world, seed, dim, folds=3):
    """(F, U, n_cells) counts of a few 'folds' (the data with some regions held out) and obs."""
    ds = sample_dataset(default_world, 200, seed, obs_dim=dim)
    est = ComponentModel(observations=ds.observations, n_tasks=ds.regions.n_tasks)
    obs, X, y = est._prepare(ds.X, ds.y)
    counts = est._counts(X, y)
    U = len(obs)
    c = np.stack([counts[:U].reshape(U, -1)] * folds)
    for f in range(1, folds):
        c[f, f - 1 :: folds + 1] = 0.0
    return c, obs


def _same_result(
    a: C.EMResult, b: C.EMResult, history=True, alpha=True, tol=TOL, log_rtol=TOL, alpha_tol=1e-8
):
    """Equal iteration counts and convergence; parameters, gates, tables to 1e-10 (alpha,
    which the tables do not pin down where reg = 0 leaves it flat, to 1e-8 unless not)."""
    np.testing.assert_array_equal(a.n_iter, b.n_iter)
    np.testing.assert_array_equal(a.converged, b.converged)
    for name in ("beta", "posterior"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=tol)
    # the gate as probabilities to 1e-10; its logs, which reach -17 where a component is
    # unlikely, to 1e-10 relative
    np.testing.assert_allclose(np.exp(b.log_gate), np.exp(a.log_gate), rtol=0, atol=tol)
    np.testing.assert_allclose(b.log_gate, a.log_gate, rtol=log_rtol, atol=tol)
    np.testing.assert_allclose(b.region_tables("prior"), a.region_tables("prior"), atol=tol)
    np.testing.assert_allclose(b.lower_bound, a.lower_bound, rtol=TOL)
    if alpha:
        np.testing.assert_allclose(b.theta[0], a.theta[0], rtol=0, atol=alpha_tol)
    if history:
        assert len(a.history) == len(b.history)
        for x, y in zip(a.history, b.history, strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-9)


def _fit(engine, *args, **kw):
    return em_fit(*args, engine=engine, **kw)


def _own_sensitivity(a: C.EMResult, counts, obs, *args, **kw) -> tuple[float, float, float]:
    """How far the NumPy reference itself moves when the observations change in their last
    bits (relative 1e-15, two draws): absolutely on tables, beta and posterior, relatively on
    the log gate, absolutely on the gate's weights alpha. The two engines sum in different
    orders, so they cannot agree more closely than the problem allows."""
    rng = np.random.default_rng(0)
    worst, log_rel, alpha = 0.0, 0.0, 0.0
    for _ in range(2):
        c = _fit("numpy", counts, obs * (1 + 1e-15 * rng.standard_normal(obs.shape)), *args, **kw)
        pairs = ((a.beta, c.beta), (a.posterior, c.posterior))
        pairs += ((a.region_tables("prior"), c.region_tables("prior")),)
        worst = max([worst] + [float(np.abs(x - y).max()) for x, y in pairs])
        rel = np.abs(a.log_gate - c.log_gate) / np.maximum(np.abs(a.log_gate), 1.0)
        log_rel = max(log_rel, float(rel.max()))
        alpha = max(alpha, float(np.abs(a.theta[0] - c.theta[0]).max()))
    return worst, log_rel, alpha


@pytest.mark.parametrize("dim, M", [(2, 2), (2, 3), (10, 2), (3, 1)])
def test_em_fit_every_fold_grid_point_and_restart(default_world, dim, M):
    counts, obs = _counts(default_world, 3, dim)
    args = (counts, obs, M, [1e-3, 0.1, 1.0])
    a = _fit("numpy", *args, seed=3, record=True)
    b = _fit("compiled", *args, seed=3, record=True)
    # 1e-10, or 4x the reference's own spread under last-bit changes where the fit is that
    # ill-conditioned (M = 3 at 2-D, std 0.75: 3.2e-9 on the tables and the posterior, the
    # engines 1.5e-9; log gates near -31, relative, 8e-8 and 1.4e-7; the flat gate weights)
    noise, log_rel, alpha = _own_sensitivity(a, counts, obs, M, [1e-3, 0.1, 1.0], seed=3)
    assert noise < 1e-8 and log_rel < 1e-6 and alpha < 1e-4, (noise, log_rel, alpha)
    tols = dict(tol=max(TOL, 4 * noise), log_rtol=max(TOL, 4 * log_rel))
    _same_result(a, b, alpha_tol=max(1e-8, 4 * alpha), **tols)
    assert M == 1 or a.n_iter.min() < a.n_iter.max()  # problems of their own lengths


def test_a_fit_that_stops_at_max_iter(default_world):
    counts, obs = _counts(default_world, 5, 2)
    args = (counts, obs, 3, [1e-3, 1.0])
    a = _fit("numpy", *args, seed=5, max_iter=7, record=True)
    b = _fit("compiled", *args, seed=5, max_iter=7, record=True)
    assert (a.n_iter == 7).all() and not a.converged.any()
    _same_result(a, b)


def test_a_warm_started_fit(default_world):
    counts, obs = _counts(default_world, 6, 10)
    cold = _fit("numpy", counts, obs, 2, [0.1, 1.0], seed=6, max_iter=8)
    for engine_pair in [("numpy", "compiled")]:
        a, b = (_fit(e, counts, obs, 2, [0.1, 1.0], init=cold.solution) for e in engine_pair)
        _same_result(a, b)


def test_degenerate_data(default_world):
    counts, obs = _counts(default_world, 7, 2)
    empty = np.zeros_like(counts[:1])  # no region has data: nothing to fit but the prior
    for c in (empty, np.concatenate([counts[:1], empty])):  # ... or a fold has none
        a = _fit("numpy", c, obs, 2, [1e-3, 1.0], seed=7, record=True)
        b = _fit("compiled", c, obs, 2, [1e-3, 1.0], seed=7, record=True)
        _same_result(a, b)
    one = counts[:, :1]  # a single region, no penalty: alpha is flat along its slope
    _same_result(
        _fit("numpy", one, obs[:1], 2, [0.0], seed=1),
        _fit("compiled", one, obs[:1], 2, [0.0], seed=1),
        alpha=False,
    )
    same_obs = np.zeros_like(obs)  # every observation equal: a singular design
    a = _fit("numpy", counts, same_obs, 2, [0.0, 1.0], seed=2)
    b = _fit("compiled", counts, same_obs, 2, [0.0, 1.0], seed=2)
    _same_result(a, b, history=False, alpha=False)


def test_the_engine_is_chosen_by_parameter_or_environment(default_world, monkeypatch):
    counts, obs = _counts(default_world, 8, 2, folds=1)
    calls = []
    import orl_cli.estimators.em_compiled as E

    run = E.run
    monkeypatch.setattr(E, "run", lambda *a, **k: calls.append(1) or run(*a, **k))
    em_fit(counts, obs, 2, [1.0], seed=0)
    assert calls == [1]
    monkeypatch.setenv("ORL_EM", "numpy")
    em_fit(counts, obs, 2, [1.0], seed=0)
    assert calls == [1]
    em_fit(counts, obs, 2, [1.0], seed=0, engine="compiled")
    assert calls == [1, 1]
    em_fit(counts, obs.round().astype(int) % 3, 2, [1.0], seed=0, engine="compiled")
    assert calls == [1, 1]  # Naive Bayes gating stays on NumPy
    with pytest.raises(OrlError, match="unknown EM engine"):
        em_fit(counts, obs, 2, [1.0], engine="jax")


def test_vexp_is_libm_exp_to_rounding():
    x = np.concatenate(
        [
            np.linspace(-750.0, 0.0, 100_001),
            -np.logspace(-300, 2.8, 5001),
            [0.0, -0.0, -np.inf, -745.13, -745.14, -708.4, -1e-310, 1.0, 50.0, 709.0],
        ]
    )
    out = np.empty_like(x)
    vexp(x, out)
    want = np.exp(x)
    normal = want > np.finfo(float).tiny
    np.testing.assert_allclose(out[normal], want[normal], rtol=1e-15, atol=0)
    np.testing.assert_allclose(out[~normal], want[~normal], rtol=0, atol=1e-322)
    np.testing.assert_array_equal(out == 0.0, want == 0.0)  # underflow where libm's does


def test_the_performance_page_quotes_the_stored_measurements():
    """docs/performance.md's compiled-loop numbers are those of benchmarks/results.json."""
    import json

    root = Path(__file__).resolve().parents[2]
    res = json.loads((root / "benchmarks" / "results.json").read_text())
    doc = (root / "docs" / "performance.md").read_text()
    doc = doc[doc.index("## The compiled EM loop") : doc.index("## What bounds")]
    eng = res["em_engines"]
    fp, cc = eng["fresh_process"], eng["compile"]
    want = [f"{fp[e]['extra_cpu_s']:.2f} s CPU" for e in ("compiled", "numba")]
    want += [f"{cc[f'{e}_cpu_s']:.1f} s CPU" for e in ("compiled", "numba")]
    for e in ("numpy", "compiled"):
        want.append(
            f"{eng['exp'][f'{e}_exp_ns_2000']:.2f} / {eng['exp'][f'{e}_exp_ns_1000000']:.2f}"
        )
    for r in eng["rows"]:
        assert r["same_choices_and_n_iter"] == r["numba_same_choices_and_n_iter"] == 5
        assert r["datasets"] == 5
        want += [
            f"{r[f'{e}_cpu_ms']['median']:.1f} ms ({r[f'{e}_cpu_ms']['min']:.1f}–"
            f"{r[f'{e}_cpu_ms']['max']:.1f})"
            for e in ("numpy", "compiled", "numba")
        ]
        want.append(
            f"{r['ratio_median']:.2f}× (per dataset {r['ratio_per_dataset_min']:.2f}–"
            f"{r['ratio_per_dataset_max']:.2f}) | {r['numba_over_compiled']:.2f} |"
        )
    assert max(r["max_table_diff"] for r in eng["rows"]) <= TOL
    lim = {(r["obs_dim"], r["method"], r["engine"]): r["ratio"] for r in res["em_limit"]["rows"]}
    for d, m in [(2, "Comp(CV)"), (10, "Comp(CV)"), (2, "Comp(2)"), (10, "Comp(2)")]:
        want.append(f"{lim[d, m, 'numpy']:.1f}× → {lim[d, m, 'compiled']:.1f}×")
    rep = res["reproduce_engines"]
    assert rep["cold"]
    for k in ("total_s", "cpu_s", "run_s"):
        for e in ("numpy", "compiled"):
            x = rep["versions"][f"HEAD:{e}"][k]
            want.append(f"{x['median']:.1f} s ({x['min']:.1f}–{x['max']:.1f})")
        ratio = (
            rep["versions"]["HEAD:compiled"][k]["median"]
            / rep["versions"]["HEAD:numpy"][k]["median"]
        )
        want.append(f"{ratio:.2f}×")
    assert all(all(v) for v in rep["report_md_identical"].values())
    then = res["reproduce_vs_filing"]["versions"]
    for k in ("total_s", "cpu_s", "run_s"):
        o, c = then["987eda9"][k], then["HEAD:compiled"][k]
        want += [f"{x['median']:.1f} s ({x['min']:.1f}–{x['max']:.1f})" for x in (o, c)]
        want.append(f"{c['median'] / o['median']:.2f}× |")
    for r in rep["rows"]["HEAD:compiled"]:
        assert r["rows"] == 5100 and r["value_differ"] == 0
        assert r["params_differ"] == r["n_iter_differ"] == r["converged_differ"] == 0
        assert r["kl_max_abs_diff"] < 3e-7
    assert [w for w in want if w not in doc] == []


def test_the_extension_is_built_and_is_the_default(monkeypatch):
    """make install builds the C loop (a compiler is on every machine the project runs on):
    without it em_fit would quietly fall back to the NumPy loop, 2-3x slower, so a missing
    build fails here instead of skipping; it runs the widest instruction set the CPU has."""
    from orl_cli.estimators import em_compiled
    from orl_cli.estimators.components import use_compiled
    from orl_cli.estimators.gating import SoftmaxGating

    assert available()
    assert em_compiled._emloop.isa() in ("avx512", "avx2", "baseline")
    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if " avx512dq " in flags and " avx512vl " in flags and " avx512bw " in flags:
        assert em_compiled._emloop.isa() == "avx512"
    monkeypatch.delenv("ORL_EM", raising=False)
    assert use_compiled(None, SoftmaxGating, 0.25)
    assert not use_compiled("numpy", SoftmaxGating, 0.25)
    monkeypatch.setattr(em_compiled, "_emloop", None)  # not built: the NumPy loop
    assert not use_compiled(None, SoftmaxGating, 0.25)


def test_bad_buffers_are_refused_before_any_work():
    """The C loop checks every array's size against the shapes it is given."""
    from orl_cli.estimators import em_compiled

    rng = np.random.default_rng(0)
    U, M, d = 6, 2, 3
    cT = rng.integers(0, 3, size=(1, U, 36)).astype(float)
    X = np.hstack([np.ones((U, 1)), rng.normal(size=(U, d - 1))])
    R0 = rng.dirichlet(np.ones(M), size=(2, U)).swapaxes(-1, -2)
    steps = np.tile(np.eye(d), (2, 1, 1))
    args = (cT, np.ones((1, U)), X, np.zeros(2, int), np.ones(2), steps, np.full(2, 1e-5))
    beta, *_ = em_compiled.run(*args, 0.25, 4, M, 36, 20, R0=R0)
    np.testing.assert_allclose(beta.reshape(2, M, 4, 9).sum(-1), 1.0)
    with pytest.raises(ValueError, match="steps holds"):
        em_compiled.run(*args[:5], steps[:1], args[6], 0.25, 4, M, 36, 20, R0=R0)
    with pytest.raises(ValueError, match="fold out of range"):
        em_compiled.run(*args[:3], np.array([0, 1]), *args[4:], 0.25, 4, M, 36, 20, R0=R0)
    with pytest.raises(ValueError, match="impossible shapes"):
        em_compiled.run(*args, 0.25, 5, M, 36, 20, R0=R0)  # 36 cells are not 5 actions


ISA_PROBE = """
import json, os, sys
import numpy as np
from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import ComponentCV
from orl_cli.estimators.em_compiled import _emloop
from orl_cli.world.files import load_world
ds = sample_dataset(load_world(), 200, 1, obs_dim=int(sys.argv[1]))
fits = []
for engine in ("numpy", "compiled"):
    os.environ["ORL_EM"] = engine
    est = ComponentCV(observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=1)
    est.fit(ds.X, ds.y)
    fits.append((est.chosen_params(), int(est.n_iter_), est.table_))
(pa, na, ta), (pb, nb, tb) = fits
print(json.dumps([_emloop.isa(), pa == pb, na == nb, float(np.abs(ta - tb).max())]))
"""


@pytest.mark.parametrize("isa", ["avx2", "baseline"])
def test_every_instruction_set_copy_is_the_numpy_fit(isa):
    """The AVX2 and baseline copies of the C loop (what machines without AVX-512 run) fit as
    the NumPy loop does, run here through ORL_EM_ISA (where this CPU has AVX2)."""
    import json
    import subprocess
    import sys

    flags = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    if isa == "avx2" and " avx2 " not in flags:
        pytest.skip("this CPU has no AVX2")
    for dim in (2, 10):
        env = {**__import__("os").environ, "ORL_EM_ISA": isa}
        out = subprocess.run(
            [sys.executable, "-c", ISA_PROBE, str(dim)], capture_output=True, text=True, env=env
        )
        assert out.returncode == 0, out.stderr
        ran, same_params, same_n_iter, diff = json.loads(out.stdout.strip().splitlines()[-1])
        assert (ran, same_params, same_n_iter) == (isa, True, True)
        assert diff <= TOL
