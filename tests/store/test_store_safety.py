"""The result store's security and fault handling (issue 10, items 8 and 10-15): symlinks out
of the store, terminal escapes in stored text, copied task files, durable writes, temporary
files of dead and live writers, all-or-nothing datasets, the dask cluster's sockets."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pyarrow.parquet as pq
import pytest
from helpers import SMALL
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.datasets import dataset as datasets
from orl_cli.datasets.dataset import load_dataset, sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_sweep
from orl_cli.store.results import ResultStore
from orl_cli.utils.atomic import write_text_atomic
from orl_cli.world.worlds import World

runner = CliRunner()
SPEC = """name = "tiny"
obs_dims = [2]
ns = [20]
runs = 2
methods = ["Single task", "Comp(1)"]
metrics = ["kl"]
base_seed = 7
"""
ESC = "\x1b]0;pwned\x07\x1b[31m"


@pytest.fixture
def spec(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(SPEC)
    return load_spec(p)


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


# --- 12: symbolic links out of the store ------------------------------------------------------
@pytest.mark.parametrize("level", ["experiment", "run id"])
def test_a_store_directory_linking_outside_is_refused(tmp_path, spec, level):
    store, outside = tmp_path / "s", tmp_path / "outside"
    outside.mkdir()
    if level == "experiment":
        store.mkdir()
        (store / "tiny").symlink_to(outside)
    else:
        (store / "tiny").mkdir(parents=True)
        (store / "tiny" / "main").symlink_to(outside)
    (outside / ".d2-n20-r0.parquet.x.tmp").write_text("someone else's")  # not to be deleted
    res = _run("run", spec.source, "--results", store, "-q")
    assert res.exit_code == 2 and "symbolic link that leads out of the result store" in res.stderr
    assert sorted(p.name for p in outside.iterdir()) == [".d2-n20-r0.parquet.x.tmp"]
    assert not (store / "manifest.json").exists()


def test_links_inside_the_store_and_a_linked_root_are_fine(tmp_path, spec):
    real = tmp_path / "real"
    (real / "elsewhere").mkdir(parents=True)
    (real / "tiny").symlink_to(real / "elsewhere")
    (tmp_path / "alias").symlink_to(real)  # the root itself may be a link
    assert _run("run", spec.source, "--results", tmp_path / "alias", "-q").exit_code == 0
    assert len(list((real / "elsewhere" / "main").glob("*.parquet"))) == 2


def test_a_task_file_linking_outside_is_refused_by_every_reader(tmp_path, spec):
    store = tmp_path / "s"
    run_sweep(spec, ResultStore(store))
    victim = store / "tiny" / "main" / "d2-n20-r1.parquet"
    outside = tmp_path / "outside.parquet"
    victim.rename(outside)
    victim.symlink_to(outside)
    for args in (["run", spec.source, "--results", store], ["report", store]):
        res = _run(*args)
        assert res.exit_code == 2 and "leads out of the result store" in res.stderr, res.output


def test_the_lock_file_is_never_a_followed_link(tmp_path, spec):
    store = tmp_path / "s"
    store.mkdir()
    (store / ".orl.lock").symlink_to(tmp_path / "elsewhere")
    res = _run("run", spec.source, "--results", store, "-q")
    assert res.exit_code == 2 and ".orl.lock is a symbolic link" in res.stderr
    assert not (tmp_path / "elsewhere").exists()


# --- 13: terminal escapes and markup from files -----------------------------------------------
def _forge_method(store, name):
    """Rewrite every task file (and the manifest) with a hostile method name."""
    for f in store.rglob("d*.parquet"):
        t = pq.read_table(f)
        methods = [name if m == "Comp(1)" else m for m in t.column("method").to_pylist()]
        i = t.schema.get_field_index("method")
        pq.write_table(t.set_column(i, "method", [methods]), f)
    m = json.loads((store / "manifest.json").read_text())
    m["experiments"]["tiny/main"]["spec"]["methods"] = [name, "Single task"]
    (store / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize("fmt", ["terminal", "md", "latex"])
def test_report_and_results_print_stored_text_plainly(tmp_path, spec, fmt):
    store = tmp_path / "s"
    run_sweep(spec, ResultStore(store))
    _forge_method(store, f"{ESC}[bold red]Evil[/bold red]\x9b2J")
    for args in (["report", store, "--no-paper", "--format", fmt], ["results", store]):
        res = _run(*args)
        assert res.exit_code == 0, res.output
        assert not any(ch in res.output for ch in "\x1b\x07\x9b"), repr(res.output)
        assert "[bold red]Evil[/bold red]" in res.output.replace("\\", "")  # shown, not applied


def test_error_messages_print_file_text_plainly(tmp_path, spec):
    store = tmp_path / "s"
    run_sweep(spec, ResultStore(store))
    f = store / "tiny" / "main" / "d2-n20-r0.parquet"
    t = pq.read_table(f)
    i = t.schema.get_field_index("spec_fingerprint")
    pq.write_table(t.set_column(i, "spec_fingerprint", [[ESC + "[red]x"] * t.num_rows]), f)
    res = _run("run", spec.source, "--results", store)
    assert res.exit_code == 2 and "holds results of spec fingerprint" in res.stderr
    assert "\x1b" not in res.stderr and "\x07" not in res.stderr and "[red]x" in res.stderr


# --- 14: a task file must be the file of its task ---------------------------------------------
@pytest.mark.parametrize(
    "copy_to",
    ["tiny/main/d2-n20-r5.parquet", "tiny/other/d2-n20-r0.parquet", "b/main/d2-n20-r0.parquet"],
)
def test_a_copied_task_file_is_refused(tmp_path, spec, copy_to):
    store = tmp_path / "s"
    run_sweep(spec, ResultStore(store))
    dest = store / copy_to
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_bytes((store / "tiny/main/d2-n20-r0.parquet").read_bytes())
    res = _run("report", store, "--no-paper")
    assert res.exit_code == 2 and "not the file of its task" in res.stderr, res.output
    with pytest.raises(OrlError, match="not the file of its task"):
        ResultStore(store).read()
    res = _run("results", store, "--verify", "--json")
    if copy_to.startswith("tiny/main"):  # in the manifest: listed as unusable, not done
        row = json.loads(res.stdout)[0]
        assert row["done"] == 2 and "not the file of its task" in row["unusable"][0]


def test_a_copied_task_file_is_not_taken_as_done(tmp_path, spec):
    store = tmp_path / "s"
    run_sweep(spec.with_runs(1), ResultStore(store))
    d = store / "tiny" / "main"
    (d / "d2-n20-r1.parquet").write_bytes((d / "d2-n20-r0.parquet").read_bytes())
    with pytest.raises(OrlError, match="not the file of its task"):
        run_sweep(spec, ResultStore(store))


# --- 11: durability ---------------------------------------------------------------------------
def test_files_are_fsynced_before_they_replace_the_real_name(tmp_path, monkeypatch):
    table = pq.read_table(_a_parquet(tmp_path))
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(
        os, "fsync", lambda fd: calls.append(("fsync", _what(fd))) or real_fsync(fd)
    )
    monkeypatch.setattr(
        os, "replace", lambda a, b: calls.append(("replace", str(b))) or real_replace(a, b)
    )
    target = tmp_path / "f.txt"
    write_text_atomic(target, "x")
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"]
    assert calls[0][1] == "file" and calls[2][1] == "dir"
    calls.clear()
    datasets.write_parquet_atomic(table, tmp_path / "g", "x")
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"]
    calls.clear()  # made in memory (a store's task files): the same bytes, the same order
    datasets.write_parquet_atomic(table, tmp_path / "h", "x", in_memory=True)
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"] and calls[0][1] == "file"
    assert (tmp_path / "h").read_bytes() == (tmp_path / "g").read_bytes()
    assert not list(tmp_path.glob(".*.tmp"))


def _what(fd):
    import stat

    return "dir" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file"


def _a_parquet(tmp_path):
    d = save_dataset(sample_dataset(World(SMALL), 5, 0), tmp_path / "ds")
    return d / "transitions.parquet"


# --- 7, 8: temporary files of dead and of live writers ----------------------------------------
def test_a_dead_writers_temps_are_removed_a_live_writers_kept(tmp_path, spec):
    store = ResultStore(tmp_path / "s")
    store.open(spec)
    d = store.task_dir("tiny", "main")
    dead = d / ".d2-n20-r0.parquet.dead.tmp"
    live = d / ".d2-n20-r1.parquet.live.tmp"
    other = d / ".notes.txt.x.tmp"  # not a task's: not orl's to judge
    manifest_tmp = store.root / ".manifest.json.abcd.tmp"  # SIGKILL during a manifest write
    for f in (dead, live, other, manifest_tmp):
        f.write_text("partial")
    holder = _hold_claim(store.root, "tiny", "main", (2, 20, 1))
    try:
        store.open(spec)
        assert not dead.exists() and not manifest_tmp.exists()
        assert live.exists() and other.exists()
    finally:
        holder.kill()
        holder.wait()
    store.open(spec)
    assert not live.exists() and other.exists()


def _hold_claim(root, experiment, run_id, key):
    """Another process holding a task's claim (as a live writer does) until killed."""
    code = textwrap.dedent(
        f"""
        import sys, time
        from orl_cli.store.locking import acquire, task_offset
        assert acquire({str(root)!r}, task_offset({experiment!r}, {run_id!r}, {key!r}), False)
        print("held", flush=True)
        time.sleep(600)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_task_claimed_by_another_process_is_waited_for_then_taken_over(tmp_path, spec):
    """The claim's holder dies without writing: this sweep computes the task itself."""
    store = ResultStore(tmp_path / "s")
    store.root.mkdir()
    holder = _hold_claim(store.root, "tiny", "main", (2, 20, 0))
    seen = []
    import threading

    threading.Timer(1.0, holder.kill).start()  # dies while this sweep waits for it
    rep = run_sweep(spec, store, on_task=seen.append)
    holder.wait()
    assert rep.computed == 2 and rep.by_others == 0 and sorted(seen) == [(2, 20, 0), (2, 20, 1)]


# --- 10: datasets all or nothing --------------------------------------------------------------
def test_dataset_written_in_one_rename_when_new(tmp_path, monkeypatch):
    ds = sample_dataset(World(SMALL), 10, 0)
    out = tmp_path / "new"
    real = os.replace
    moves = []
    monkeypatch.setattr(os, "replace", lambda a, b: moves.append(str(b)) or real(a, b))
    save_dataset(ds, out)
    assert str(out) in moves  # the staged directory became out in one rename
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new"]  # no stage left
    load_dataset(out)


def test_interrupted_overwrite_leaves_a_dataset_that_is_refused_not_a_mix(tmp_path, monkeypatch):
    old = sample_dataset(World(SMALL), 10, 0)
    new = sample_dataset(World(SMALL), 25, 1)
    out = save_dataset(old, tmp_path / "d")
    (out / "notes.txt").write_text("the user's")  # other files in the directory are kept
    real = os.replace
    count = {"n": 0}

    def full_disk(a, b):
        # the moves of staged files into out (not the writes inside the stage within it)
        if os.path.dirname(str(b)) == str(out) and not os.path.basename(str(b)).startswith("."):
            count["n"] += 1
            if count["n"] == 2:
                raise OSError(28, "No space left on device")
        return real(a, b)

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OrlError, match="No space left on device"):
        save_dataset(new, out)
    monkeypatch.setattr(os, "replace", real)
    with pytest.raises(OrlError, match="belongs to another dataset than world.json"):
        load_dataset(out)
    assert (out / "notes.txt").read_text() == "the user's"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # stage removed
    save_dataset(new, out)  # writing again repairs it
    assert load_dataset(out).n == 25


def test_files_of_two_datasets_are_refused_together(tmp_path):
    a = save_dataset(sample_dataset(World(SMALL), 10, 0), tmp_path / "a")
    b = save_dataset(sample_dataset(World(SMALL), 10, 1), tmp_path / "b")
    (a / "observations.parquet").write_bytes((b / "observations.parquet").read_bytes())
    res = _run("fit", a, "--out", tmp_path / "m.parquet")
    assert res.exit_code == 2 and "observations.parquet belongs to another dataset" in res.stderr
    assert not (tmp_path / "m.parquet").exists()


def test_a_hand_made_file_without_id_is_still_taken(tmp_path):
    import pandas as pd

    a = save_dataset(sample_dataset(World(SMALL), 10, 0), tmp_path / "a")
    obs = pd.read_parquet(a / "observations.parquet")
    obs.to_parquet(a / "observations.parquet", index=False)  # pandas: no orl metadata kept?
    t = pq.read_table(a / "observations.parquet")
    meta = {k: v for k, v in (t.schema.metadata or {}).items() if k != b"orl.dataset_id"}
    pq.write_table(t.replace_schema_metadata(meta), a / "observations.parquet")
    assert load_dataset(a).n == 10


def test_stale_files_of_the_old_dataset_are_removed(tmp_path):
    """A truth.parquet of the old dataset would judge the new one against a wrong truth."""
    out = save_dataset(sample_dataset(World(SMALL), 10, 0), tmp_path / "d")
    (out / "truth.parquet").write_bytes((out / "regions.parquet").read_bytes())
    (out / "notes.txt").write_text("kept")
    save_dataset(sample_dataset(World(SMALL), 12, 1), out)
    assert not (out / "truth.parquet").exists() and load_dataset(out).n == 12
    assert (out / "notes.txt").exists()


def test_a_truth_file_of_another_dataset_is_refused(tmp_path):
    a = save_dataset(sample_dataset(World(SMALL), 10, 0), tmp_path / "a")
    b = save_dataset(sample_dataset(World(SMALL), 10, 1), tmp_path / "b")
    (a / "truth.parquet").write_bytes((b / "regions.parquet").read_bytes())  # b's id
    with pytest.raises(OrlError, match="truth.parquet belongs to another dataset"):
        load_dataset(a)


# --- 15: the dask local cluster ---------------------------------------------------------------
def test_dask_local_cluster_has_no_dashboard_and_listens_on_localhost_only():
    distributed = pytest.importorskip("dask.distributed")
    import urllib.error
    import urllib.request

    from orl_cli.experiments.cluster import local_cluster

    with local_cluster(distributed.LocalCluster, 1) as cluster:
        sched = cluster.scheduler  # its HTTP server (always started) serves no route at all
        assert sched.address.startswith("tcp://127.0.0.1:")
        for w in cluster.scheduler_info["workers"]:
            assert w.startswith("tcp://127.0.0.1:")
        port = sched.http_server._sockets[next(iter(sched.http_server._sockets))].getsockname()[1]
        for route in ("/status", "/info/main/workers.html", "/health", "/json/identity.json"):
            with pytest.raises(urllib.error.HTTPError) as info:
                urllib.request.urlopen(f"http://127.0.0.1:{port}{route}", timeout=60)
            assert info.value.code == 404
            info.value.close()  # else its socket's ResourceWarning lands in a later test's rows
