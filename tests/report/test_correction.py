"""The Holm-Bonferroni correction of the bolding (``orl report --correction holm``): the
adjusted p-values by hand (and against statsmodels where it is installed), and a column
whose bolding the correction changes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from orl_cli.errors import OrlError
from orl_cli.report.significance import holm_adjust, mark_column
from orl_cli.report.tables import build_tables


def test_holm_by_hand():
    # sorted d .005, a .01, c .03, b .04 (m = 4): 4 x .005, 3 x .01, 2 x .03, then b's
    # 1 x .04 = .04 is raised to .06 (monotone: never below an earlier adjusted value)
    p = {"a": 0.01, "b": 0.04, "c": 0.03, "d": 0.005}
    assert holm_adjust(p) == pytest.approx({"d": 0.02, "a": 0.03, "c": 0.06, "b": 0.06})
    # capped at 1: 2 x .5 = 1, 2 x .6 would be 1.2, then 1 x .9 is raised to 1
    assert holm_adjust({"x": 0.5, "y": 0.6, "z": 0.9}) == pytest.approx(
        {"x": 1.0, "y": 1.0, "z": 1.0}
    )
    # ties get one value whatever their order: 3 x .01, then 2 x .01 raised to .03
    assert holm_adjust({"u": 0.01, "v": 0.01, "w": 0.2}) == pytest.approx(
        {"u": 0.03, "v": 0.03, "w": 0.2}
    )
    assert holm_adjust({"only": 0.004}) == {"only": 0.004}  # one comparison: unchanged
    assert holm_adjust({}) == {}


def test_holm_matches_statsmodels():
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    rng = np.random.default_rng(3)
    for m in (1, 2, 5, 12):
        p = rng.uniform(0, 0.1, m) ** 2
        keys = [f"k{i}" for i in range(m)]
        want = multitest.multipletests(p, method="holm")[1]
        got = holm_adjust(dict(zip(keys, p, strict=True)))
        assert [got[k] for k in keys] == pytest.approx(list(want), rel=1e-12)


RUNS = 10
NOISE = np.array([1.0, -1.0] * (RUNS // 2)) * 0.01  # the paired differences' spread


def shifted(base, p):
    """base + a shift whose paired t-test against base gives two-sided p exactly."""
    sd = NOISE.std(ddof=1)
    return base + NOISE + stats.t.isf(p / 2, RUNS - 1) * sd / np.sqrt(RUNS)


def column_frame():
    """One KL column: A best; D, B, C worse with paired p 0.001, 0.03, 0.04."""
    a = np.random.default_rng(0).normal(0.3, 0.05, RUNS)
    data = {"A": a, "B": shifted(a, 0.03), "C": shifted(a, 0.04), "D": shifted(a, 0.001)}
    rows = [
        {"experiment": "x", "run_id": "main", "obs_dim": 2, "n": 100, "run": r, "method": m}
        | {"kl": float(v[r]), "value": np.nan}
        for m, v in data.items()
        for r in range(RUNS)
    ]
    return pd.DataFrame(rows), data


def test_holm_changes_the_bolding_of_a_column():
    df, data = column_frame()
    samples = {m: pd.Series(v) for m, v in data.items()}
    plain = mark_column(samples, higher_is_better=False, alpha=0.05)
    holm = mark_column(samples, higher_is_better=False, alpha=0.05, correction="holm")
    assert plain.p_values == pytest.approx({"B": 0.03, "C": 0.04, "D": 0.001}, rel=1e-6)
    assert plain.adjusted == plain.p_values and plain.bold == {"A"}  # every p below 0.05
    # Holm: D 3 x .001 = .003 < .05 (still worse); B 2 x .03 = .06, C max(.06, .04) = .06
    assert holm.p_values == plain.p_values  # the test's own p-values are kept
    assert holm.adjusted == pytest.approx({"D": 0.003, "B": 0.06, "C": 0.06}, rel=1e-6)
    assert holm.bold == {"A", "B", "C"}
    # the same through the table, its cells and its note
    (t,) = build_tables(df, alpha=0.05)
    (h,) = build_tables(df, alpha=0.05, correction="holm")
    assert {m for m in t.methods if t.cells[(m, 100)].bold} == {"A"}
    assert {m for m in h.methods if h.cells[(m, 100)].bold} == {"A", "B", "C"}
    assert h.cells[("B", 100)].p_value == pytest.approx(0.03, rel=1e-6)
    assert h.cells[("B", 100)].p_adjusted == pytest.approx(0.06, rel=1e-6)
    assert t.cells[("B", 100)].p_adjusted == t.cells[("B", 100)].p_value
    assert h.cells[("A", 100)].p_adjusted is None  # the best is not tested against itself
    assert (t.correction, h.correction) == ("none", "holm")
    assert any("no correction for multiple comparisons" in s for s in t.notes)
    assert any("Holm-Bonferroni adjusted" in s for s in h.notes)
    assert not any("no correction" in s for s in h.notes)


def test_holm_counts_only_the_tested_methods():
    # E has one run: untested, so it is no comparison of the family (m stays 3)
    df, _ = column_frame()
    extra = df[df.method == "A"].iloc[:1].assign(method="E", kl=0.9)
    (h,) = build_tables(pd.concat([df, extra]), alpha=0.05, correction="holm")
    assert h.cells[("D", 100)].p_adjusted == pytest.approx(0.003, rel=1e-6)
    assert not h.cells[("E", 100)].tested and not h.cells[("E", 100)].bold


def test_unknown_correction_is_an_error():
    df, _ = column_frame()
    with pytest.raises(OrlError, match="unknown correction 'bonferroni': use one of none, holm"):
        build_tables(df, correction="bonferroni")
    with pytest.raises(OrlError, match="unknown correction"):
        mark_column({"A": pd.Series([1.0, 2.0])}, False, correction="bh")
