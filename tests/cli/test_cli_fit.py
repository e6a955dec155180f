"""`orl fit` and `orl eval --model` through Typer's CliRunner: JSON summaries, model files that
match the library, general region maps, and user errors (exit 2, one line, no traceback)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import SMALL, ok, run

from orl_cli.datasets.dataset import load_dataset, sample_dataset, save_dataset
from orl_cli.datasets.modelfile import read_model
from orl_cli.estimators import fit_dataset
from orl_cli.planning.metrics import kl_divergence, policy_value
from orl_cli.world.layouts import random_layout
from orl_cli.world.regions import RegionMap
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES
from orl_cli.world.worlds import World


def fit_json(d, method, out, seed=0):
    res = ok("fit", d, "--method", method, "--seed", seed, "--out", out, "--json")
    return json.loads(res.stdout), res


def test_fit_help_has_an_example():
    res = ok("fit", "--help")
    assert "Example: orl fit" in res.stdout and "--method" in res.stdout


@pytest.mark.parametrize(
    "method, label, params",
    [
        ("single task", "Single task", {}),
        ("comp(1)", "Comp(1)", {}),
        ("Comp(M=2, reg=0.1)", "Comp(M=2, reg=0.1)", {"M": 2, "reg": 0.1, "gating": "softmax"}),
        ("Sim(sigma=3)", "Sim(sigma=3)", {"sigma": 3.0}),
        ("sim(cv)", "Sim(CV)", None),
        ("Comp(CV)", "Comp(CV)", None),
        ("Comp-post(2)", "Comp-post(2)", {"M": 2, "reg": 1e-3, "gating": "softmax"}),
    ],
)
def test_fit_then_eval_matches_the_library(tmp_path, saved_dataset, method, label, params):
    ds, d = saved_dataset
    out = tmp_path / "model.parquet"
    info, res = fit_json(d, method, out, seed=3)
    assert res.stderr == ""  # converged: no warnings
    assert info["method"] == label and info["out"] == str(out) and info["fit_seconds"] >= 0
    if params is not None:
        assert info["params"] == params
    elif label == "Sim(CV)":
        assert set(info["params"]) == {"sigma"}
        assert info["params"]["sigma"] in (1.5, 3.0, 4.5, 6.0, 10.0)
    else:
        assert info["params"]["M"] in (1, 2, 3) and info["params"]["reg"] in (1e-3, 0.1, 1.0)
        assert info["params"]["gating"] == "softmax"
    probs, meta = read_model(str(out), ds.world)  # a str path, as load_dataset takes
    assert meta["method"] == label and meta["params"] == info["params"]
    lib, est = fit_dataset(load_dataset(d), method, seed=3)
    np.testing.assert_allclose(probs, lib, rtol=1e-12, atol=1e-15)
    assert est.chosen_params() == info["params"]
    assert info["n"] == ds.n
    if label.startswith("Comp") and label != "Comp(1)":  # EM: its status, as JSON
        assert info["converged"] is est.converged_ is True
        assert info["n_iter"] == est.n_iter_ >= 1
        assert info["lower_bound"] == pytest.approx(est.lower_bound_, rel=1e-12)
    else:
        assert info["converged"] is info["n_iter"] is info["lower_bound"] is None
    ev = json.loads(ok("eval", d, "--model", out, "--json").stdout)
    w = ds.world
    assert ev["method"] == label and ev["params"] == info["params"]
    assert ev["kl"] == pytest.approx(kl_divergence(w.true_outcome_probs, lib), rel=1e-9)
    assert ev["value"] == pytest.approx(policy_value(w, lib), rel=1e-9)
    assert ev["value"] <= ev["optimal_value"] + 1e-9


def test_fit_summary_line_and_seed_reproducibility(tmp_path, saved_dataset):
    ds, d = saved_dataset
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    res = ok("fit", d, "--method", "Comp(2)", "--seed", "5", "--out", a)
    line = res.stdout.strip()
    assert line.startswith('Comp(2) {"M": 2, "reg": 0.001, "gating": "softmax"} fitted on ')
    assert f"fitted on {ds.n} transitions" in line and "EM converged in " in line
    assert str(a) in line and "\n" not in line
    ok("fit", d, "--method", "Comp(2)", "--seed", "5", "--out", b)
    np.testing.assert_array_equal(read_model(a, ds.world)[0], read_model(b, ds.world)[0])


def test_fit_discrete_observations(tmp_path):
    d = tmp_path / "disc"
    ok("data", "--out", d, "--obs-kind", "discrete", "-n", "150", "--seed", "2")
    info, _ = fit_json(d, "Comp(2)", tmp_path / "m.parquet", seed=2)
    assert info["params"] == {"M": 2, "reg": 1e-3, "gating": "naive-bayes"}
    ds = load_dataset(d)
    probs, _ = read_model(tmp_path / "m.parquet", ds.world)
    pooled, _ = fit_dataset(ds, "Comp(1)")
    assert np.abs(probs - pooled).max() > 0.05  # the gating does split the regions


# --- general regions (paper 3.2) ------------------------------------------------------------
def general_regions(w):
    """Two-state regions over up/down, per-state regions over left/right for every third
    state, and every other pair in no region."""
    L = w.n_learnable
    region = np.full((L, N_ACTIONS), -1)
    ids = np.arange(L)
    region[:, 0] = region[:, 1] = ids // 2
    side = ids % 3 == 0
    n_pairs = (L + 1) // 2
    region[side, 2] = region[side, 3] = n_pairs + np.arange(side.sum())
    region[ids % 5 == 4, :2] = -1  # some states in no region at all (with ids % 3 != 0)
    used, flat = np.unique(region[region >= 0], return_inverse=True)
    out = np.full_like(region, -1)
    out[region >= 0] = flat
    return RegionMap(out, len(used))


@pytest.mark.parametrize("method", ["Comp(2)", "Sim(CV)", "Single task"])
def test_fit_and_eval_on_a_general_region_map(tmp_path, default_world, method):
    rm = general_regions(default_world)
    ds = sample_dataset(default_world, 300, 4, regions=rm)
    d = save_dataset(ds, tmp_path / "general")
    loaded = load_dataset(d)
    np.testing.assert_array_equal(loaded.regions.region, rm.region)
    np.testing.assert_allclose(loaded.observations, ds.observations)
    out = tmp_path / "m.parquet"
    info, _ = fit_json(d, method, out, seed=1)
    probs, _ = read_model(out, ds.world)
    np.testing.assert_allclose(probs, fit_dataset(ds, method, seed=1)[0], rtol=1e-12)
    # pairs in no region: their own smoothed counts (single task), whatever the method
    c = np.zeros((ds.world.n_learnable, N_ACTIONS, N_OUTCOMES))
    np.add.at(c, (ds.world.learnable_index[ds.states], ds.actions, ds.outcomes), 1)
    none = rm.region < 0
    assert none.any() and (~none).any()
    single = (c[none] + 0.25) / (c[none].sum(-1, keepdims=True) + 9 * 0.25)
    np.testing.assert_allclose(probs[none], single, rtol=1e-9)
    ev = json.loads(ok("eval", d, "--model", out, "--json").stdout)
    assert ev["method"] == info["method"]
    assert ev["kl"] == pytest.approx(kl_divergence(ds.world.true_outcome_probs, probs), rel=1e-9)


# --- user errors ------------------------------------------------------------------------------
def _nan_observations(tmp_path):
    ds = sample_dataset(World(SMALL), 20, 0)
    d = save_dataset(ds, tmp_path / "nan")
    t = pq.read_table(d / "observations.parquet")
    col = t.column("obs_1").to_numpy().copy()
    col[1] = np.nan
    t = t.set_column(t.column_names.index("obs_1"), "obs_1", pa.array(col))
    pq.write_table(t, d / "observations.parquet")
    return d


def _small(tmp_path, n=30):
    return save_dataset(sample_dataset(World(SMALL), n, 0), tmp_path / f"small{n}")


def _model_of(tmp_path, world):
    d = save_dataset(sample_dataset(world, 40, 0), tmp_path / "other")
    m = tmp_path / "other.parquet"
    ok("fit", d, "--method", "Sim(fixed)", "--out", m)
    return m


def _model_of_another_layout(tmp_path):
    m = _model_of(tmp_path, World(random_layout(7, 1)))
    return ["eval", _small(tmp_path), "--model", m]


def _model_of_other_dynamics(tmp_path):
    """Same layout, other slip probability: shapes match, only the fingerprint tells."""
    m = _model_of(tmp_path, World(SMALL, fail_slippery=0.6))
    return ["eval", _small(tmp_path), "--model", m]


def _not_parquet_model(tmp_path):
    m = tmp_path / "m.parquet"
    m.write_bytes(b"PAR1 garbage")
    return ["eval", _small(tmp_path), "--model", m]


FIT_ERRORS = {
    "unknown method": (["--method", "Foo(2)"], "unknown method 'Foo(2)': valid forms are"),
    "sigma zero": (["--method", "Sim(sigma=0)"], "must be positive"),
    "sigma negative": (["--method", "Sim(-1)"], "must be positive"),
    "M zero": (["--method", "Comp(0)"], "must be at least 1"),
    "M fraction": (["--method", "Comp(M=1.5)"], "whole number"),
    "reg negative": (["--method", "Comp(M=2, reg=-1)"], "non-negative"),
    "M infinite": (["--method", "Comp(M=inf)"], "M"),
}


@pytest.mark.parametrize("case", list(FIT_ERRORS))
def test_bad_method_is_a_one_line_user_error(tmp_path, case):
    extra, fragment = FIT_ERRORS[case]
    out = tmp_path / "m.parquet"
    res = run("fit", _small(tmp_path), *extra, "--out", out)
    _assert_user_error(res, fragment)
    assert not out.exists()


BAD_INPUTS = {
    "missing dataset": (lambda t: ["fit", t / "none", "--out", t / "m.parquet"], "not found"),
    "NaN observations": (
        lambda t: ["fit", _nan_observations(t), "--method", "Comp(2)", "--out", t / "m.parquet"],
        "NaN",
    ),
    "too few for CV": (
        lambda t: ["fit", _small(t, 3), "--method", "Sim(CV)", "--out", t / "m.parquet"],
        "too few",
    ),
    "unwritable out": (
        lambda t: ["fit", _small(t), "--method", "Comp(1)", "--out", t / "no" / "m.parquet"],
        "cannot write model file",
    ),
    "model of another layout": (_model_of_another_layout, "another world"),
    "model of other dynamics": (_model_of_other_dynamics, "another world"),
    "model not parquet": (_not_parquet_model, "not a readable Parquet"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_a_one_line_user_error(tmp_path, case):
    make_args, fragment = BAD_INPUTS[case]
    _assert_user_error(run(*make_args(tmp_path)), fragment)


def _assert_user_error(res, fragment):
    assert res.exit_code == 2, (res.stdout, res.stderr, res.exception)
    assert isinstance(res.exception, SystemExit)  # not an uncaught library exception
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert fragment in lines[0]
    assert "Traceback" not in res.output


def test_zero_reg_is_accepted_and_fits(tmp_path, saved_dataset):
    """'Comp(M=2, reg=0)' parses (reg >= 0), so fitting it must work, not crash in Newton."""
    ds, d = saved_dataset
    info, _ = fit_json(d, "Comp(M=2, reg=0)", tmp_path / "m.parquet")
    assert info["params"] == {"M": 2, "reg": 0.0, "gating": "softmax"}
    probs, _ = read_model(tmp_path / "m.parquet", ds.world)
    np.testing.assert_allclose(probs.sum(-1), 1.0)
