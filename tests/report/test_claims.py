"""The paper's claims tested on a store: each claim can hold and can fail."""

from __future__ import annotations

import numpy as np
import pandas as pd

from orl_cli.report.calibration import calibration_rows
from orl_cli.report.claims import evaluate_claims, render_claims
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
    assert c[1].held is False and "significantly worse than the best at some N" in c[1].evidence
    assert "not significantly worse" not in c[1].evidence
    worse = _table1()
    worse[("Sim(CV)", 100)] = 1.7  # above Single task
    worse[("Comp(CV)", 200)] = 0.2  # far from the best fixed method
    c = _claims(_rows("paper-2d", 2, "kl", worse))
    assert c[2].held is False and "Sim(CV) at N = 100" in c[2].evidence
    assert c[3].held is False


def test_value_and_degradation_claims():
    values = {("Comp(CV)", 200): 0.785, ("Sim(CV)", 200): 0.78, ("Comp(1)", 200): 0.6}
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
    assert 0 < out[1]["mad"] < 0.2 and -1 <= out[0]["tau_200"] <= 1


def _exact(exp, obs_dim, metric, means: dict, opt=None, spread=None):
    """Rows whose mean per cell is exactly the given one: runs at mu +- d alternately (d from
    ``spread`` per method, default 0.01), so hand-computed statistics are exact."""
    out = []
    for (method, n), mu in means.items():
        d = (spread or {}).get(method, 0.01)
        for r in range(RUNS):
            row = {"experiment": exp, "run_id": "main", "obs_dim": obs_dim, "n": n, "run": r}
            row.update({"method": method, "kl": np.nan, "value": np.nan, "optimal_value": opt})
            row[metric] = mu + (d if r % 2 else -d)
            out.append(row)
    return out


def test_claim1_as_written_not_best_but_not_significantly_worse():
    """Comp(CV) ahead of Comp(2) by less than the noise: the paper's "Comp(2) is the best" is
    not held; the weaker reading (not significantly worse) is what the evidence says."""
    t1 = _table1(comp2=0.10)
    t1.update({("Comp(CV)", 100): 0.198, ("Comp(CV)", 200): 0.098})
    c = _claims(_rows("paper-2d", 2, "kl", t1))
    assert c[1].held is False
    assert c[1].evidence.startswith("Comp(2) is not the best, but not significantly worse")
    assert "best Comp(CV)" in c[1].evidence and "not significant)" in c[1].evidence


def _pvalue(a, b):
    from scipy import stats

    return stats.ttest_rel(a, b).pvalue


def test_claim4_needs_similar_orl_values():
    """ "The two ORL methods have similar performance": Comp(CV) and Sim(CV) far apart, with a
    paired p (scipy) far below 0.001, make claim 4 not held even though both beat Comp(1)."""
    rng = np.random.default_rng(5)
    values = {("Comp(CV)", 200): 0.79, ("Sim(CV)", 200): 0.74, ("Comp(1)", 200): 0.6}
    rows = _rows("paper-2d", 2, "value", values, opt=0.8, seed=int(rng.integers(100)))
    df = pd.DataFrame(rows)
    a = df[df.method == "Comp(CV)"].sort_values("run")["value"].to_numpy()
    b = df[df.method == "Sim(CV)"].sort_values("run")["value"].to_numpy()
    assert _pvalue(a, b) < 1e-6
    c = _claims(rows)[4]
    assert c.held is False and "differ significantly at N = 200" in c.evidence
    assert "both significantly above Comp(1) at every N" in c.evidence


def test_claim4_needs_both_above_single_task_at_every_n():
    values = {("Comp(CV)", 50): 0.70, ("Sim(CV)", 50): 0.70, ("Comp(1)", 50): 0.6}
    values.update({("Single task", 50): 0.70})  # as good as the ORL methods
    values.update({("Comp(CV)", 200): 0.79, ("Sim(CV)", 200): 0.79, ("Comp(1)", 200): 0.6})
    values.update({("Single task", 200): 0.1})
    c = _claims(_exact("paper-2d", 2, "value", values, opt=0.8))[4]
    assert c.held is False and "Comp(CV) not significantly above Single task at N = 50" in (
        c.evidence
    )


def test_claim5_needs_the_direction():
    """Comp(CV) worsening significantly MORE than Sim(CV) from 2-D to 10-D: not held."""
    t1 = _table1()
    t3 = {k: v + (0.1 if k[0] == "Comp(CV)" else 0.02) for k, v in t1.items()}
    rows = _rows("paper-2d", 2, "kl", t1, seed=1) + _rows("paper-10d", 10, "kl", t3, seed=2)
    c = _claims(rows)[5]
    assert c.held is False and "Comp more" in c.evidence


def test_claim5_reports_each_n_with_its_paired_p():
    """Per N the evidence carries the paired p of the increases (scipy's ttest_rel)."""
    t1 = {("Sim(CV)", 100): 0.2, ("Comp(CV)", 100): 0.2, ("Sim(CV)", 150): 0.2}
    t1[("Comp(CV)", 150)] = 0.2
    t3 = {("Sim(CV)", 100): 0.3, ("Comp(CV)", 100): 0.22, ("Sim(CV)", 150): 0.205}
    t3[("Comp(CV)", 150)] = 0.2
    rows = _rows("paper-2d", 2, "kl", t1, seed=3) + _rows("paper-10d", 10, "kl", t3, seed=4)
    df = pd.DataFrame(rows)

    def inc(m, n):
        g = df[(df.method == m) & (df.n == n)]
        two = g[g.obs_dim == 2].sort_values("run")["kl"].to_numpy()
        return g[g.obs_dim == 10].sort_values("run")["kl"].to_numpy() - two

    p150 = _pvalue(inc("Sim(CV)", 150), inc("Comp(CV)", 150))
    assert p150 > 0.001
    c = _claims(rows)[5]
    assert c.held is False
    assert f"N = 150: +{inc('Sim(CV)', 150).mean():.3f} (Sim)" in c.evidence
    assert f"p = {p150:.2g}, Sim more, not significantly" in c.evidence
    assert "N = 100" in c.evidence and "Sim more, significantly" in c.evidence


def test_claim7_significantly_only_at_n100():
    """Table 4's "slightly outperforms ..., significantly only for N = 100", on exact means:
    Comp(CV) - Sim(CV) = 0.03 at N = 100 with paired differences of +-0.01 (t = 13, p << 0.001);
    at N = 150, 200 +0.005 with differences spread +-0.05 (p about 0.66)."""
    vals = {("Comp(CV)", 100): 0.70, ("Sim(CV)", 100): 0.67}
    vals.update({("Comp(CV)", 150): 0.725, ("Sim(CV)", 150): 0.72})
    vals.update({("Comp(CV)", 200): 0.745, ("Sim(CV)", 200): 0.74})
    spread = {"Comp(CV)": 0.01, "Sim(CV)": -0.01}
    rows = _exact(
        "paper-10d", 10, "value", {k: v for k, v in vals.items() if k[1] == 100}, 0.8, spread
    )
    wide = {"Comp(CV)": 0.03, "Sim(CV)": -0.02}
    rows += _exact(
        "paper-10d", 10, "value", {k: v for k, v in vals.items() if k[1] > 100}, 0.8, wide
    )
    c = _claims(rows)[7]
    assert c.held is True, c.evidence
    assert "N = 100: Comp(CV) 0.700 vs Sim(CV) 0.670" in c.evidence
    # significant at N = 150 as well: not "only for N = 100"
    tight = {"Comp(CV)": 0.001, "Sim(CV)": -0.001}
    rows2 = _exact("paper-10d", 10, "value", vals, 0.8, tight)
    c = _claims(rows2)[7]
    assert c.held is False and "N = 150: Comp(CV) 0.725 vs Sim(CV) 0.720" in c.evidence
    # Sim ahead at N = 100: not held
    back = {**vals, ("Sim(CV)", 100): 0.71}
    assert _claims(_exact("paper-10d", 10, "value", back, 0.8, spread))[7].held is False


def test_the_section_is_tested_once_for_every_format(monkeypatch):
    """``orl report --out md --out tex --show`` renders the claims three times from one test
    of them (issue 21), each as ``claims_text`` renders it."""
    from orl_cli.report import section

    rows = pd.DataFrame(_rows("paper-2d", 2, "kl", _table1()))
    manifest, published = {"experiments": {}}, load_published()
    expected = {
        f: section.claims_text(rows, manifest, published, f, 0.001, "paired")
        for f in ("md", "latex", "terminal")
    }
    calls = []
    monkeypatch.setattr(
        section, "evaluate_claims", lambda *a: calls.append(a) or evaluate_claims(*a)
    )
    rendered = section.claims_section(rows, manifest, published, 0.001, "paired")
    assert {f: rendered(f) for f in expected} == expected and len(calls) == 1
    assert "**held**" in expected["md"] and "\\begin{itemize}" in expected["latex"]
