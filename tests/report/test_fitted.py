"""The settings fitted to the paper, as orl report states them (report/fitted.py, issue 20)."""

import re
from pathlib import Path

from orl_cli.estimators.base import SMOOTHING
from orl_cli.experiments.specs import load_spec, load_specs
from orl_cli.report.calibration import REPORTING_SEED
from orl_cli.report.fitted import calibration_seeds, fitted_rows, render_fitted
from orl_cli.world.observations import GAUSS_STD

ROOT = Path(__file__).resolve().parents[2]


def manifest_of(*specs):
    return {"experiments": {f"{s['name']}/main": {"spec": s} for s in specs}}


def paper_spec(name="paper-2d", **over):
    spec = load_spec(name).to_dict()
    spec.update(over)
    return spec


def test_a_fresh_paper_spec_records_the_default_classes():
    rec = paper_spec()["observation_classes"]
    assert rec == {"means": [[1.0, 1.0], [4.0, 4.0]], "std": GAUSS_STD, "default_std": True}


def test_terrain_and_discrete_specs_record_no_classes():
    assert load_spec("terrains-3").to_dict()["observation_classes"] is None
    spec = load_spec("methods-10d")
    if spec.obs_kind == "discrete":
        assert spec.to_dict()["observation_classes"] is None


def test_the_std_row_names_what_each_experiment_used():
    own = paper_spec("paper-10d", observation_classes={"std": 1.0, "default_std": False})
    old = paper_spec("fig3a")
    del old["observation_classes"]  # a store written before the manifest recorded it
    rows = fitted_rows(manifest_of(paper_spec(), own, old))
    std = rows[0][1]
    assert f"{GAUSS_STD:g} (the fitted default): paper-2d" in std
    assert "1 (set by the spec): paper-10d" in std
    assert "not recorded (a store written before orl recorded it): fig3a;" in std
    assert [r[0].split(" ")[0] for r in rows] == ["observation", "observation", "smoothing"]
    assert rows[2][1] == f"{SMOOTHING:g}" == "0.25"


def test_a_std_equal_to_the_default_but_set_by_the_spec_is_not_called_fitted():
    spec = paper_spec(observation_classes={"std": GAUSS_STD, "default_std": False})
    assert "(set by the spec)" in fitted_rows(manifest_of(spec))[0][1]


def test_no_paper_experiment_no_section():
    terr = load_spec("terrains-3").to_dict()
    assert fitted_rows(manifest_of(terr)) == [] and render_fitted(manifest_of(terr), "md") == ""


def test_the_calibration_seeds_are_the_shipped_specs_and_held_out():
    seeds = calibration_seeds()
    shipped = {
        s.base_seed for n in ("calibrate-heldout-a", "calibrate-heldout-b") for s in load_specs(n)
    }
    assert seeds == sorted(shipped) == [1, 2]
    assert REPORTING_SEED not in seeds and load_spec("paper-2d").base_seed == REPORTING_SEED
    row = fitted_rows(manifest_of(paper_spec()))[0]
    assert row[3] == f"base seeds 1, 2, disjoint from the reporting seed {REPORTING_SEED}"


def test_rendered_in_every_format():
    m = manifest_of(paper_spec())
    md = render_fitted(m, "md")
    assert md.startswith("### Settings fitted to the paper") and md.count("\n|") == 5
    assert "\\begin{tabular}{llll}" in render_fitted(m, "latex")
    assert "smoothing lambda" in render_fitted(m, "terminal")


def test_the_default_std_is_the_held_out_choice():
    """The committed held-out calibration chooses the default: rerunning it with another
    outcome fails here until the default (GAUSS_STD) follows."""
    text = (ROOT / "results/calibrate-heldout/report.md").read_text(encoding="utf-8")
    (chosen,) = re.findall(r"Chosen: obs_std=([0-9.]+)\.", text)
    assert float(chosen) == GAUSS_STD


def test_the_committed_paper_report_states_the_settings():
    text = (ROOT / "results/paper/report.md").read_text(encoding="utf-8")
    section = text.split("### Settings fitted to the paper, and on which seeds", 1)[1]
    assert f"| {GAUSS_STD:g} (the fitted default): fig3a, fig3b, paper-10d, paper-2d |" in section


def test_orl_data_help_gives_the_default_std():
    from typer.testing import CliRunner

    from orl_cli.cli import app

    res = CliRunner().invoke(app, ["data", "--help"], env={"COLUMNS": "400"})
    assert res.exit_code == 0 and f"default {GAUSS_STD:g}, fitted on" in res.stdout


def test_a_hand_edited_or_old_manifest_is_stated_not_a_traceback():
    bad = [paper_spec(name, observation_classes=v) for name, v in
           (("paper-2d", {"std": None}), ("paper-10d", "x"), ("fig3a", {"std": [1]}))]  # fmt: skip
    std = fitted_rows(manifest_of(*bad))[0][1]
    assert std.startswith("unreadable (") and std.endswith("fig3a, paper-10d, paper-2d")
    old = paper_spec(obs_std=1.0)
    del old["observation_classes"]  # written before, but its spec says the std
    assert fitted_rows(manifest_of(old))[0][1] == "1 (set by the spec): paper-2d"


def test_a_default_of_an_older_orl_is_not_called_todays():
    spec = paper_spec(observation_classes={"std": 1.0, "default_std": True, "means": None})
    assert (
        "1 (the default of the orl that wrote it, not today's)"
        in fitted_rows(manifest_of(spec))[0][1]
    )


def test_the_means_row_says_what_the_store_used():
    own = paper_spec(
        "paper-10d",
        observation_classes={"std": GAUSS_STD, "default_std": True, "means": [[2, 2], [3, 3]]},
    )
    means = fitted_rows(manifest_of(paper_spec(), own))[1][1]
    assert means == "(2, 2) and (3, 3): paper-10d; (1, 1) and (4, 4): paper-2d"
    assert fitted_rows(manifest_of(paper_spec()))[1][1] == "(1, 1) and (4, 4)"
