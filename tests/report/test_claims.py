"""The paper's claims tested on a store: each claim can hold and can fail."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from orl_cli.report.claims import calibration_rows, evaluate_claims, render_claims
from orl_cli.report.published import load_published

RUNS = 20


def _rows(exp, obs_dim, metric, means: dict, noise=0.01, seed=0, opt=None):
    rng = np.random.default_rng(seed)
    out = []
    for (method, n), mu in means.items():
        for r in range(RUNS):
            row = {"experiment": exp, "run_id": "main", "obs_dim": obs_dim, "n": n, "run": r}
            row.update({"method": method, "kl": np.nan, "value": np.nan, "optimal_value": opt})
            row[metric] = mu + noise * rng.standard_normal()
            out.append(row)
    return out


def _table1(comp2=0.10):
    base = {"Comp(1)": 0.24, "Comp(2)": comp2, "Comp(3)": 0.12, "Comp(CV)": 0.11}
    base.update({"Sim(fixed)": 0.125, "Sim(CV)": 0.13, "Single task": 1.5})
    return {(m, n): v + (0.1 if n == 100 else 0) for m, v in base.items() for n in (100, 200)}


def _claims(rows, like=None):
    return {c.number: c for c in evaluate_claims(pd.DataFrame(rows), like or {})}


def test_claims_hold_on_the_papers_shape():
    c = _claims(_rows("paper-2d", 2, "kl", _table1()))
    assert c[1].held and c[2].held and c[3].held
    assert "N = 200: Comp(2) 0.10" in c[1].evidence and "best" in c[1].evidence


def test_claims_fail_when_the_numbers_say_otherwise():
    c = _claims(_rows("paper-2d", 2, "kl", _table1(comp2=0.2)))
    assert c[1].held is False and "(significant)" in c[1].evidence
    worse = _table1()
    worse[("Sim(CV)", 100)] = 1.7  # above Single task
    worse[("Comp(CV)", 200)] = 0.2  # far from the best fixed method
    c = _claims(_rows("paper-2d", 2, "kl", worse))
    assert c[2].held is False and "Sim(CV) at N = 100" in c[2].evidence
    assert c[3].held is False


def test_value_and_degradation_claims():
    values = {("Comp(CV)", 200): 0.79, ("Sim(CV)", 200): 0.78, ("Comp(1)", 200): 0.6}
    rows = _rows("paper-2d", 2, "value", values, opt=0.8)
    t1 = _table1()
    rows += _rows("paper-2d", 2, "kl", t1, seed=1)
    t3 = {k: v + (0.1 if k[0] == "Sim(CV)" else 0.02) for k, v in t1.items()}
    rows += _rows("paper-10d", 10, "kl", t3, seed=1)
    c = _claims(rows)
    assert c[4].held and c[5].held
    t3 = {k: v + 0.02 for k, v in t1.items()}
    rows = _rows("paper-2d", 2, "kl", t1, seed=1) + _rows("paper-10d", 10, "kl", t3, seed=1)
    assert _claims(rows)[5].held is False
    low = {**values, ("Sim(CV)", 200): 0.5}
    assert _claims(_rows("paper-2d", 2, "value", low, opt=0.8))[4].held is False


def test_compare_with_holds_any_experiment_to_the_paper_and_renders():
    rows = _rows("mine", 2, "kl", _table1())
    assert _claims(rows) == {}
    claims = evaluate_claims(pd.DataFrame(rows), {"mine": "paper-2d"})
    assert {c.number for c in claims} == {1, 2, 3}
    md = render_claims(claims, "md", 0.001, "paired")
    assert "**held**" in md and "(mine)" in md
    tex = render_claims(claims, "latex", 0.001, "paired")
    assert "\\begin{itemize}" in tex


def test_reg_sweep_claim():
    curve = {0.001: 0.2, 1.0: 0.15, 1000.0: 0.3}
    means = {(f"Comp(M=2, reg={r:g})", 100): v for r, v in curve.items()}
    assert _claims(_rows("fig3a", 2, "kl", means))[6].held
    flat = {k: 0.2 for k in means}
    assert _claims(_rows("fig3a", 2, "kl", flat))[6].held is False


def test_calibration_rows_per_variant():
    rows, manifest = [], {"experiments": {}}
    for std, comp2 in ((0.5, 0.2), (1.0, 0.08)):
        name = f"cal-std{std:g}"
        rows += _rows(name, 2, "kl", _table1(comp2), seed=int(std * 10))
        spec = {"name": name, "variant": f"obs_std={std:g}", "compare_with": "paper-2d"}
        manifest["experiments"][f"{name}/main"] = {"spec": spec}
    out = calibration_rows(pd.DataFrame(rows), manifest, load_published(), 0.001, "paired")
    assert [r["setting"] for r in out] == ["obs_std=0.5", "obs_std=1"]
    assert out[0]["claim1"] is False and out[1]["claim1"] is True
    assert out[1]["mad"] == pytest.approx(out[1]["mad"]) and 0 < out[1]["mad"] < 0.2
    assert -1 <= out[0]["tau_200"] <= 1
