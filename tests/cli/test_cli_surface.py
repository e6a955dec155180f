"""The CLI reads well: plain help (no types on flags, examples kept whole), completion, --json."""

from __future__ import annotations

import json

from helpers import ok, run


def test_help_shows_flags_without_types_and_examples_whole():
    text = ok("fit", "--help").stdout
    assert "--json " in text and "<bool>" not in text
    example = next(line for line in text.splitlines() if "Example:" in line)
    assert example.strip().endswith("--out runs/d1/comp_cv.parquet")  # not broken mid-command
    assert "DIR" in text


def test_completion_is_offered():
    text = ok("--help").stdout
    assert "--install-completion" in text and "--show-completion" in text


def test_data_and_report_print_json(tmp_path):
    info = json.loads(ok("data", "--out", tmp_path / "d", "-n", "25", "--json").stdout)
    assert info["n"] == 25 and info["regions"] == 168 and info["rewards"] is False
    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "paper-2d"\nobs_dims = [2]\nns = [20, 40]\nruns = 2\n'
        'methods = ["Comp(1)", "Comp(2)", "Sim(fixed)", "Single task"]\nbase_seed = 5\n'
    )
    ok("run", spec, "--results", tmp_path / "st", "-q")
    rep = json.loads(ok("report", tmp_path / "st", "--json").stdout)
    kl = next(t for t in rep["tables"] if t["metric"] == "kl")
    assert kl["paper_table"] == 1 and kl["ns"] == [20, 40]
    cell = next(c for c in kl["cells"] if c["method"] == "Comp(1)" and c["n"] == 20)
    assert cell["runs"] == 2 and isinstance(cell["mean"], float)
    assert {c["number"] for c in rep["claims"]} >= {2, 3}
    assert run("report", tmp_path / "st", "--json", "--test", "nope").exit_code == 2


def test_run_prints_json(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "s"\nobs_dims = [2]\nns = [20]\nruns = 2\nmethods = ["Comp(1)"]\nbase_seed = 5\n'
    )
    first = json.loads(ok("run", spec, "--results", tmp_path / "st", "--json").stdout)
    assert first["sweeps"] == [
        {**first["sweeps"][0], "experiment": "s", "total": 2, "computed": 2, "skipped": 0}
    ]
    again = json.loads(ok("run", spec, "--results", tmp_path / "st", "--json").stdout)
    assert again["sweeps"][0]["skipped"] == 2 and again["sweeps"][0]["computed"] == 0
    listed = json.loads(ok("run", "--list", "--json").stdout)
    cal = next(r for r in listed if r["file"].endswith("calibrate-obs.toml"))
    assert len(cal["experiments"]) == 5 and cal["tasks"] == 500
