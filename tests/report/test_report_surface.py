"""Report details users meet: sweeps in parameter order, too few runs said, piped output."""

from __future__ import annotations

from helpers import ok

from orl_cli.report.ordering import order_methods, sweep_order
from orl_cli.report.tables import _few_runs_note


def test_sweeps_keep_parameter_order():
    methods = ["Comp(M=2, reg=10)", "Comp(2)", "Comp(M=2, reg=0.0001)", "Comp(M=2, reg=1)"]
    assert order_methods(methods) == [
        "Comp(M=2, reg=0.0001)",
        "Comp(2)",
        "Comp(M=2, reg=1)",
        "Comp(M=2, reg=10)",
    ]
    sims = ["Sim(sigma=6)", "Sim(sigma=0.5)", "Sim(sigma=2)"]
    assert order_methods(sims) == ["Sim(sigma=0.5)", "Sim(sigma=2)", "Sim(sigma=6)"]
    paper = ["Sim(CV)", "Comp(1)", "Comp(2)", "Single task"]
    assert sweep_order(paper) is None  # not one estimator: the paper's order
    assert order_methods(paper) == ["Comp(1)", "Comp(2)", "Sim(CV)", "Single task"]
    assert sweep_order(["Comp(M=2, reg=1)", "Comp(M=3, reg=2)", "Comp(2)"]) is None


def test_few_runs_are_said():
    note = _few_runs_note([5], 0.001, "paired")
    assert "with 5 runs" in note and "|t| > 8.6" in note
    assert _few_runs_note([50], 0.001, "paired") is None
    assert _few_runs_note([5], 0.1, "paired") is None  # 2.1: the test can separate
    assert _few_runs_note([1], 0.001, "paired") is None  # one run: no test at all


def test_piped_report_is_not_wrapped(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "s"\nobs_dims = [2]\nns = [20, 40]\nruns = 3\n'
        'methods = ["Comp(1)", "Sim(fixed)", "Single task"]\nbase_seed = 5\n'
    )
    ok("run", spec, "--results", tmp_path / "st", "-q")
    text = ok("report", tmp_path / "st", "--no-paper").stdout
    rows = [line for line in text.splitlines() if line.strip().startswith("Sim(fixed)")]
    assert rows and all("±" in r and r.count("±") == 2 for r in rows)  # each row on one line
    assert "Warning: with 3 runs" in text
    # --show: the files are written and the same report printed (what make reproduce does)
    md = tmp_path / "r.md"
    shown = ok("report", tmp_path / "st", "--no-paper", "--out", md, "--show").stdout
    assert md.read_text().count("Sim(fixed)") >= 2
    assert [x for x in shown.splitlines() if "Sim(fixed)" in x] == rows
    quiet = ok("report", tmp_path / "st", "--no-paper", "--out", tmp_path / "q.md").stdout
    assert "Sim(fixed)" not in quiet
