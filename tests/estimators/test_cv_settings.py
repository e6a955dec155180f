"""CV folds and grids set by method labels (estimators/methods.py): the estimators use them,
specs take them, the store and the report name them, and the paper's specs keep their
fingerprints (the default grids are left out of the label)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import ok
from sklearn.model_selection import KFold

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import ComponentModel, Similarity, fit_dataset, parse_method
from orl_cli.experiments.keys import shipped_specs
from orl_cli.experiments.specs import load_spec, load_specs
from orl_cli.experiments.sweep import run_sweep
from orl_cli.store.results import ResultStore
from orl_cli.world.files import load_world

COMP = "Comp(CV, folds=3, M=1..2, reg=[0.01, 1])"
SIM = "Sim(CV, sigma=[1, 2, 4])"


@pytest.fixture(scope="module")
def ds():
    return sample_dataset(load_world(), 150, 5)


def _by_hand(est_of, ds, folds, seed):
    splits = KFold(folds, shuffle=True, random_state=seed).split(ds.X)
    return np.mean(
        [est_of().fit(ds.X[tr], ds.y[tr]).score(ds.X[te], ds.y[te]) for tr, te in splits]
    )


def test_comp_cv_uses_the_labels_folds_and_grids(ds):
    _, est = fit_dataset(ds, COMP, seed=4)
    assert est.n_folds == 3
    assert [(c["M"], c["reg"]) for c in est.candidates_] == [(1, 1), (1, 0.01), (2, 1), (2, 0.01)]
    for cand, score in zip(est.candidates_, est.cv_scores_, strict=True):

        def one(c=cand):
            kw = dict(n_tasks=ds.regions.n_tasks, random_state=4)
            return ComponentModel(ds.observations, c["M"], reg=c["reg"], **kw)

        assert score == pytest.approx(_by_hand(one, ds, 3, 4), abs=1e-10)


def test_sim_cv_uses_the_labels_grid(ds):
    _, est = fit_dataset(ds, SIM, seed=4)
    assert [c["sigma"] for c in est.candidates_] == [4.0, 2.0, 1.0]  # widest (simplest) first
    assert est.n_folds == 5 and est.best_params_["sigma"] in (1.0, 2.0, 4.0)
    one = Similarity(ds.observations, sigma=2.0, n_tasks=ds.regions.n_tasks)
    assert est.cv_scores_[1] == pytest.approx(_by_hand(lambda: one, ds, 5, 4), abs=1e-12)


def test_default_grids_spelled_out_are_the_paper_methods(ds):
    spelled = "Comp(CV, folds=5, M=1..3, reg=[0.001, 0.1, 1])"
    a, _ = fit_dataset(ds, spelled, seed=1)
    b, _ = fit_dataset(ds, "Comp(CV)", seed=1)
    np.testing.assert_array_equal(a, b)


def test_shipped_specs_keep_their_fingerprints():
    """Fingerprints of the paper's specs before labels took CV settings (main at 3586902),
    the legacy ones of manifest schema 1, by which the stores written then are recognised;
    and their setting fingerprints (schema 2), the same for specs that differ in methods.
    Those were written at the observation std of that time, 1.0: with ``obs_std = 1.0`` the
    specs keep them; at today's default (0.75, issue 20) the setting is another, and so are
    its fingerprints."""
    import dataclasses

    before = {
        "paper-2d": "166c39344707aa04",
        "paper-10d": "c6d3972deae9fa1a",
        "fig3a": "9619f6bc0d7719b8",
        "fig3b": "e6c8dc7bc535919c",
    }
    specs = {s.name: s for p in shipped_specs() for s in load_specs(p)}
    at_1 = {name: dataclasses.replace(specs[name], obs_std=1.0) for name in before}
    assert {name: at_1[name].legacy_fingerprint() for name in before} == before
    kl_only = "ef40349ab2eb5c0f"  # the paper world, 2-D, kl only: fig3a and fig3b share it
    assert {name: at_1[name].fingerprint for name in before} == {
        "paper-2d": "12e43b051a7a3f32", "paper-10d": "12e43b051a7a3f32",
        "fig3a": kl_only, "fig3b": kl_only,
    }  # fmt: skip
    now = {name: specs[name].fingerprint for name in before}
    assert now == {"paper-2d": "fbf14a99aaf7abb0", "paper-10d": "fbf14a99aaf7abb0",
                   "fig3a": "9b714f62f2c56b54", "fig3b": "9b714f62f2c56b54"}  # fmt: skip


def test_a_spec_sets_cv_settings_and_the_report_names_them(tmp_path):
    spec_file = tmp_path / "cv.toml"
    spec_file.write_text(
        'name = "cv-settings"\nobs_dims = [2]\nns = [60]\nruns = 2\nbase_seed = 3\n'
        'methods = ["comp(cv, m=1..2, reg=[1, 0.01], folds=3)", "Sim(CV, sigma=[4, 1, 2])", '
        '"Comp(CV)"]\n'
    )
    spec = load_spec(spec_file)
    assert spec.methods == (COMP, SIM, "Comp(CV)")
    plain = tmp_path / "plain.toml"
    plain.write_text(spec_file.read_text().replace("m=1..2", "m=1..3"))
    # a grid changes what rows mean: another label, so the same setting with another method
    assert load_spec(plain).methods[0] != spec.methods[0]
    assert load_spec(plain).fingerprint == spec.fingerprint
    run_sweep(spec, ResultStore(tmp_path / "s"))
    df = ResultStore(tmp_path / "s").read()
    assert set(df.method) == {COMP, SIM, "Comp(CV)"}
    assert df[df.method == SIM].params.map(lambda p: json.loads(p)["sigma"] in (1, 2, 4)).all()
    report = ok("report", tmp_path / "s", "--format", "md", "--no-paper").stdout
    assert f"| {COMP} |" in report and f"| {SIM} |" in report


def test_labels_never_merge_different_values():
    """%g keeps 6 digits: values it cannot give back are written exactly, so a row stored
    for one is never taken for the other's (the store keys rows by label)."""
    a, b = parse_method("Comp(M=2, reg=0.1234561)"), parse_method("Comp(M=2, reg=0.1234564)")
    assert a.label != b.label and a.params["reg"] != b.params["reg"]
    assert parse_method("Sim(sigma=2.0000001)").label == "Sim(sigma=2.0000001)"
    assert parse_method(a.label) == a  # the label reads back as the same method
    for label in ("Comp(M=2, reg=0.0001)", "Comp(M=2, reg=10000)", "Sim(sigma=0.75)"):
        assert parse_method(label).label == label  # the shipped labels as they were


def test_minus_zero_is_zero_in_a_label():
    assert parse_method("Comp(M=2, reg=-0)").label == parse_method("Comp(M=2, reg=0)").label
