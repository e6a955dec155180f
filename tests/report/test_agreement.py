"""The statistics the report compares with the paper by, on fixed numbers with hand-computed
answers: the bolding level, Kendall's tau, the mean absolute difference."""

from __future__ import annotations

import inspect

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from orl_cli.report.agreement import kendall_tau, mean_abs_diff
from orl_cli.report.calibration import calibration_rows
from orl_cli.report.published import load_published
from orl_cli.report.significance import mark_column
from orl_cli.report.tables import build_tables

RUNS = 20


def test_kendall_tau_by_hand():
    # one discordant pair of six: (5 - 1) / 6
    assert kendall_tau([1, 2, 3, 4], [1, 2, 4, 3]) == pytest.approx(4 / 6)
    assert kendall_tau([1, 2, 3], [10, 20, 30]) == pytest.approx(1.0)
    assert kendall_tau([1, 2, 3], [30, 20, 10]) == pytest.approx(-1.0)
    assert np.isnan(kendall_tau([1], [2]))


def test_mean_abs_diff_is_the_mean_not_the_median():
    # |1 - 0|, 0, 0, |0 - 0.5|: mean 1.5 / 4 = 0.375 (the median would be 0.25)
    assert mean_abs_diff([(1, 0), (0, 0), (0, 0), (0, 0.5)]) == pytest.approx(0.375)
    assert mean_abs_diff([]) is None


def _paper_offset_rows(exp, offsets):
    """Table 1 at N = 100, 200 whose means are the paper's plus a given offset, exactly
    (runs at mean +- 0.01 alternately)."""
    pub = load_published()
    pub = pub[(pub["table"] == 1) & pub["N"].isin([100, 200])]
    rows = []
    for r in pub.itertuples():
        mu = r.mean + offsets.get((r.method, int(r.N)), 0.01)
        for run in range(RUNS):
            row = {"experiment": exp, "run_id": "main", "obs_dim": 2, "n": int(r.N)}
            row.update({"run": run, "method": r.method, "kl": mu + (0.01 if run % 2 else -0.01)})
            rows.append(row)
    return pd.DataFrame(rows)


# 13 cells 0.01 above the paper, Single task at N = 200 0.15 above: mean |diff| (13 * 0.01 +
# 0.15) / 14 = 0.02 (median 0.01); the order of every column is the paper's: tau = +1.
OFFSETS = {("Single task", 200): 0.15}


def test_report_summary_mean_abs_diff_and_tau_by_hand():
    df = _paper_offset_rows("paper-2d", OFFSETS)
    (t,) = [t for t in build_tables(df, paper=load_published()) if t.metric == "kl"]
    text = " ".join(t.summary + t.notes)
    assert "mean absolute difference of means 0.020 over the 14 cells" in text, text
    assert "largest 0.150: Single task at N = 200" in text
    assert "Kendall tau-b per column: N = 100 1.00, N = 200 1.00." in text


def test_calibration_mad_and_tau_by_hand():
    df = _paper_offset_rows("cal-std1", OFFSETS)
    spec = {"name": "cal-std1", "variant": "obs_std=1", "compare_with": "paper-2d"}
    manifest = {"experiments": {"cal-std1/main": {"spec": spec}}}
    (row,) = calibration_rows(df, manifest, load_published(), 0.001, "paired")
    assert row["mad"] == pytest.approx(0.02)
    assert row["tau_100"] == pytest.approx(1.0) and row["tau_200"] == pytest.approx(1.0)


def test_bolding_level_is_the_papers_0_1_percent():
    """B - A = 0.0112 + a fixed noise pattern (sd 0.0145, 20 runs): paired t = 3.45, p = 0.0027
    (scipy), between 0.001 and 0.01. At the paper's 0.1 % level the two are not different, so B
    is bold beside the best A by default, and not at alpha = 0.01."""
    noise = np.tile([0.01, -0.01, 0.02, -0.02, 0.0], 4)
    a = pd.Series(0.2 + 0.003 * np.sin(np.arange(RUNS)))
    b = a + 0.0112 + noise
    p = stats.ttest_rel(a, b).pvalue
    assert 0.001 < p < 0.01
    marks = mark_column({"A": a, "B": b}, higher_is_better=False)
    assert marks.best == "A" and marks.bold == {"A", "B"}
    assert marks.p_values["B"] == pytest.approx(p)
    assert mark_column({"A": a, "B": b}, False, alpha=0.01).bold == {"A"}
    rows = [
        {"experiment": "x", "run_id": "main", "obs_dim": 2, "n": 100, "run": r, "method": m}
        | {"kl": float(s[r])}
        for m, s in (("Comp(CV)", a), ("Sim(CV)", b))
        for r in range(RUNS)
    ]
    (t,) = build_tables(pd.DataFrame(rows))
    assert t.cells[("Sim(CV)", 100)].bold and t.cells[("Comp(CV)", 100)].bold
    from orl_cli.cli.sweeps import report_cmd

    alpha = inspect.signature(report_cmd).parameters["alpha"].default
    assert getattr(alpha, "default", alpha) == 0.001
