"""Experiment specs, the resumable result store and sweeps (issue: experiments as specs)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import SAFETY_NET, stop_after, wait_for
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.errors import OrlError
from orl_cli.experiments.keys import shipped_specs
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec, load_specs
from orl_cli.experiments.sweep import SweepInterrupted, run_sweep, stable_columns
from orl_cli.store.results import ResultStore

FAST_SPEC = """
name = "tiny"
obs_dims = [2, 3]
ns = [20, 40]
runs = 3
methods = ["Comp(1)", "Single task", "Sim(fixed)", "Comp(2)"]
metrics = ["kl", "value"]
base_seed = 7
"""


@pytest.fixture
def spec_file(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(FAST_SPEC)
    return p


def _rows(store_dir) -> pd.DataFrame:
    return stable_columns(ResultStore(store_dir).read())


def test_shipped_specs_load_and_cover_the_paper():
    specs = {s.name: s for p in shipped_specs() for s in load_specs(p)}
    assert {"paper-2d", "paper-10d", "fig3a", "fig3b"} <= set(specs)
    cal = [s for name, s in specs.items() if name.startswith("calibrate-obs-std")]
    assert sorted(s.obs_std for s in cal) == [0.5, 0.75, 1.0, 1.25, 1.5]
    assert all(s.compare_with == "paper-2d" and s.ns == (100, 200) for s in cal)
    p2 = specs["paper-2d"]
    assert p2.ns == (50, 100, 150, 200) and p2.runs == 50 and p2.obs_dims == (2,)
    assert set(p2.methods) == {
        "Comp(1)",
        "Comp(2)",
        "Comp(3)",
        "Comp(CV)",
        "Sim(fixed)",
        "Sim(CV)",
        "Single task",
    }
    assert specs["paper-10d"].obs_dims == (10,)
    assert set(specs["paper-10d"].methods) == {"Comp(CV)", "Sim(CV)", "Comp(1)", "Single task"}
    assert specs["fig3a"].ns == (100, 200) and len(specs["fig3a"].methods) >= 8


def test_seeds_derive_from_the_task_key_not_the_order(spec_file):
    spec = load_spec(spec_file)
    assert method_seed(spec, 20, 1) == method_seed(spec, 20, 1)
    assert method_seed(spec, 20, 1) != method_seed(spec, 20, 2)
    assert method_seed(spec, 20, 1) != method_seed(spec, 40, 1)


def test_sweep_writes_one_row_per_task_and_method(spec_file, tmp_path):
    spec = load_spec(spec_file)
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert (rep.total, rep.computed, rep.skipped) == (12, 12, 0)
    df = ResultStore(tmp_path / "s").read()
    assert len(df) == 12 * 4
    assert not df.duplicated(["obs_dim", "n", "run", "method"]).any()
    assert set(df.method) == {"Comp(1)", "Single task", "Sim(fixed)", "Comp(2)"}
    assert (df.kl > 0).all() and df.value.notna().all()
    assert (df.value <= df.optimal_value + 1e-9).all()
    assert (df.spec_fingerprint == spec.fingerprint).all()
    comp = df[df.method == "Comp(2)"].params.map(json.loads)
    assert (comp == {"M": 2, "reg": 0.001, "gating": "softmax"}).all()  # the gating used
    # the 2-D and 3-D runs of a seed share their transitions: the observation-free methods agree
    single = df[df.method == "Single task"].pivot_table(
        index=["n", "run"], columns="obs_dim", values="kl"
    )
    assert (single[2] == single[3]).all()


def test_rerun_skips_everything_and_changes_nothing(spec_file, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    before = _rows(tmp_path / "s")
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert (rep.computed, rep.skipped) == (0, 12)
    pd.testing.assert_frame_equal(before, _rows(tmp_path / "s"))


def test_interrupted_sweep_resumes_to_the_same_store(spec_file, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec, ResultStore(tmp_path / "full"))
    with pytest.raises(SweepInterrupted) as exc:
        run_sweep(spec, ResultStore(tmp_path / "part"), on_task=stop_after(5))
    assert exc.value.report.computed == 5
    assert len(ResultStore(tmp_path / "part").read()) == 5 * 4
    rep = run_sweep(spec, ResultStore(tmp_path / "part"))
    assert (rep.skipped, rep.computed) == (5, 7)
    pd.testing.assert_frame_equal(_rows(tmp_path / "full"), _rows(tmp_path / "part"))
    assert not list((tmp_path / "part").rglob("*.tmp"))


def test_jobs_one_and_two_give_identical_stores(spec_file, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec, ResultStore(tmp_path / "j1"), jobs=1)
    run_sweep(spec, ResultStore(tmp_path / "j2"), jobs=2)
    pd.testing.assert_frame_equal(_rows(tmp_path / "j1"), _rows(tmp_path / "j2"))


def test_dask_local_cluster_gives_the_same_rows(spec_file, tmp_path):
    pytest.importorskip("dask.distributed")
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "loky"), jobs=1)
    run_sweep(spec, ResultStore(tmp_path / "dask"), jobs=2, backend="dask")
    pd.testing.assert_frame_equal(_rows(tmp_path / "loky"), _rows(tmp_path / "dask"))


def test_sigint_keeps_finished_tasks_and_resume_completes(spec_file, tmp_path):
    store = tmp_path / "s"
    cmd = [
        sys.executable,
        "-m",
        "orl_cli",
        "run",
        str(spec_file),
        "--results",
        str(store),
        "--quiet",
    ]
    # a child of a shell without job control inherits SIGINT ignored: restore it, or the
    # signal would be lost and the run would finish (the vacuous branch below)
    proc = subprocess.Popen(
        cmd,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    wait_for(lambda: len(list(store.rglob("*.parquet"))) >= 2, proc, what="2 tasks stored")
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=SAFETY_NET)
    done = len(list(store.rglob("*.parquet")))
    if proc.returncode == 0:  # finished before the signal landed: nothing to resume
        assert done == 12
    else:
        assert proc.returncode == 130
        assert "resume" in stderr and "Traceback" not in stderr
    assert not [p for p in store.rglob("*") if p.name.endswith(".tmp")]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=SAFETY_NET)
    assert res.returncode == 0
    assert f"{done} already stored" in res.stderr
    full = tmp_path / "full"
    run_sweep(load_spec(spec_file), ResultStore(full))
    pd.testing.assert_frame_equal(_rows(full), _rows(store))


def _reseeded_spec(tmp_path):
    """The test spec with another base seed (so another fingerprint), one run."""
    changed = tmp_path / "tiny2.toml"
    changed.write_text(FAST_SPEC.replace("base_seed = 7", "base_seed = 8"))
    return load_spec(changed).with_runs(1)


def test_task_files_of_another_spec_are_refused_even_without_the_manifest(spec_file, tmp_path):
    """After a corrupt manifest is moved away (as its error says), old task files must not be
    taken as done under a changed spec: their spec_fingerprint column is checked."""
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    before = _rows(tmp_path / "s")
    (tmp_path / "s" / "manifest.json").unlink()
    spec2 = _reseeded_spec(tmp_path)
    with pytest.raises(OrlError, match="--run-id") as exc:
        run_sweep(spec2, ResultStore(tmp_path / "s"))
    assert spec.fingerprint in str(exc.value) and spec2.fingerprint in str(exc.value)
    pd.testing.assert_frame_equal(before, _rows(tmp_path / "s"))
    # the refused run registered nothing, so the original spec still resumes
    assert not (tmp_path / "s" / "manifest.json").exists()
    assert run_sweep(spec, ResultStore(tmp_path / "s")).skipped == 4


def test_another_fingerprint_is_refused_unless_a_new_run_id(spec_file, tmp_path):
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    before = _rows(tmp_path / "s")
    spec2 = _reseeded_spec(tmp_path)
    with pytest.raises(OrlError, match="fingerprint") as exc:
        run_sweep(spec2, ResultStore(tmp_path / "s"))
    assert spec.fingerprint in str(exc.value) and spec2.fingerprint in str(exc.value)
    pd.testing.assert_frame_equal(before, _rows(tmp_path / "s"))
    run_sweep(spec2, ResultStore(tmp_path / "s"), run_id="seed8")
    df = ResultStore(tmp_path / "s").read()
    assert set(df.run_id) == {"main", "seed8"}


def test_more_runs_later_only_adds_tasks(spec_file, tmp_path):
    spec = load_spec(spec_file)
    run_sweep(spec.with_runs(1), ResultStore(tmp_path / "s"))
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert (rep.skipped, rep.computed) == (4, 8)


def test_corrupt_file_is_a_one_line_error_and_nothing_is_lost(spec_file, tmp_path):
    spec = load_spec(spec_file).with_runs(1)
    run_sweep(spec, ResultStore(tmp_path / "s"))
    files = sorted((tmp_path / "s").rglob("*.parquet"))
    files[0].write_bytes(b"not parquet at all")
    with pytest.raises(OrlError, match="corrupt") as exc:
        run_sweep(spec, ResultStore(tmp_path / "s"))
    assert str(files[0]) in str(exc.value) and "\n" not in str(exc.value)
    assert all(f.exists() for f in files)
    res = CliRunner().invoke(
        app, ["run", str(spec_file), "--results", str(tmp_path / "s"), "--runs", "1", "--quiet"]
    )
    assert res.exit_code == 2 and "corrupt" in res.stderr
    files[0].unlink()
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert (rep.computed, rep.skipped) == (1, 3)


def test_unwritable_results_directory(spec_file, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a directory")
    res = CliRunner().invoke(
        app, ["run", str(spec_file), "--results", str(blocker / "s"), "--quiet"]
    )
    assert res.exit_code == 2
    assert "cannot write results" in res.stderr and "Traceback" not in res.output


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("runs = 3", "runs = 0"), "'runs'"),
        (("ns = [20, 40]", "ns = [20, -1]"), "'ns'"),
        (("ns = [20, 40]", "ns = 20"), "'ns'"),
        (('"Comp(2)"]', '"Comp(0)"]'), "M = 0"),
        (('"Comp(2)"]', '"Bogus"]'), "unknown method"),
        (("base_seed = 7", "base_seed = 7\ncolour = 1"), "unknown key"),
        (("base_seed = 7", "base_seed = 7\nn_folds = 3"), "set in the method's label, e.g."),
        (('"Comp(2)"]', '"Comp(CV, folds=1)"]'), "folds = 1 must be"),
        (("base_seed = 7", ""), "missing key"),
        (('metrics = ["kl", "value"]', 'metrics = ["accuracy"]'), "'metrics'"),
        (("runs = 3", "runs = 3\nobs_kind = 'photo'"), "'obs_kind'"),
        (("runs = 3", "runs = 3\nlayout = 'nowhere.txt'"), "not found"),
        (("runs = 3", "runs = [3"), "not valid TOML"),
        (('metrics = ["kl", "value"]', "metrics = 1"), "'metrics'"),
        (("runs = 3", "runs = 3\nlayout_seed = 'a'"), "'layout_seed'"),
        (("runs = 3", "runs = 3\nlayout_seed = 1.5"), "'layout_seed'"),
        (("runs = 3", "runs = 3\nlayout_seed = -1\nrandom_size = 7"), "'layout_seed'"),
        (("runs = 3", "runs = 3\ngamma = 'x'"), "'gamma'"),
        (("runs = 3", "runs = 3\nfail_slippery = 'x'"), "'fail_slippery'"),
        (("runs = 3", "runs = 3\nfail_normal = 'x'"), "'fail_normal'"),
        (("runs = 3", "runs = 3\nrandom_size = 7.5"), "'random_size'"),
        (("runs = 3", "runs = 3\nrandom_size = '7'"), "'random_size'"),
        (("runs = 3", "runs = 3\ndescription = 3"), "'description'"),
        # TOML booleans are Python ints: they must not pass as numbers
        (("runs = 3", "runs = true"), "'runs'"),
        (("base_seed = 7", "base_seed = true"), "'base_seed'"),
        (("ns = [20, 40]", "ns = [20, true]"), "'ns'"),
        (("runs = 3", "runs = 3\nlayout_seed = false"), "'layout_seed'"),
        (("runs = 3", "runs = 3\ngamma = false"), "'gamma'"),
        (("runs = 3", "runs = 3\nrandom_size = true"), "'random_size'"),
    ],
)
def test_spec_validation_errors(tmp_path, change, message):
    p = tmp_path / "bad.toml"
    p.write_text(FAST_SPEC.replace(*change))
    with pytest.raises(OrlError, match=message.replace("(", r"\(")) as exc:
        load_spec(p)
    assert str(p) in str(exc.value)
    res = CliRunner().invoke(app, ["run", str(p), "--results", str(tmp_path / "s")])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1
    assert not (tmp_path / "s").exists()


def test_cli_run_list_results_and_bad_backend(spec_file, tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["run", "--list"])
    assert res.exit_code == 0 and "paper-2d" in res.output and "fig3b" in res.output
    res = runner.invoke(
        app, ["run", str(spec_file), "--results", str(tmp_path / "s"), "--runs", "1", "--quiet"]
    )
    assert res.exit_code == 0, res.output
    assert "4 tasks computed" in res.stderr
    res = runner.invoke(app, ["results", str(tmp_path / "s"), "--json"])
    assert res.exit_code == 0 and '"done": 4' in res.output
    res = runner.invoke(
        app, ["run", str(spec_file), "--results", str(tmp_path / "s"), "--backend", "spark"]
    )
    assert res.exit_code == 2 and "unknown backend" in res.stderr
    res = runner.invoke(app, ["results", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "not a result store" in res.stderr


@pytest.mark.parametrize("option", [["--jobs", "0"], ["--backend", "spark"]])
def test_cli_run_bad_options_fail_before_any_progress_or_store(spec_file, tmp_path, option):
    args = ["run", str(spec_file), "--results", str(tmp_path / "s"), *option]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: ")
    assert res.stdout == ""  # no progress bar drawn
    assert not (tmp_path / "s").exists()


def test_cli_run_several_specs_in_one_command(spec_file, tmp_path):
    other = tmp_path / "tiny-b.toml"
    other.write_text(FAST_SPEC.replace('name = "tiny"', 'name = "tiny-b"'))
    store = tmp_path / "s"
    args = ["run", str(spec_file), str(other), "--results", str(store), "--runs", "1", "-q"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "tiny: 4 tasks computed" in res.stderr and "tiny-b: 4 tasks computed" in res.stderr
    one = tmp_path / "one"
    CliRunner().invoke(app, ["run", str(other), "--results", str(one), "--runs", "1", "-q"])
    pd.testing.assert_frame_equal(
        _rows(store).query("experiment == 'tiny-b'").reset_index(drop=True), _rows(one)
    )
    # a store problem of the second spec is found before the first one runs
    changed = tmp_path / "tiny-b2.toml"
    changed.write_text(other.read_text().replace("base_seed = 7", "base_seed = 8"))
    fresh = tmp_path / "fresh"
    res = CliRunner().invoke(app, ["run", str(spec_file), str(changed), "--results", str(fresh)])
    tiny_files = sorted((store / "tiny" / "main").glob("*.parquet"))
    res2 = CliRunner().invoke(app, ["run", str(spec_file), str(changed), "--results", str(store)])
    assert res.exit_code == 0 and res2.exit_code == 2 and "fingerprint" in res2.stderr
    assert sorted((store / "tiny" / "main").glob("*.parquet")) == tiny_files  # tiny never ran
    # a bad spec anywhere in the list stops before anything runs
    res = CliRunner().invoke(app, ["run", str(spec_file), "nope", "--results", str(tmp_path / "x")])
    assert res.exit_code == 2 and not (tmp_path / "x").exists()


def test_dask_missing_extra_says_how_to_install(spec_file, tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.startswith("dask"):
            raise ImportError("no dask")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(OrlError, match=r"pip install"):
        run_sweep(
            load_spec(spec_file).with_runs(1), ResultStore(tmp_path / "s"), jobs=2, backend="dask"
        )


def test_store_files_are_under_task_names(spec_file, tmp_path):
    run_sweep(load_spec(spec_file).with_runs(1), ResultStore(tmp_path / "s"))
    names = sorted(
        p.relative_to(tmp_path / "s").as_posix() for p in Path(tmp_path / "s").rglob("*.parquet")
    )
    assert names[0] == "tiny/main/d2-n20-r0.parquet" and len(names) == 4
    assert os.path.exists(tmp_path / "s" / "manifest.json")


# --- bad input found by the documentation pass ----------------------------------------------
def _invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_line_error(res, *needles):
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    assert res.stderr.startswith("error: ") and res.stderr.count("\n") == 1, res.stderr
    for needle in needles:
        assert str(needle) in res.stderr


@pytest.mark.parametrize("run_id", ["..", ".", ".hidden", "-x", "_x", "a/b", ""])
def test_run_id_must_start_with_a_letter_or_digit(spec_file, tmp_path, run_id):
    res = _invoke("run", spec_file, "--results", tmp_path / "s", f"--run-id={run_id}", "-q")
    _one_line_error(res, "run id", "letter or digit")
    assert not (tmp_path / "s").exists()
    assert not list(tmp_path.rglob("*.parquet"))


def _damage(path: Path, how: str) -> None:
    if how == "truncated":
        path.write_bytes(path.read_bytes()[:-200])
    elif how == "data pages":  # the footer stays valid; the first column chunk is garbage
        col = pq.read_metadata(path).row_group(0).column(0)
        data = bytearray(path.read_bytes())
        start = col.data_page_offset
        data[start : start + col.total_compressed_size] = b"\xab" * col.total_compressed_size
        path.write_bytes(bytes(data))
        pq.read_metadata(path)
    else:  # a SCHEMA column of another type
        table = pq.read_table(path)
        i = table.schema.get_field_index("kl")
        pq.write_table(table.set_column(i, "kl", table["kl"].cast(pa.string())), path)


@pytest.mark.parametrize("how", ["truncated", "data pages", "wrong type"])
def test_damaged_task_file_is_a_one_line_error_and_never_done(spec_file, tmp_path, how):
    store = tmp_path / "s"
    run_sweep(load_spec(spec_file).with_runs(1), ResultStore(store))
    files = sorted(store.rglob("*.parquet"))
    _damage(files[0], how)
    damaged = files[0].read_bytes()
    res = _invoke("run", spec_file, "--results", store, "--runs", "1", "-q")
    _one_line_error(res, files[0], "rerun 'orl run'")
    res = _invoke("report", store)
    _one_line_error(res, files[0], "move it away")
    res = _invoke("results", store, "--json")
    assert res.exit_code == 0 and "Traceback" not in res.output
    # orl results reads footers only: damaged data pages pass there (orl run catches them)
    if how != "data pages":
        assert json.loads(res.stdout)[0]["done"] == 3
        assert str(files[0]) in res.stderr and "warning" in res.stderr
    else:
        assert json.loads(res.stdout)[0]["done"] == 4
    res = _invoke("results", store, "--json", "--verify")  # reads the data too
    assert res.exit_code == 0 and json.loads(res.stdout)[0]["done"] == 3
    assert str(files[0]) in res.stderr and "warning" in res.stderr
    # nothing deleted or rewritten behind the user's back
    assert all(f.exists() for f in files) and files[0].read_bytes() == damaged
    files[0].unlink()
    rep = run_sweep(load_spec(spec_file).with_runs(1), ResultStore(store))
    assert (rep.computed, rep.skipped) == (1, 3)


def _edit_manifest(m: dict, how: str) -> None:
    entry = m["experiments"]["tiny/main"]
    if how == "version string":
        m["schema_version"] = "1"
    elif how == "experiments list":
        m["experiments"] = []
    elif how == "no fingerprint":
        del entry["fingerprint"]
    elif how == "runs string":
        entry["spec"]["runs"] = "3"
    elif how == "spec list":
        entry["spec"] = []
    else:  # a key that would point outside the store
        m["experiments"]["tiny/.."] = m["experiments"].pop("tiny/main")


@pytest.mark.parametrize(
    "how",
    ["version string", "experiments list", "no fingerprint", "runs string", "spec list", "key"],
)
def test_manifest_of_the_wrong_shape_is_a_one_line_error(spec_file, tmp_path, how):
    store = tmp_path / "s"
    run_sweep(load_spec(spec_file).with_runs(1), ResultStore(store))
    manifest = store / "manifest.json"
    m = json.loads(manifest.read_text())
    _edit_manifest(m, how)
    manifest.write_text(json.dumps(m))
    before = manifest.read_text()
    for args in (["run", spec_file, "--results", store, "-q"], ["results", store]):
        _one_line_error(_invoke(*args), manifest, "corrupt store manifest", "move it away")
    assert manifest.read_text() == before


def test_failed_manifest_write_leaves_no_temp_file(spec_file, tmp_path, monkeypatch):
    spec = load_spec(spec_file).with_runs(1)
    store = ResultStore(tmp_path / "s")
    store.open(spec)
    before = store.manifest_path.read_text()

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "replace", disk_full)  # after the temp file is written
    with pytest.raises(OrlError, match="cannot write results"):
        store.open(spec, run_id="other")
    assert not list((tmp_path / "s").glob(".*.tmp"))
    assert store.manifest_path.read_text() == before


def test_written_files_get_the_umask_permissions(spec_file, tmp_path, umask_027):
    run_sweep(load_spec(spec_file).with_runs(1), ResultStore(tmp_path / "s"))
    written = [tmp_path / "s" / "manifest.json", *(tmp_path / "s").rglob("*.parquet")]
    assert len(written) == 5
    for path in written:
        assert path.stat().st_mode & 0o777 == umask_027, path


SMALL_WORLD = "#######\n#.....#\n#.~~G.#\n#S....#\n#######\n"


def test_a_specs_world_is_read_once_until_its_file_changes(tmp_path):
    """Tasks share their spec's world (read and checked once per process); a world file
    edited in place, even to the same size at once, is read again."""
    import dataclasses

    (tmp_path / "small.txt").write_text(SMALL_WORLD)
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(FAST_SPEC + 'layout = "small.txt"\n')
    spec = load_spec(spec_path)
    world = spec.world()
    assert spec.world() is world and load_spec(spec_path).world() is world
    assert spec.with_runs(1).world() is world  # the same world keys: the same world
    assert dataclasses.replace(spec, gamma=0.9).world().gamma == 0.9
    assert world.layout[2] == "#.~~G.#"
    before = load_spec(spec_path).fingerprint
    (tmp_path / "small.txt").write_text(SMALL_WORLD.replace("#.~~G.#", "#..~G.#"))
    edited = spec.world()
    assert edited is not world and edited.layout[2] == "#..~G.#"
    assert edited.fingerprint != world.fingerprint
    assert load_spec(spec_path).fingerprint != before
    (tmp_path / "small.txt").unlink()
    with pytest.raises(OrlError, match="small"):  # load_world's own error, nothing kept
        spec.world()


def test_the_optimal_value_is_kept_per_world_and_truth():
    """optimal_value keeps each truth's optimum (planning.metrics): kept or computed afresh
    (model_value plans again), one number per truth."""
    from orl_cli.planning.metrics import model_value, optimal_value

    world = load_specs("paper-2d")[0].world()
    truth = world.true_outcome_probs
    assert optimal_value(world, truth=truth) == model_value(world, truth)
    stay = truth.copy()
    stay[:] = 0.0
    stay[:, :, 4] = 1.0  # every move stays: S never reaches G
    assert optimal_value(world, truth=stay) == model_value(world, stay)
    assert optimal_value(world, truth=stay) != optimal_value(world, truth=truth)


def test_offline_specs_load_without_the_online_agents():
    """``orl run`` of offline specs loads neither the online agents nor scipy.sparse, which
    they import (about 0.25 s of its start-up, issue 21)."""
    code = (
        "import sys; from orl_cli.experiments.specs import load_specs; "
        "[load_specs(n) for n in ('paper-2d', 'paper-10d', 'fig3a', 'fig3b')]; "
        "print(sorted(m for m in sys.modules if m.startswith(('orl_cli.online', 'scipy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
