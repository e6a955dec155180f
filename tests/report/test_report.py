"""Report tables: bolding by t-tests, paper comparison, Markdown/LaTeX/terminal output, CLI."""

from __future__ import annotations

import errno
import os
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
from helpers import store_of_spec
from scipy import stats
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.errors import OrlError
from orl_cli.report.ordering import natural_key
from orl_cli.report.published import DEFAULT_PAPER_CSV, load_published
from orl_cli.report.render import latex_escape, render
from orl_cli.report.significance import bootstrap_ci, mark_column, p_value
from orl_cli.report.tables import TABLE1_ORDER, build_tables, report

runner = CliRunner()


def frame(experiment, metric, data, obs_dim=2, optimal=None):
    """Store-like rows from {(method, n): values over runs 0..k-1}."""
    rows = []
    for (method, n), values in data.items():
        for run, v in enumerate(values):
            rows.append(
                {
                    "experiment": experiment,
                    "run_id": "main",
                    "obs_dim": obs_dim,
                    "n": n,
                    "run": run,
                    "method": method,
                    "kl": v if metric == "kl" else np.nan,
                    "value": v if metric == "value" else np.nan,
                    "optimal_value": optimal if metric == "value" else np.nan,
                    "params": "{}",
                    "converged": None,
                }
            )
    return pd.DataFrame(rows)


def series(values):
    return pd.Series(values, index=range(len(values)), dtype=float)


RNG = np.random.default_rng(7)
BASE = RNG.normal(0.3, 0.02, 10)


# --- p-values -----------------------------------------------------------------------------
def test_paired_p_value_equals_scipy_ttest_rel():
    a, b = BASE + RNG.normal(0, 0.01, 10), BASE + 0.01 + RNG.normal(0, 0.01, 10)
    assert p_value(series(a), series(b), "paired") == pytest.approx(
        stats.ttest_rel(a, b).pvalue, rel=1e-12
    )


def test_welch_p_value_equals_scipy_ttest_ind():
    a, b = RNG.normal(0, 1, 8), RNG.normal(0.5, 2, 12)
    want = stats.ttest_ind(a, b, equal_var=False).pvalue
    assert p_value(series(a), series(b), "welch") == pytest.approx(want, rel=1e-12)


def test_paired_test_matches_runs_by_index_not_position():
    a = pd.Series([1.0, 2.0, 3.5, 4.0, 9.9], index=[0, 1, 2, 3, 7])
    b = pd.Series([2.4, 0.9, 3.1, 1.2], index=[3, 0, 2, 1])  # shuffled, run 7 missing
    want = stats.ttest_rel([1.0, 2.0, 3.5, 4.0], [0.9, 1.2, 3.1, 2.4]).pvalue
    assert p_value(a, b, "paired") == pytest.approx(want, rel=1e-12)


def test_identical_samples_are_not_different_and_too_few_runs_untestable():
    x = series([0.1, 0.2, 0.3])
    assert p_value(x, x.copy(), "paired") == 1.0
    assert p_value(x, x.copy(), "welch") == 1.0
    assert p_value(series([0.5, 0.5]), series([0.5, 0.5]), "welch") == 1.0
    assert p_value(series([0.1]), series([0.2]), "paired") is None
    assert p_value(series([0.1]), series([0.2, 0.3]), "welch") is None
    with pytest.raises(OrlError, match="unknown test"):
        p_value(x, x, "student")


# --- bolding --------------------------------------------------------------------------------
def test_clear_winner_is_the_only_bold_and_p_values_are_scipys():
    good = BASE - 0.2 + RNG.normal(0, 0.001, 10)
    bad = BASE
    worse = BASE + 0.3
    samples = {"A": series(bad), "B": series(good), "C": series(worse)}
    marks = mark_column(samples, higher_is_better=False, test="paired", alpha=0.001)
    assert marks.best == "B" and marks.bold == {"B"}
    assert marks.p_values["A"] == pytest.approx(stats.ttest_rel(bad, good).pvalue, rel=1e-12)
    assert marks.p_values["C"] == pytest.approx(stats.ttest_rel(worse, good).pvalue, rel=1e-12)
    assert all(p < 0.001 for p in marks.p_values.values())
    welch = mark_column(samples, higher_is_better=False, test="welch")
    want = stats.ttest_ind(bad, good, equal_var=False).pvalue
    assert welch.p_values["A"] == pytest.approx(want, rel=1e-12)


def test_tie_and_identical_methods_are_all_bold():
    rng = np.random.default_rng(7)  # its own draws: the outcome must not depend on test order
    a = BASE + rng.normal(0, 0.01, 10)
    noise = rng.normal(0, 0.01, 10)
    b = a + 0.003 + (noise - noise.mean())  # worse by 0.003 on the mean: not significant
    samples = {"A": series(a), "B": series(b), "A copy": series(a), "far": series(a + 1)}
    marks = mark_column(samples, higher_is_better=False)
    assert marks.bold == {"A", "B", "A copy"}
    assert marks.best == "A" and marks.p_values["A copy"] == 1.0  # a tie goes to the first


def test_higher_is_better_for_value_and_ties_on_the_mean_go_to_the_earlier_row():
    samples = {"low": series([0.1, 0.2, 0.1]), "high": series([0.9, 0.95, 0.92])}
    assert mark_column(samples, higher_is_better=True).best == "high"
    assert mark_column(samples, higher_is_better=False).best == "low"
    same = {"first": series([0.5, 0.5]), "second": series([0.5, 0.5])}
    assert mark_column(same, higher_is_better=False).best == "first"


def test_column_with_one_run_bolds_only_the_best_and_says_so():
    df = frame(
        "paper-2d",
        "kl",
        {("Comp(1)", 50): [0.3], ("Sim(CV)", 50): [0.31], ("Single task", 50): [1.6]},
    )
    (t,) = build_tables(df)
    bold = {m for m in t.methods if t.cells[(m, 50)].bold}
    assert bold == {"Comp(1)"}
    assert any("one run, no test possible: only the best is bold" in s for s in t.notes)
    assert np.isnan(t.cells[("Comp(1)", 50)].std)
    assert "0.300 ± n/a" in render([t], "md")


def test_alpha_and_test_are_validated():
    df = frame("x", "kl", {("A", 10): [0.1, 0.2]})
    for alpha in (0, 1, 1.5, -0.1):
        with pytest.raises(OrlError, match="strictly between 0 and 1"):
            build_tables(df, alpha=alpha)
    with pytest.raises(OrlError, match="unknown test 'z'"):
        build_tables(df, test="z")
    with pytest.raises(OrlError, match="unknown format"):
        render(build_tables(df), "html")


# --- tables ---------------------------------------------------------------------------------
def paper2d_frame(runs=6, seed=1):
    rng = np.random.default_rng(seed)
    pub = load_published()
    kl, value = {}, {}
    for r in pub.itertuples():
        if r.table in (1, 2):
            vals = r.mean + rng.normal(0, max(r.std, 1e-3), runs)
            (kl if r.metric == "kl" else value)[(r.method, r.N)] = vals
    for n in (50, 100, 150, 200):  # the value rows the paper leaves out of Table 2
        for m in ("Comp(2)", "Comp(3)", "Sim(fixed)"):
            value[(m, n)] = 0.7 + rng.normal(0, 0.01, runs)
    a = frame("paper-2d", "kl", kl)
    b = frame("paper-2d", "value", value, optimal=0.798)
    keys = ["obs_dim", "n", "run", "method"]
    return (
        a.drop(columns=["value", "optimal_value"])
        .merge(b[keys + ["value", "optimal_value"]], on=keys, how="outer")
        .assign(experiment="paper-2d", run_id="main")
    )


def test_paper_tables_rows_columns_and_sample_std():
    df = paper2d_frame()
    t1, t2 = build_tables(df, paper=load_published())
    assert (t1.paper_table, t1.metric, t2.paper_table, t2.metric) == (1, "kl", 2, "value")
    assert t1.methods == list(TABLE1_ORDER)
    assert t2.methods == ["Comp(CV)", "Sim(CV)", "Comp(1)", "Single task"]
    assert t1.ns == [50, 100, 150, 200]
    vals = df[(df.method == "Comp(2)") & (df.n == 100)].sort_values("run")["kl"]
    c = t1.cells[("Comp(2)", 100)]
    assert c.mean == pytest.approx(vals.mean()) and c.std == pytest.approx(vals.std(ddof=1))
    assert c.paper_mean == 0.177 and c.count == 6
    assert t2.optimal == {50: 0.798, 100: 0.798, 150: 0.798, 200: 0.798}
    assert any("not shown: Comp(2), Comp(3), Sim(fixed)" in s for s in t2.notes)
    assert any("ddof = 1" in s for s in t1.notes)
    assert any("paired t-test" in s and "ttest_rel" in s for s in t1.notes)
    (t2all,) = [t for t in build_tables(df, all_methods=True) if t.metric == "value"]
    assert t2all.methods[:4] == t2.methods and set(t2all.methods[4:]) == {
        "Comp(2)",
        "Comp(3)",
        "Sim(fixed)",
    }
    md = render([t2], "md")
    assert "| Optimal policy | 0.798 (paper 0.799) |" in md


def test_paper_std_is_shown_only_when_asked():
    df = paper2d_frame()
    pub = load_published()
    std = pub[(pub.table == 1) & (pub.method == "Comp(2)") & (pub.N == 100)]["std"].iloc[0]
    plain = build_tables(df, paper=pub)[0]
    shown = build_tables(df, paper=pub, paper_std=True)[0]
    assert "(paper 0.177)" in render([plain], "md") and "(paper 0.177 ±" not in render(
        [plain], "md"
    )
    for fmt, text in (
        ("md", f"(paper 0.177 ± {std:.3f})"),
        ("terminal", f"(paper 0.177 ± {std:.3f})"),
        ("latex", f"(paper $0.177 \\pm {std:.3f}$)"),
    ):
        assert text in render([shown], fmt), fmt


def test_welch_is_stated_and_bootstrap_adds_intervals():
    df = paper2d_frame()
    t1 = build_tables(df, test="welch", bootstrap=True)[0]
    assert any("Welch t-test" in s for s in t1.notes)
    c = t1.cells[("Sim(CV)", 150)]
    assert c.ci[0] <= c.mean <= c.ci[1]
    assert "[" in render([t1], "md") and "percentile bootstrap 95%" in render([t1], "md")


def test_bootstrap_is_seeded_per_cell():
    x = RNG.normal(0, 1, 20)
    assert bootstrap_ci(x, "k") == bootstrap_ci(x, "k")
    assert bootstrap_ci(x, "k") != bootstrap_ci(x, "other")
    assert bootstrap_ci([1.0], "k") is None
    assert bootstrap_ci([2.0, 2.0, 2.0], "k") == (2.0, 2.0)


def test_paper_summary_exact_match_and_order_difference():
    pub = load_published()
    t3 = pub[pub.table == 3]
    exact = {(r.method, r.N): [r.mean - 0.001, r.mean + 0.001] for r in t3.itertuples()}
    (t,) = build_tables(frame("paper-10d", "kl", exact, obs_dim=10), paper=pub)
    assert t.paper_table == 3
    assert "mean absolute difference of means 0.000 over the 16 cells" in t.summary[0]
    assert "agrees in N = 50, N = 100, N = 150, N = 200" in t.summary[1]
    swapped = dict(exact)
    swapped[("Single task", 100)] = [0.01, 0.02]  # now the best at N = 100
    (t,) = build_tables(frame("paper-10d", "kl", swapped, obs_dim=10), paper=pub)
    assert "differs in N = 100 (ours: Single task < Comp(CV)" in t.summary[1]
    assert "Kendall tau-b" in t.summary[1]
    # a 10-D table is not compared with the 2-D tables (and vice versa)
    (t,) = build_tables(frame("paper-2d", "kl", exact, obs_dim=10), paper=pub)
    assert t.paper_table is None and t.summary == []


def test_unknown_methods_follow_the_papers_in_natural_order():
    data = {
        (m, 100): [0.1, 0.2]
        for m in ("Comp(M=2, reg=10)", "Comp(M=2, reg=3)", "Zeta", "Single task", "Comp(1)")
    }
    (t,) = build_tables(frame("custom", "kl", data))
    assert t.methods == ["Comp(1)", "Single task", "Comp(M=2, reg=3)", "Comp(M=2, reg=10)", "Zeta"]
    assert sorted(["a10", "a9", "a0.5"], key=natural_key) == ["a0.5", "a9", "a10"]


def test_metric_without_values_gets_no_table_and_empty_store_is_an_error():
    df = frame("fig3b", "kl", {("Sim(sigma=1)", 100): [0.2, 0.3]})
    assert [t.metric for t in build_tables(df)] == ["kl"]
    with pytest.raises(OrlError, match="no rows"):
        build_tables(df.iloc[0:0])


def test_uneven_runs_are_reported():
    df = frame("x", "kl", {("A", 10): [0.1, 0.2, 0.3], ("B", 10): [0.2, 0.4]})
    (t,) = build_tables(df)
    assert any("Runs per cell: 2-3" in s and "B at N = 10 (2)" in s for s in t.notes)


# --- published CSV ------------------------------------------------------------------------
def test_published_csv_loads_and_matches_the_shared_copy():
    pub = load_published()
    assert len(pub) == 76 and sorted(pub.table.unique()) == [1, 2, 3, 4]
    row = pub[(pub.table == 1) & (pub.method == "Comp(CV)") & (pub.N == 200)].iloc[0]
    assert (row["mean"], row["std"]) == (0.094, 0.035)
    assert DEFAULT_PAPER_CSV.is_file()


@pytest.mark.parametrize(
    "text, match",
    [
        ("table,obs_dim,metric,method,N,mean\n1,2,kl,A,50,0.1\n", "missing column"),
        ("table,obs_dim,metric,method,N,mean,std\n1,2,kl,A,50,abc,0.1\n", "line 2: mean"),
        ("table,obs_dim,metric,method,N,mean,std\n1,2,kl,A,5.5,0.1,0.1\n", "line 2: N"),
        ("table,obs_dim,metric,method,N,mean,std\n1,2,kx,A,50,0.1,0.1\n", "unknown metric"),
        ("table,obs_dim,metric,method,N,mean,std\n1,2,kl,A,50,1,1\n1,2,kl,A,50,1,1\n", "twice"),
        ("", "not a readable CSV"),
    ],
)
def test_malformed_published_csv_is_a_one_line_error(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(OrlError, match=match) as exc:
        load_published(p)
    assert "\n" not in str(exc.value)


def test_missing_published_csv(tmp_path):
    with pytest.raises(OrlError, match="not found"):
        load_published(tmp_path / "none.csv")


# --- output formats -----------------------------------------------------------------------
def _md_cells(line: str) -> list[str]:
    assert line.startswith("|") and line.endswith("|")
    return re.split(r"(?<!\\)\|", line[1:-1])


def test_markdown_parses_as_tables():
    tables = build_tables(paper2d_frame(), paper=load_published(), bootstrap=True)
    md = render(tables, "md")
    blocks = [b for b in md.split("\n\n") if b.startswith("|")]
    assert len(blocks) == 2
    for block in blocks:
        lines = block.splitlines()
        widths = {len(_md_cells(line)) for line in lines}
        assert widths == {5}
        assert all(re.fullmatch(r":?-{3,}:?", c) for c in _md_cells(lines[1]))
    assert "**" in md and md.count("**") % 2 == 0
    assert "### Table 1:" in md and "### Table 2:" in md


def _strip_escaped(tex: str) -> str:
    return re.sub(r"\\[{}&%$#_]", "", tex)


def test_latex_structure():
    tables = build_tables(paper2d_frame(), paper=load_published(), bootstrap=True)
    tex = render(tables, "latex")
    for word in ("tabular", "table"):
        assert tex.count(rf"\begin{{{word}}}") == tex.count(rf"\end{{{word}}}") == 2
    assert tex.count(r"\toprule") == tex.count(r"\bottomrule") == 2
    assert tex.count(r"\midrule") == 3  # header rule twice, the optimal-value rule once
    plain = _strip_escaped(tex)
    depth = 0
    for ch in plain:
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0
    assert depth == 0
    assert plain.count("$") % 2 == 0
    body = tex.split(r"\midrule")[1].split(r"\bottomrule")[0]
    for row in filter(None, (r.strip() for r in body.splitlines())):
        if row != r"\midrule":
            assert row.endswith(r"\\") and _strip_escaped(row).count("&") == 4
    assert r"\mathbf{" in tex


def test_latex_escapes_special_characters():
    assert latex_escape("a_b & 50% #1 {x} ~^$\\") == (
        r"a\_b \& 50\% \#1 \{x\} \textasciitilde{}\textasciicircum{}\$\textbackslash{}"
    )
    assert latex_escape("--all-methods, ±") == r"-{}-all-methods, $\pm$"
    df = frame("my_exp", "kl", {("Comp(M=2, reg=0.1)", 10): [0.1, 0.2]})
    tex = render(build_tables(df), "latex")
    assert r"my\_exp" in tex and "my_exp" not in tex.replace("tab:orl-my_exp", "")


@pytest.mark.skipif(not shutil.which("pdflatex"), reason="no TeX engine installed")
def test_latex_compiles(tmp_path):
    tex = render(build_tables(paper2d_frame(), paper=load_published()), "latex")
    doc = "\\documentclass{article}\\usepackage{booktabs}\\begin{document}\n"
    (tmp_path / "t.tex").write_text(doc + tex + "\\end{document}\n")
    res = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "t.tex"], cwd=tmp_path, capture_output=True
    )
    assert res.returncode == 0, res.stdout[-2000:]


def test_terminal_text_marks_bold_cells():
    df = frame("x", "kl", {("A", 10): [0.1, 0.11, 0.12], ("B", 10): [0.5, 0.51, 0.53]})
    text = render(build_tables(df), "terminal")
    assert re.search(r"A +0\.110 ± 0\.010\*$", text, re.M)
    assert re.search(r"B +0\.513 ± 0\.015$", text, re.M)
    assert "Bold (and *)" in text


def test_terminal_marks_the_bold_note_when_the_optimal_value_note_comes_first():
    df = frame("x", "value", {("A", 10): [0.9, 0.91, 0.92], ("B", 10): [0.5, 0.51, 0.53]})
    df.loc[df.run == 0, "optimal_value"] = 0.95  # differs within N = 10: a note goes first
    df.loc[df.run != 0, "optimal_value"] = 0.96
    (table,) = build_tables(df)
    assert table.notes[0].startswith("The optimal value differs")
    text = render([table], "terminal")
    assert "Bold (and *): the best method" in text and "\nBold:" not in text
    assert re.search(r"A +0\.910 ± 0\.010\*$", text, re.M)


def test_render_is_deterministic_whatever_the_row_order():
    df = paper2d_frame()
    a = render(build_tables(df, bootstrap=True, paper=load_published()), "md")
    shuffled = df.sample(frac=1.0, random_state=3)
    b = render(build_tables(shuffled, bootstrap=True, paper=load_published()), "md")
    assert a == b
    for fmt in ("terminal", "latex"):
        assert render(build_tables(df), fmt) == render(build_tables(shuffled), fmt)


# --- a tiny real store --------------------------------------------------------------------
SPEC = """
name = "tiny"
obs_dims = [2]
ns = [20, 40]
runs = 2
methods = ["Comp(1)", "Single task", "Sim(fixed)"]
metrics = ["kl", "value"]
base_seed = 5
"""


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    return store_of_spec(tmp_path_factory.mktemp("store"), SPEC)


def test_report_of_a_real_store_is_deterministic(tiny_store):
    tables = report(tiny_store)
    assert [(t.experiment, t.metric) for t in tables] == [("tiny", "kl"), ("tiny", "value")]
    assert tables[0].methods == ["Comp(1)", "Sim(fixed)", "Single task"]
    assert tables[0].ns == [20, 40] and tables[1].optimal
    for fmt in ("terminal", "md", "latex"):
        assert render(report(tiny_store, bootstrap=True), fmt) == render(
            report(tiny_store, bootstrap=True), fmt
        )


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_cli_report_to_stdout_and_file(tiny_store, tmp_path):
    res = invoke("report", tiny_store, "--format", "md")
    assert res.exit_code == 0, res.stderr
    assert res.stdout.startswith("### KL divergence") and "| Comp(1) |" in res.stdout
    assert invoke("report", tiny_store).exit_code == 0
    out = tmp_path / "t.tex"
    res = invoke("report", tiny_store, "--format", "latex", "--out", out, "--bootstrap")
    assert res.exit_code == 0, res.stderr
    assert r"\begin{tabular}" in out.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.tex"]  # no temp file left
    res2 = invoke("report", tiny_store, "--format", "latex", "--out", out, "--bootstrap")
    assert res2.exit_code == 0 and out.read_text() == with_fitted(
        tiny_store, report(tiny_store, bootstrap=True), "latex"
    )


def with_fitted(store, tables, fmt: str) -> str:
    """The report as the CLI writes it for a store on the paper's world: the tables, then the
    settings fitted to the paper (report/fitted.py)."""
    import json

    from orl_cli.report.fitted import render_fitted

    manifest = json.loads((store / "manifest.json").read_text())
    section = render_fitted(manifest, fmt)
    assert section, "the tiny store is on the paper's world: its report states the settings"
    return render(tables, fmt) + "\n" + section


def test_cli_report_several_outs_each_in_the_format_of_its_suffix(tiny_store, tmp_path):
    md, tex, txt = tmp_path / "r.md", tmp_path / "r.tex", tmp_path / "r.txt"
    res = invoke("report", tiny_store, "--out", md, "--out", tex, "--out", txt)
    assert res.exit_code == 0, res.stderr
    tables = report(tiny_store)
    assert md.read_text() == with_fitted(tiny_store, tables, "md")
    assert tex.read_text() == with_fitted(tiny_store, tables, "latex")
    assert txt.read_text() == with_fitted(tiny_store, tables, "terminal")
    assert res.stderr.count("wrote ") == 3 and res.stdout == ""
    res = invoke("report", tiny_store, "--format", "md", "--out", tex)  # --format wins
    assert res.exit_code == 0 and tex.read_text() == with_fitted(tiny_store, tables, "md")


def holm_by_definition(ps: list[float]) -> list[float]:
    """p~_(i) = max over j <= i of min(1, (m - j + 1) p_(j)), written out."""
    order = sorted(range(len(ps)), key=ps.__getitem__)
    m, out = len(ps), [0.0] * len(ps)
    for i, k in enumerate(order):
        out[k] = max(min(1.0, (m - j) * ps[order[j]]) for j in range(i + 1))
    return out


def test_cli_report_holm_correction_in_json(tiny_store):
    import json

    res = invoke("report", tiny_store, "--json", "--alpha", "0.5", "--correction", "holm")
    assert res.exit_code == 0, res.stderr
    tables = json.loads(res.stdout)["tables"]
    checked = 0
    for t in tables:
        assert t["correction"] == "holm"
        assert any("Holm-Bonferroni adjusted" in s for s in t["notes"])
        for n in t["ns"]:
            tested = [c for c in t["cells"] if c["n"] == n and c["p_value"] is not None]
            want = holm_by_definition([c["p_value"] for c in tested])
            for c, w in zip(tested, want, strict=True):
                assert c["p_adjusted"] == pytest.approx(w, rel=1e-12)
                assert c["bold"] == (w >= 0.5)
                checked += 1
    assert checked >= 8
    plain = json.loads(invoke("report", tiny_store, "--json", "--alpha", "0.5").stdout)
    for t in plain["tables"]:
        assert t["correction"] == "none"
        assert all(c["p_adjusted"] == c["p_value"] for c in t["cells"])


def test_cli_report_aggregate_adds_rliable_tables_after_each(tiny_store):
    res = invoke("report", tiny_store, "--format", "md", "--aggregate", "--no-paper")
    assert res.exit_code == 0, res.stderr
    tables = report(tiny_store, aggregate=True, paper=False)
    assert res.stdout == render(tables, "md")
    assert [(t.metric, getattr(t, "kind", None)) for t in tables] == [
        ("kl", None),
        ("kl", "iqm"),
        ("kl", "poi"),
        ("value", None),
        ("value", "iqm"),
        ("value", "poi"),
    ]
    again = invoke("report", tiny_store, "--format", "md", "--aggregate", "--no-paper")
    assert again.stdout == res.stdout  # seeded: the same store, the same intervals
    # without the flag: the tables as before, and nothing else
    plain = report(tiny_store, paper=False)
    assert [render([t], "md") for t in tables if not hasattr(t, "kind")] == [
        render([t], "md") for t in plain
    ]
    text = invoke("report", tiny_store, "--format", "md", "--no-paper").stdout
    assert text == render(plain, "md") and "interquartile" not in text
    assert "interquartile mean" in res.stdout and "probability of improvement" in res.stdout


def test_cli_report_help_has_an_example():
    res = invoke("report", "--help")
    assert res.exit_code == 0 and "Example: orl report" in res.stdout


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--format", "html"], "unknown format 'html'"),
        (["--test", "student"], "unknown test 'student'"),
        (["--alpha", "0"], "strictly between 0 and 1"),
        (["--alpha", "1.5"], "strictly between 0 and 1"),
        (["--correction", "bh"], "unknown correction 'bh': use one of none, holm"),
        (["--paper", "/nonexistent/paper.csv"], "not found"),
        (["--paper", "/nonexistent/paper.csv", "--no-paper"], "not both"),
    ],
)
def test_cli_report_bad_options(tiny_store, extra, match):
    res = invoke("report", tiny_store, *extra)
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and match in res.stderr


def test_cli_report_bad_stores_and_csv(tmp_path, tiny_store):
    cases = [tmp_path / "missing"]
    (tmp_path / "empty").mkdir()
    cases.append(tmp_path / "empty")
    for store in cases:
        res = invoke("report", store)
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("error: ")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    res = invoke("report", tiny_store, "--paper", bad)
    assert res.exit_code == 2 and "missing column" in res.stderr
    assert res.stderr.count("\n") == 1


def test_report_and_figure_files_get_the_umask_permissions(tiny_store, tmp_path, umask_027):
    out = tmp_path / "t.md"
    assert invoke("report", tiny_store, "--format", "md", "--out", out).exit_code == 0
    assert out.stat().st_mode & 0o777 == umask_027
    res = invoke("figures", tiny_store, "--out", tmp_path / "figs")
    assert res.exit_code == 0, res.stderr
    figures = list((tmp_path / "figs").iterdir())
    assert figures and all(f.stat().st_mode & 0o777 == umask_027 for f in figures)


def test_failed_report_write_is_one_line_and_leaves_no_temp_file(tiny_store, tmp_path, monkeypatch):
    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", disk_full)
    res = invoke("report", tiny_store, "--format", "md", "--out", tmp_path / "t.md")
    assert res.exit_code == 2 and res.stderr.count("\n") == 1
    assert "cannot write" in res.stderr and "No space left" in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_bold_row_far_from_the_best_is_said_to_be_unresolved():
    """Bold means 'not significantly different', not 'as good': where a bold row lies more
    than 5 % of the best's KL from it, the note names the column, the row, the gap and the
    smallest difference the paired t-test at alpha could have detected, t * sd / sqrt(n)."""
    best = [0.10, 0.11, 0.09, 0.10, 0.10]
    noisy = [0.30, 0.05, 0.20, 0.01, 0.19]  # mean 0.15: 50 % worse, not significant
    df = frame("x", "kl", {("Comp(1)", 50): best, ("Sim(CV)", 50): noisy})
    (t,) = build_tables(df, alpha=0.001)
    assert t.cells[("Sim(CV)", 50)].bold
    (note,) = [s for s in t.notes if s.startswith("Not resolved")]
    d = np.subtract(noisy, best)
    detect = stats.t.ppf(1 - 0.001 / 2, 4) * d.std(ddof=1) / np.sqrt(5)
    assert f"N = 50 (1 bold, Sim(CV) up to {0.05:.3f} from the best" in note
    assert f"the test detects only differences above {detect:.3f})" in note
    close = frame("x", "kl", {("Comp(1)", 50): best, ("Sim(CV)", 50): [b + 0.001 for b in best]})
    (t2,) = build_tables(close, alpha=0.001)
    assert not any(s.startswith("Not resolved") for s in t2.notes)  # within 5 %: nothing said


def test_the_unresolved_note_gives_the_farthest_rows_own_detectable_difference():
    from orl_cli.report.significance import unresolved_item

    flagged = [("B", 0.05, 0.109), ("A", 0.161, 1.258)]
    assert unresolved_item(flagged, 3) == (
        "2 bold, A up to 0.161 from the best; for A the test detects only differences above 1.258"
    )
    assert unresolved_item([("A", 0.2, None)], 1) == "1 bold, A up to 0.2 from the best"
