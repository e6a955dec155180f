"""A store that grows with its spec (issue 13): rows per (task, method) under the setting
fingerprint; more methods, N values or runs compute only what is new; a changed setting or a
changed method is refused; stores of manifest schema 1 keep working and grow."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import stop_after
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.errors import OrlError
from orl_cli.estimators import MethodFits
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import SweepInterrupted, run_sweep, stable_columns
from orl_cli.store.results import ResultStore

BASE = """
name = "grow"
obs_dims = [2]
ns = [20, 40]
runs = 2
methods = METHODS
metrics = ["kl", "value"]
base_seed = 7
"""
OLD = ["Comp(1)", "Single task"]
NEW = ["Comp(1)", "Single task", "Comp(2)"]  # Comp(2): EM restarts, seeded per task


def _spec(tmp_path, methods, name="grow.toml", **changes):
    """The base spec with ``methods``, each of ``changes`` replacing or adding a key."""
    lines = BASE.replace("METHODS", json.dumps(methods)).strip().splitlines()
    keys = {line.split(" = ")[0]: line for line in lines}
    keys.update({key: f"{key} = {value}" for key, value in changes.items()})
    path = tmp_path / name
    path.write_text("\n".join(keys.values()) + "\n")
    return path


def _rows(store_dir) -> pd.DataFrame:
    return stable_columns(ResultStore(store_dir).read())


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Equal frames, floats to the bit (pandas compares them to 1e-5 unless told)."""
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def _files(store_dir) -> dict:
    return {p.name: p.read_bytes() for p in sorted(store_dir.rglob("*.parquet"))}


@pytest.fixture
def fits(monkeypatch):
    """The labels of every method fitted in this process (jobs = 1 fits here)."""
    seen: list[str] = []
    real = MethodFits.fit

    def counted(self, method):
        seen.append(method.label)
        return real(self, method)

    monkeypatch.setattr(MethodFits, "fit", counted)
    return seen


def _invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


# --- growth computes only what is new -----------------------------------------------------
@pytest.mark.parametrize("ties", ['"first"', '"random"'])  # random: one tie seed per task
def test_a_new_method_computes_only_its_rows_and_equals_a_run_in_one_go(tmp_path, fits, ties):
    old = load_spec(_spec(tmp_path, OLD, ties=ties))
    new = load_spec(_spec(tmp_path, NEW, "new.toml", ties=ties))
    assert old.fingerprint == new.fingerprint  # the setting: methods are not in it
    run_sweep(old, ResultStore(tmp_path / "grown"))
    before = _rows(tmp_path / "grown")
    fits.clear()
    rep = run_sweep(new, ResultStore(tmp_path / "grown"))
    assert fits == ["Comp(2)"] * 4  # one fit per task, of the new method only
    assert (rep.computed, rep.grown, rep.rows, rep.skipped) == (4, 4, 4, 0)
    run_sweep(new, ResultStore(tmp_path / "together"))
    grown, together = _rows(tmp_path / "grown"), _rows(tmp_path / "together")
    _same(grown, together)  # the Comp(2) rows to the bit, too
    kept = grown[grown.method.isin(OLD)].reset_index(drop=True)
    _same(kept, before)
    fits.clear()
    assert run_sweep(new, ResultStore(tmp_path / "grown")).computed == 0 and fits == []
    entry = ResultStore(tmp_path / "grown").manifest()["experiments"]["grow/main"]
    assert entry["methods"] == NEW and entry["fingerprint"] == new.fingerprint


def test_a_reg_path_grown_by_a_reg_gives_the_rows_of_a_run_in_one_go(tmp_path, fits):
    """Comp(M) fits differing only in reg share one EM loop over the spec's list (equal to
    rounding to fits alone): a grown task fits the path of the grown spec, so its new rows
    are those of the grown spec run in one go, to the bit; the stored rows stay as they were."""
    path = ["Comp(M=2, reg=0.01)", "Single task"]
    one = {"ns": "[100]", "runs": "1"}  # a task whose KL of reg = 1 alone differs by 3e-17
    old = load_spec(_spec(tmp_path, path, **one))
    new = load_spec(_spec(tmp_path, [*path, "Comp(M=2, reg=1)"], "new.toml", **one))
    run_sweep(old, ResultStore(tmp_path / "grown"))
    before = _rows(tmp_path / "grown")
    fits.clear()
    assert run_sweep(new, ResultStore(tmp_path / "grown")).rows == 1
    assert fits == ["Comp(M=2, reg=1)"]
    run_sweep(new, ResultStore(tmp_path / "together"))
    grown, together = _rows(tmp_path / "grown"), _rows(tmp_path / "together")
    added = grown.method == "Comp(M=2, reg=1)"
    _same(grown[added], together[added])
    _same(grown[~added].reset_index(drop=True), before)
    pd.testing.assert_frame_equal(grown, together, rtol=0, atol=1e-10)  # the stored: rounding


def test_more_n_and_runs_add_tasks_and_fewer_methods_compute_nothing(tmp_path, fits):
    run_sweep(load_spec(_spec(tmp_path, NEW)), ResultStore(tmp_path / "s"))
    more = load_spec(_spec(tmp_path, NEW, "more.toml", ns="[20, 40, 60]", runs="3"))
    fits.clear()
    rep = run_sweep(more, ResultStore(tmp_path / "s"))
    assert (rep.computed, rep.grown, rep.skipped) == (5, 0, 4) and len(fits) == 5 * 3
    stored = _rows(tmp_path / "s")
    fewer = load_spec(_spec(tmp_path, ["Single task"], "fewer.toml"))
    fits.clear()
    rep = run_sweep(fewer, ResultStore(tmp_path / "s"))
    assert (rep.computed, rep.skipped) == (0, 4) and fits == []
    _same(_rows(tmp_path / "s"), stored)  # the report shows them all
    res = _invoke("results", tmp_path / "s", "--json")
    (row,) = json.loads(res.stdout)
    assert row["methods"] == ["Single task"] and row["stored_methods"] == NEW
    assert (row["done"], row["total"]) == (6, 6)  # its N, and the runs asked for most


def test_grown_spec_with_two_jobs_and_after_an_interruption(tmp_path):
    old, new = load_spec(_spec(tmp_path, OLD)), load_spec(_spec(tmp_path, NEW, "new.toml"))
    run_sweep(new, ResultStore(tmp_path / "together"))
    run_sweep(old, ResultStore(tmp_path / "j2"))
    run_sweep(new, ResultStore(tmp_path / "j2"), jobs=2)
    _same(_rows(tmp_path / "j2"), _rows(tmp_path / "together"))
    run_sweep(old, ResultStore(tmp_path / "part"))
    with pytest.raises(SweepInterrupted):
        run_sweep(new, ResultStore(tmp_path / "part"), on_task=stop_after(2))
    (row,) = json.loads(_invoke("results", tmp_path / "part", "--json").stdout)
    assert (row["done"], row["total"]) == (2, 4)  # a task lacking Comp(2) is not done
    rep = run_sweep(new, ResultStore(tmp_path / "part"))
    assert (rep.computed, rep.grown, rep.skipped) == (2, 2, 2)
    _same(_rows(tmp_path / "part"), _rows(tmp_path / "together"))
    assert not list((tmp_path / "part").rglob("*.tmp"))


def test_grown_on_a_dask_cluster_gives_the_same_rows(tmp_path):
    pytest.importorskip("dask.distributed")
    old = load_spec(_spec(tmp_path, OLD, runs="1"))
    new = load_spec(_spec(tmp_path, NEW, "new.toml", runs="1"))
    run_sweep(new, ResultStore(tmp_path / "together"))
    run_sweep(old, ResultStore(tmp_path / "dask"))
    rep = run_sweep(new, ResultStore(tmp_path / "dask"), backend="dask", jobs=2)
    assert (rep.computed, rep.grown, rep.rows) == (2, 2, 2)
    _same(_rows(tmp_path / "dask"), _rows(tmp_path / "together"))


def test_cli_says_what_grew(tmp_path):
    store = tmp_path / "s"
    assert _invoke("run", _spec(tmp_path, OLD), "--results", store, "-q").exit_code == 0
    res = _invoke("run", _spec(tmp_path, NEW, "new.toml"), "--results", store, "--json", "-q")
    assert res.exit_code == 0, res.output
    (done,) = json.loads(res.stdout)["sweeps"]
    assert (done["computed"], done["grown"], done["rows"]) == (4, 4, 4)
    res = _invoke("run", _spec(tmp_path, NEW, "new.toml"), "--results", store)
    assert "0 tasks computed, 4 already stored (of 4)" in res.stderr


# --- a change of meaning is refused --------------------------------------------------------
@pytest.mark.parametrize(
    "change",
    [{"base_seed": "8"}, {"fail_slippery": "0.7"}, {"metrics": '["kl"]'}, {"obs_std": "2.0"}],
)
def test_a_changed_setting_is_refused(tmp_path, change):
    store = tmp_path / "s"
    run_sweep(load_spec(_spec(tmp_path, OLD)), ResultStore(store))
    manifest, files = (store / "manifest.json").read_bytes(), _files(store)
    res = _invoke("run", _spec(tmp_path, NEW, "changed.toml", **change), "--results", store, "-q")
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1
    assert "spec fingerprint" in res.stderr and "--run-id NEW" in res.stderr
    assert (store / "manifest.json").read_bytes() == manifest and _files(store) == files


def test_a_changed_method_grid_is_refused(tmp_path):
    """Sim(CV, sigma=[1, 2]) in place of Sim(CV): a spec that drops stored methods and adds
    others looks like a changed method, so it is refused; listing both is growth."""
    store = tmp_path / "s"
    run_sweep(load_spec(_spec(tmp_path, ["Single task", "Sim(CV)"])), ResultStore(store))
    manifest, files = (store / "manifest.json").read_bytes(), _files(store)
    changed = _spec(tmp_path, ["Single task", "Sim(CV, sigma=[1, 2])"], "changed.toml")
    res = _invoke("run", changed, "--results", store, "-q")
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert "Sim(CV), which this spec leaves out" in res.stderr
    assert "adds Sim(CV, sigma=[1, 2])" in res.stderr and "--run-id NEW" in res.stderr
    assert (store / "manifest.json").read_bytes() == manifest and _files(store) == files
    (store / "manifest.json").unlink()  # the task files alone say what is stored
    with pytest.raises(OrlError, match="leaves out"):
        run_sweep(load_spec(changed), ResultStore(store))
    both = _spec(tmp_path, ["Single task", "Sim(CV)", "Sim(CV, sigma=[1, 2])"], "both.toml")
    assert run_sweep(load_spec(both), ResultStore(store)).grown == 4


# --- stores of manifest schema 1 -------------------------------------------------------------
def _as_schema_1(store_dir, spec) -> None:
    """Rewrite a store as orl wrote it before growth: the legacy fingerprint of the spec's
    methods in the manifest (schema 1, no 'methods') and in every row."""
    legacy = spec.legacy_fingerprint()
    for path in store_dir.rglob("*.parquet"):
        t = pq.read_table(path)
        i = t.schema.get_field_index("spec_fingerprint")
        t = t.set_column(i, "spec_fingerprint", pa.array([legacy] * t.num_rows))
        pq.write_table(t.replace_schema_metadata(pq.read_schema(path).metadata), path)
    m = json.loads((store_dir / "manifest.json").read_text())
    m["schema_version"] = 1
    for entry in m["experiments"].values():
        entry["fingerprint"] = legacy
        del entry["methods"]
    (store_dir / "manifest.json").write_text(json.dumps(m, indent=2))


def test_a_schema_1_store_resumes_reports_and_grows(tmp_path, fits):
    old, new = load_spec(_spec(tmp_path, OLD)), load_spec(_spec(tmp_path, NEW, "new.toml"))
    store = tmp_path / "s"
    run_sweep(old, ResultStore(store))
    _as_schema_1(store, old)
    report = _invoke("report", store, "--no-paper", "--format", "md").stdout
    fits.clear()
    assert run_sweep(old, ResultStore(store)).computed == 0 and fits == []
    assert _invoke("report", store, "--no-paper", "--format", "md").stdout == report
    m = json.loads((store / "manifest.json").read_text())
    assert m["schema_version"] == 2 and m["experiments"]["grow/main"]["methods"] == OLD
    _as_schema_1(store, old)
    legacy_rows = _rows(store)
    assert run_sweep(new, ResultStore(store)).grown == 4 and fits == ["Comp(2)"] * 4
    grown = _rows(store)
    _same(grown[grown.method.isin(OLD)].reset_index(drop=True), legacy_rows)
    assert set(grown.spec_fingerprint) == {old.legacy_fingerprint(), new.fingerprint}
    (store / "manifest.json").unlink()  # old and new rows in one file, without the manifest
    fits.clear()
    assert run_sweep(new, ResultStore(store)).computed == 0 and fits == []


def test_a_schema_1_store_of_another_setting_is_refused(tmp_path):
    store = tmp_path / "s"
    old = load_spec(_spec(tmp_path, OLD))
    run_sweep(old, ResultStore(store))
    _as_schema_1(store, old)
    reseeded = load_spec(_spec(tmp_path, NEW, "seed8.toml", base_seed="8"))
    with pytest.raises(OrlError, match="spec fingerprint") as exc:
        run_sweep(reseeded, ResultStore(store))
    assert old.legacy_fingerprint() in str(exc.value)
    (store / "manifest.json").unlink()  # the rows' legacy fingerprints are checked too
    with pytest.raises(OrlError, match="spec fingerprint"):
        run_sweep(reseeded, ResultStore(store))


# --- crash safety ----------------------------------------------------------------------------
KILL_WHILE_GROWING = """
import os, signal, sys
from orl_cli.experiments.specs import load_spec
from orl_cli.utils import parquet
from orl_cli.store.results import ResultStore
from orl_cli.experiments.sweep import run_sweep

real = parquet.replace_durably

def killed(fd, tmp, path, *args):  # a task's new file is written whole, not yet renamed
    if str(path).endswith(".parquet"):
        os.kill(os.getpid(), signal.SIGKILL)
    real(fd, tmp, path, *args)

parquet.replace_durably = killed
run_sweep(load_spec(sys.argv[1]), ResultStore(sys.argv[2]))
"""


def test_a_kill_while_a_task_grows_leaves_its_old_rows(tmp_path):
    store = tmp_path / "s"
    run_sweep(load_spec(_spec(tmp_path, OLD)).with_runs(1), ResultStore(store))
    before, rows = _files(store), _rows(store)
    new = _spec(tmp_path, NEW, "new.toml", runs="1")
    script = tmp_path / "kill.py"
    script.write_text(textwrap.dedent(KILL_WHILE_GROWING))
    proc = subprocess.run(
        [sys.executable, script, new, store], capture_output=True, timeout=300, env=os.environ
    )
    assert proc.returncode == -9, proc.stderr
    assert _files(store) == before  # every task file as it was, byte for byte
    assert len([p for p in store.rglob("*.tmp")]) == 1  # the dead writer's new file
    _same(_rows(store), rows)
    rep = run_sweep(load_spec(new), ResultStore(store))
    assert (rep.computed, rep.grown) == (2, 2) and not list(store.rglob("*.tmp"))
    assert set(_rows(store).method) == set(NEW)


def test_an_interrupted_growth_blocks_no_corrected_spec(tmp_path):
    """A growth stopped before any row of its new method was stored leaves that method named
    in the manifest, but no result of it: a spec with another method instead is a growth."""
    store = ResultStore(tmp_path / "s")
    run_sweep(load_spec(_spec(tmp_path, OLD)), store)
    store.open(load_spec(_spec(tmp_path, [*OLD, "Comp(2)"])))  # a run stopped right after
    entry = store.manifest()["experiments"]["grow/main"]
    assert "Comp(2)" in entry["methods"] and "Comp(2)" not in set(store.read()["method"])
    fixed = load_spec(_spec(tmp_path, [*OLD, "Comp(3)"]))
    run_sweep(fixed, store)  # accepted: Comp(2) holds no result to leave out
    assert set(store.read()["method"]) == {*OLD, "Comp(3)"}
    with pytest.raises(OrlError, match="holds results of Comp\\(3\\), which this spec leaves"):
        store.check(load_spec(_spec(tmp_path, [*OLD, "Comp(2)"])))


def test_a_pickled_spec_takes_the_fingerprint_of_the_files_where_it_is_read(tmp_path):
    """What a dask worker gets: the spec without its cached setting, so a worker whose world
    file differs stamps its rows with another fingerprint (refused by the client)."""
    import pickle

    from orl_cli.experiments.sweep import run_task

    world = tmp_path / "w.toml"
    from orl_cli.utils.resources import data_path

    world.write_text(data_path("worlds", "frozenlake-8x8.toml").read_text())
    path = _spec(tmp_path, ["Comp(1)"], world='"w.toml"', ns="[20]", runs="1")
    spec = load_spec(path)
    print_here = spec.fingerprint  # orl run takes it (store.open) before it sends the spec
    sent = pickle.dumps(spec)
    world.write_text(world.read_text().replace("gamma = 0.99", "gamma = 0.9"))
    there = pickle.loads(sent)
    assert there.fingerprint != print_here
    (row,) = run_task(there, (2, 20, 0))
    assert row["spec_fingerprint"] != print_here


def test_a_store_of_the_six_digit_labels_names_the_cause(tmp_path, monkeypatch):
    """Before labels wrote numbers exactly, Sim(sigma=0.3333333) was stored as
    Sim(sigma=0.333333); the same spec is then refused with the cause named."""
    import orl_cli.estimators.methods as methods

    store = ResultStore(tmp_path / "s")
    spec_file = _spec(tmp_path, ["Single task", "Sim(sigma=0.3333333)"], ns="[20]", runs="1")
    with monkeypatch.context() as m:
        m.setattr(methods, "_fmt", lambda x: f"{x:g}")  # the old labels
        old = load_spec(spec_file)
        assert "Sim(sigma=0.333333)" in old.methods
        run_sweep(old, store)
    with pytest.raises(OrlError, match="the label orl wrote before it wrote label numbers exactly"):
        store.check(load_spec(spec_file))
