"""rliable's tables of the offline tables (``orl report --aggregate``, report/aggregate_tables.py):
the IQM and the probability of improvement over the column's best, on fixed numbers with the
expected values computed by hand (and by scipy), seeded per cell."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from orl_cli.report.aggregate_tables import AggregateTable, offline_aggregates
from orl_cli.report.render import render, tables_json
from orl_cli.report.tables import build_tables

# A's outlier: by mean B is best (5.5 < 16), by IQM A (4.5 < 5.5)
A = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]
B = [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
C = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
# P(a better than b) for KL (lower better), per a: #b above + 1/2 #b equal:
# 8, 7.5, 6.5, 5.5, 4.5, 3.5, 2.5, 0 -> 38 / 64
P_A_OVER_B_KL = 38 / 64


def frame(metric, data, n=10):
    rows = [
        {"experiment": "x", "run_id": "main", "obs_dim": 2, "n": n, "run": r, "method": m}
        | {"kl": np.nan, "value": np.nan, metric: v}
        for m, values in data.items()
        for r, v in enumerate(values)
    ]
    return pd.DataFrame(rows)


def aggregates(metric, data, reps=300):
    (t,) = build_tables(frame(metric, data))
    return t, offline_aggregates(t, reps=reps)


def test_iqm_cells_by_hand():
    _, (iqm, _) = aggregates("kl", {"A": A, "B": B})
    a, b = iqm.cells[("A", 10)], iqm.cells[("B", 10)]
    # 8 runs: 2 cut at each end, the mean of 3, 4, 5, 6
    assert a.mean == pytest.approx(4.5) and b.mean == pytest.approx(5.5)
    assert a.mean == pytest.approx(stats.trim_mean(A, 0.25))
    assert a.count == 8 and a.std is None
    assert a.ci[0] <= a.mean <= a.ci[1] and min(A) <= a.ci[0] and a.ci[1] <= max(A)
    assert iqm.label == "tab:orl-x-main-d2-kl-iqm" and iqm.kind == "iqm"
    assert "interquartile mean [95 % stratified bootstrap interval]" in iqm.title
    assert iqm.title.startswith("KL divergence") and iqm.title.endswith("(x, 2-D observations)")


def test_improvement_over_the_columns_best_by_hand():
    t, (_, poi) = aggregates("kl", {"A": A, "B": B})
    assert t.cells[("B", 10)].best  # by mean
    assert ("B", 10) not in poi.cells  # the reference has no cell of its own
    p = poi.cells[("A", 10)]
    assert p.mean == pytest.approx(P_A_OVER_B_KL)
    # scipy's U of x counts x > y and ties 1/2: lower KL is better, so negate
    u = stats.mannwhitneyu(-np.array(A), -np.array(B)).statistic
    assert p.mean == pytest.approx(u / 64)
    assert 0 <= p.ci[0] <= p.mean <= p.ci[1] <= 1
    assert poi.label == "tab:orl-x-main-d2-kl-poi"
    assert any("N = 10 B" in s for s in poi.notes)
    assert any("(lower KL)" in s for s in poi.notes)


def test_improvement_of_a_value_table_counts_higher_as_better():
    # the same numbers as values: A is best by mean now, and P(B better than A) = P(b > a),
    # the pairs counted above again (a < b); lower as better would give 1 - 38 / 64
    t, (_, poi) = aggregates("value", {"A": A, "B": B})
    assert t.cells[("A", 10)].best
    assert poi.cells[("B", 10)].mean == pytest.approx(P_A_OVER_B_KL)
    assert any("(higher value)" in s for s in poi.notes)
    assert poi.label == "tab:orl-x-main-d2-value-poi"


def test_each_column_has_its_best():
    df = pd.concat([frame("kl", {"A": A, "B": B}, n=10), frame("kl", {"A": B, "B": A}, n=20)])
    (t,) = build_tables(df)
    _, poi = offline_aggregates(t, reps=100)
    assert set(poi.cells) == {("A", 10), ("B", 20)}
    assert poi.cells[("B", 20)].mean == pytest.approx(P_A_OVER_B_KL)
    assert any("N = 10 B; N = 20 A" in s for s in poi.notes)


def test_seeded_per_cell_and_deterministic():
    _, first = aggregates("kl", {"A": A, "B": B})
    _, again = aggregates("kl", {"A": A, "B": B})
    for fmt in ("md", "latex", "terminal"):
        assert render(first, fmt) == render(again, fmt)
    # another method in the table changes none of A's and B's IQM intervals
    _, (iqm3, _) = aggregates("kl", {"A": A, "B": B, "C": C})
    assert iqm3.cells[("A", 10)].ci == first[0].cells[("A", 10)].ci
    assert iqm3.cells[("B", 10)].ci == first[0].cells[("B", 10)].ci
    # and the cells of one table are drawn apart: A's interval is not B's shifted
    assert first[0].cells[("A", 10)].ci != first[0].cells[("B", 10)].ci


def test_rendered_like_the_other_tables():
    t, aggs = aggregates("kl", {"A": A, "B": B})
    assert all(isinstance(a, AggregateTable) for a in aggs)
    md = render(aggs, "md")
    assert "| Method | N = 10 |" in md and "| A | 4.500 [" in md and "| B | – |" in md
    tex = render(aggs, "latex")
    assert "$N = 10$" in tex and r"\label{tab:orl-x-main-d2-kl-iqm}" in tex
    blob = tables_json([t, *aggs])
    assert [b["aggregate"] for b in blob] == [None, "iqm", "poi"]
    assert [b["correction"] for b in blob] == ["none", None, None]
    cell = next(c for c in blob[1]["cells"] if c["method"] == "A")
    assert cell["mean"] == pytest.approx(4.5) and len(cell["ci"]) == 2 and cell["std"] is None


def test_one_method_gets_no_improvement_table():
    _, aggs = aggregates("kl", {"A": A})
    assert [a.kind for a in aggs] == ["iqm"]
