"""Online experiment specs run by `orl run` into the result store; their report and figures."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from helpers import ok, run, stop_after

from orl_cli.errors import OrlError
from orl_cli.experiments.online import OnlineSpec, online_seed, report_steps
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import SweepInterrupted, run_sweep
from orl_cli.online.agent import AgentConfig, run_agent
from orl_cli.report.online import online_tables
from orl_cli.report.render import render
from orl_cli.store.results import ResultStore
from orl_cli.store.taskfiles import ONLINE_FILES, ONLINE_TIMING_COLUMNS

SPEC = """
kind = "online"
name = "tiny-online"
obs_dims = [2]
runs = 3
methods = ["Single task", "Comp(1)", "Sim(fixed)"]
strategies = ["optimistic", "posterior-sampling"]
steps = 300
refit_every = 50
checkpoint_every = 50
base_seed = 5
"""


@pytest.fixture
def spec_file(tmp_path):
    p = tmp_path / "tiny-online.toml"
    p.write_text(SPEC)
    return p


def _rows(store_dir) -> pd.DataFrame:
    df = ResultStore(store_dir).read(kind=ONLINE_FILES)
    return df.drop(columns=list(ONLINE_TIMING_COLUMNS))


def test_shipped_online_spec():
    spec = load_spec("online-2d")
    assert isinstance(spec, OnlineSpec) and spec.obs_dims == (2,) and spec.runs == 20
    assert spec.methods == ("Single task", "Comp(1)", "Sim(CV)", "Comp(CV)")
    assert spec.strategies == ("optimistic", "posterior-sampling")
    assert len(spec.tasks()) == 4 * 2 * 20


def test_sweep_stores_one_file_per_agent_with_its_checkpoints(spec_file, tmp_path):
    spec = load_spec(spec_file)
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert (rep.total, rep.computed) == (18, 18)
    names = sorted(p.name for p in (tmp_path / "s" / "tiny-online" / "main").glob("*.parquet"))
    assert names[0] == "d2-m0-s0-r0.parquet" and len(names) == 18
    df = _rows(tmp_path / "s")
    assert len(df) == 18 * 7  # checkpoints at 0, 50, ..., 300
    assert set(df["run_id"]) == {"main"} and set(df["strategy"]) == set(spec.strategies)
    assert not df.duplicated(["method", "strategy", "run", "step"]).any()
    # a task's rows are exactly the agent's checkpoints
    one = df[(df["method"] == "Comp(1)") & (df["strategy"] == "optimistic") & (df["run"] == 1)]
    agent = run_agent(spec.world(), spec.config(1, 0), online_seed(spec, 1))
    assert one["value"].tolist() == [c.value for c in agent.checkpoints]
    assert one["regret"].tolist() == [c.regret for c in agent.checkpoints]
    assert one["return_shortfall"].tolist() == [c.return_shortfall for c in agent.checkpoints]
    assert json.loads(one["data_seed"].iloc[0]) == [5, 1]
    # offline readers do not see online rows
    with pytest.raises(OrlError, match="holds no results"):
        ResultStore(tmp_path / "s").read()


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_resume_jobs_and_rerun_give_the_same_rows(spec_file, tmp_path):
    spec = load_spec(spec_file)
    with pytest.raises(SweepInterrupted):
        run_sweep(spec, ResultStore(tmp_path / "a"), on_task=stop_after(5))
    rep = run_sweep(spec, ResultStore(tmp_path / "a"))
    assert (rep.skipped, rep.computed) == (5, 13)
    run_sweep(spec, ResultStore(tmp_path / "b"), jobs=2)
    pd.testing.assert_frame_equal(_rows(tmp_path / "a"), _rows(tmp_path / "b"))
    again = run_sweep(spec, ResultStore(tmp_path / "b"), jobs=2)
    assert again.computed == 0


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_dask_gives_the_same_rows(spec_file, tmp_path):
    pytest.importorskip("dask.distributed")
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "loky"))
    run_sweep(spec, ResultStore(tmp_path / "dask"), jobs=2, backend="dask")
    pd.testing.assert_frame_equal(_rows(tmp_path / "loky"), _rows(tmp_path / "dask"))


def test_a_changed_budget_is_another_fingerprint(spec_file, tmp_path):
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    spec_file.write_text(SPEC.replace("steps = 300", "steps = 400"))
    longer = load_spec(spec_file).with_runs(1)
    assert longer.fingerprint != spec.fingerprint
    with pytest.raises(OrlError, match="spec fingerprint"):
        run_sweep(longer, ResultStore(tmp_path / "s"))
    report = SPEC + "report_steps = [100, 300]\n"
    spec_file.write_text(report)
    assert load_spec(spec_file).fingerprint == load_spec(spec_file).with_runs(9).fingerprint
    assert load_spec(spec_file).fingerprint == spec.fingerprint  # presentation only


@pytest.mark.parametrize(
    "change, message",
    [
        (('strategies = ["optimistic", "posterior-sampling"]', 'strategies = ["ucb"]'),
         "'strategies': unknown strategy 'ucb'"),
        (('methods = ["Single task", "Comp(1)", "Sim(fixed)"]', 'methods = ["Comp(z)"]'),
         "'methods': unknown method"),
        (("steps = 300", "steps = 0"), "'steps' must be a positive integer"),
        (("steps = 300", "steps = 300\nreport_steps = [75]"), "'report_steps' 75 is not a"),
        (("steps = 300", "steps = 300\nwarm_start = 1"), "'warm_start' must be true or false"),
        (("steps = 300", "steps = 300\nns = [50]"), "unknown key(s) ns"),
        (('kind = "online"', 'kind = "offline-ish"'), "'kind' must be offline"),
        (("steps = 300", "steps = 300\nepsilon_start = 2.0"), "epsilon start = 2.0"),
    ],
)  # fmt: skip
def test_spec_errors(tmp_path, change, message):
    p = tmp_path / "bad.toml"
    p.write_text(SPEC.replace(*change))
    with pytest.raises(OrlError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_spec(p)


def test_report_steps_default_to_fractions_of_the_budget():
    assert report_steps(5000, 100) == (500, 1200, 2500, 5000)
    assert report_steps(300, 50) == (50, 100, 150, 300)
    assert report_steps(5000, 100, [300, 1000]) == (300, 1000)


def test_report_table_and_bolding(spec_file, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    (t,) = online_tables(ResultStore(tmp_path / "s"))
    assert t.methods[0] == "Single task, optimistic" and len(t.methods) == 6
    assert [t.column_label(c) for c in t.ns] == [
        "value @ 50", "value @ 100", "value @ 150", "value @ 300",
        "steps to 5%", "steps to 1%", "value gap @ 300", "shortfall / episode",
    ]  # fmt: skip
    df = _rows(tmp_path / "s")
    g = df[(df["method"] == "Comp(1)") & (df["strategy"] == "posterior-sampling")]
    at300 = g[g["step"] == 300]["value"]
    c = t.cells[("Comp(1), posterior-sampling", ("value", 300))]
    assert c.mean == pytest.approx(at300.mean()) and c.count == 3
    for col in t.ns:  # every column has its best bold
        best = [r for r in t.methods if (r, col) in t.cells and t.cells[(r, col)].best]
        if col == ("shortfall", None) and not best:  # no episode finished in 300 steps
            continue
        assert len(best) == 1 and t.cells[(best[0], col)].bold
    gap = {r: t.cells[(r, ("value_gap", None))].mean for r in t.methods}
    assert t.cells[(min(gap, key=gap.get), ("value_gap", None))].best
    # the two "regrets": the greedy policy's value gap (the store's regret column) and the
    # acting agent's return shortfall per finished episode, recomputed from the rows
    last = g[g["step"] == 300]
    c = t.cells[("Comp(1), posterior-sampling", ("value_gap", None))]
    assert c.mean == pytest.approx(last["regret"].mean())
    c = t.cells[("Comp(1), posterior-sampling", ("shortfall", None))]
    assert c.mean == pytest.approx((last["return_shortfall"] / last["episodes"]).mean())
    assert t.optimal[("value", 300)] == pytest.approx(df["optimal_value"].iloc[0])
    # rliable's tables of it: the IQM of a column's runs, and the ratio per cadence
    from scipy.stats import trim_mean

    from orl_cli.report.online_aggregate import online_aggregates

    iqm, poi, cadence = online_aggregates([t], reps=50)
    gaps = t.samples["Comp(1), posterior-sampling"][("value_gap", None)]
    assert iqm.cells[("Comp(1), posterior-sampling", ("value_gap", None))].mean == (
        pytest.approx(trim_mean(gaps, 0.25))
    )
    assert "Single task, optimistic" not in poi.methods and len(poi.methods) == 4
    steps5 = {r: t.samples[r][("steps_to", 5)].mean() for r in t.methods}
    ratio = cadence.cells[("refit every 50, optimistic", "Sim(fixed)")].mean
    assert ratio == pytest.approx(
        steps5["Single task, optimistic"] / steps5["Sim(fixed), optimistic"]
    )
    md = render([t], "md")
    assert "| Method | value @ 50 |" in md and "Optimal policy" in md
    assert "steps to x%" in md and "Runs per row: 3." in md
    latex = render([t], "latex")
    assert r"steps to 5\%" in latex and r"\label{tab:orl-tiny-online-main-d2-online}" in latex


def test_holm_correction_of_the_online_bolding(spec_file, tmp_path):
    from orl_cli.report.significance import holm_adjust

    run_sweep(load_spec(spec_file), ResultStore(tmp_path / "s"))
    (plain,) = online_tables(ResultStore(tmp_path / "s"), alpha=0.3)
    (holm,) = online_tables(ResultStore(tmp_path / "s"), alpha=0.3, correction="holm")
    differ = 0
    for col in plain.ns:
        cells = {r: holm.cells[(r, col)] for r in holm.methods if (r, col) in holm.cells}
        raw = {r: c.p_value for r, c in cells.items() if c.p_value is not None}
        for r, p in holm_adjust(raw).items():
            assert cells[r].p_adjusted == pytest.approx(p) and cells[r].bold == (p >= 0.3)
        bold = {r for r, c in cells.items() if c.bold}
        before = {
            r for r in plain.methods if (r, col) in plain.cells and plain.cells[(r, col)].bold
        }
        assert before <= bold  # adjusted p-values are larger: more bold, never fewer
        differ += bold != before
    assert differ  # steps to 5 % and 1 %: every 300 ± 0 row bold beside the best, with Holm
    assert any("Holm-Bonferroni adjusted" in n for n in holm.notes)
    assert any("no correction for multiple comparisons" in n for n in plain.notes)


def test_censored_runs_count_as_the_budget(spec_file, tmp_path):
    run_sweep(load_spec(spec_file), ResultStore(tmp_path / "s"))
    (t,) = online_tables(ResultStore(tmp_path / "s"))
    df = _rows(tmp_path / "s")
    last = df[df["step"] == 300]
    never = last[last["value"] < last["optimal_value"] * 0.95]
    for (m, s), g in never.groupby(["method", "strategy"]):
        row = f"{m}, {s}"
        assert t.censored[(row, 5)][0] >= len(g)
    note = next(n for n in t.notes if n.startswith("Runs that never"))
    assert "300 steps" in note


def test_cli_run_report_figures(spec_file, tmp_path):
    ok("run", spec_file, "--results", tmp_path / "s", "--runs", 2, "-q")
    res = ok("results", tmp_path / "s", "--json")
    (entry,) = json.loads(res.stdout)
    assert entry["done"] == entry["total"] == 3 * 2 * 2
    res = ok("report", tmp_path / "s", "--format", "md")
    assert "Online learning" in res.stdout and "Comp(1), optimistic" in res.stdout
    res = ok("figures", tmp_path / "s", "--out", tmp_path / "f")
    for name in ("tiny-online_learning.png", "tiny-online_regret.png"):
        assert (tmp_path / "f" / name).stat().st_size > 5000
    assert "tiny-online_learning.png" in res.stdout


def test_mixed_store_reports_both_kinds(spec_file, tmp_path):
    offline = tmp_path / "off.toml"
    offline.write_text(
        'name = "off"\nobs_dims = [2]\nns = [30]\nruns = 2\nmethods = ["Comp(1)"]\nbase_seed = 1\n'
    )
    ok("run", offline, "--results", tmp_path / "s", "-q")
    ok("run", spec_file, "--results", tmp_path / "s", "--runs", 1, "-q")
    res = ok("report", tmp_path / "s", "--format", "md", "--no-paper")
    assert "(off, 2-D observations)" in res.stdout and "Online learning" in res.stdout
    res = run("results", tmp_path / "s", "--json")
    totals = {e["experiment"]: e["total"] for e in json.loads(res.stdout)}
    assert totals == {"off": 2, "tiny-online": 3 * 2}  # 3 methods x 2 strategies x 1 run


def test_agent_config_of_a_spec(spec_file):
    spec = load_spec(spec_file)
    cfg = spec.config(2, 1)
    assert cfg == AgentConfig(
        method="Sim(fixed)", strategy="posterior-sampling", steps=300, refit_every=50,
        checkpoint_every=50,
    )  # fmt: skip
