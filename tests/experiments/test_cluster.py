"""One dask cluster per invocation (issue 11, item 5): every spec of ``orl run`` shares it, it
starts only when there is work, grows up to --jobs, closes once (also after Ctrl-C), and an
external ``dask scheduler`` + ``dask worker`` pair gives the same store as loky."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from helpers import SAFETY_NET, alive, command_line, descendants, wait_for
from typer.testing import CliRunner

import orl_cli.cli.sweeps as cli_sweeps
import orl_cli.experiments.cluster as cluster_module
from orl_cli.cli.app import app
from orl_cli.experiments.cluster import DaskCluster
from orl_cli.experiments.sweep import stable_columns
from orl_cli.store.results import ResultStore
from orl_cli.store.taskfiles import ONLINE_FILES, ONLINE_TIMING_COLUMNS

distributed = pytest.importorskip("dask.distributed")

OFFLINE = """name = "{name}"
obs_dims = [2]
ns = {ns}
runs = {runs}
methods = ["Single task", "Comp(1)", "Sim(fixed)"]
base_seed = {seed}
"""
ONLINE = """kind = "online"
name = "on"
obs_dims = [2]
runs = 1
methods = ["Single task", "Comp(1)"]
strategies = ["optimistic"]
steps = 100
refit_every = 50
checkpoint_every = 50
base_seed = 5
"""


def _specs(tmp_path) -> list[str]:
    """One task, then four, then an online spec's two: the cluster starts with one worker."""
    files = {
        "a": OFFLINE.format(name="a", ns=[20], runs=1, seed=3),
        "b": OFFLINE.format(name="b", ns=[20, 30], runs=2, seed=4),
        "on": ONLINE,
    }
    for name, text in files.items():
        (tmp_path / f"{name}.toml").write_text(text)
    return [str(tmp_path / f"{name}.toml") for name in files]


def _rows(store) -> tuple[pd.DataFrame, pd.DataFrame]:
    s = ResultStore(store)
    online = s.read(kind=ONLINE_FILES).drop(columns=list(ONLINE_TIMING_COLUMNS))
    return stable_columns(s.read()).reset_index(drop=True), online.reset_index(drop=True)


def _run(*args):
    return CliRunner().invoke(app, ["run", *map(str, args), "-q"])


@pytest.fixture
def started(monkeypatch) -> list:
    """Every local cluster orl starts, with the sizes it was scaled to."""
    clusters = []
    real = cluster_module.local_cluster

    def spy(LocalCluster, workers):
        c = real(LocalCluster, workers)
        c.sizes = [workers]
        scale = c.scale
        c.scale = lambda n, **kw: (c.sizes.append(n), scale(n, **kw))[1]
        clusters.append(c)
        return c

    monkeypatch.setattr(cluster_module, "local_cluster", spy)
    return clusters


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_one_local_cluster_serves_every_spec_and_gives_loky_numbers(tmp_path, started):
    specs = _specs(tmp_path)
    res = _run(*specs, "--results", tmp_path / "loky", "--jobs", "1")
    assert res.exit_code == 0, res.output
    res = _run(*specs, "--results", tmp_path / "dask", "--backend", "dask", "--jobs", "2")
    assert res.exit_code == 0, res.output
    assert len(started) == 1  # not one per spec
    assert [n for n in started[0].sizes if n] == [1, 2]  # 1 for a's one task, 2 for b (0: close)
    assert started[0].status.name == "closed"
    for loky, dask in zip(_rows(tmp_path / "loky"), _rows(tmp_path / "dask"), strict=True):
        assert len(dask)
        pd.testing.assert_frame_equal(loky, dask)
    # a fully resumed store starts no cluster at all
    res = _run(*specs, "--results", tmp_path / "dask", "--backend", "dask", "--jobs", "2")
    assert res.exit_code == 0 and "0 tasks computed" in res.output
    assert len(started) == 1


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_the_cluster_is_closed_after_ctrl_c(tmp_path, started, monkeypatch):
    def interrupt(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_sweeps, "tick", interrupt)  # Ctrl-C as the first task is stored
    specs = _specs(tmp_path)
    res = _run(*specs, "--results", tmp_path / "s", "--backend", "dask", "--jobs", "2")
    assert res.exit_code == 130 and "resume" in res.output
    assert len(started) == 1 and started[0].status.name == "closed"
    assert len(list((tmp_path / "s").rglob("*.parquet"))) == 1  # the one finished task


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc for processes")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_signal_while_the_local_cluster_starts_prints_one_line(tmp_path, sig):
    """Ctrl-C (to the process group, as a terminal sends it) or SIGTERM (to orl alone) while
    the local cluster's worker processes are still importing (issue 22): one 'interrupted:'
    line, 130 or 143, nothing half-written, no process left. Before, a worker's
    KeyboardInterrupt traceback, a nanny's 'Task exception was never retrieved', a worker's
    EOFError or the resource tracker's leaked-semaphore warnings followed the line."""
    spec = tmp_path / "a.toml"
    spec.write_text(OFFLINE.format(name="a", ns=[20, 30], runs=4, seed=3))
    store = tmp_path / "s"
    cmd = [sys.executable, "-m", "orl_cli", "run", str(spec), "--results", str(store), "-q"]
    cmd += ["--backend", "dask", "--jobs", "2"]
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own group, for the Ctrl-C of a terminal
    )  # fmt: skip
    kids: set = set()

    def a_worker_importing() -> bool:  # spawned, half-way through importing distributed
        kids.update(descendants(proc.pid))
        return any("spawn_main" in command_line(k) and _maps(k, "psutil") for k in kids)

    try:
        assert wait_for(a_worker_importing, proc, what="a dask worker process importing")
        if sig == signal.SIGINT:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=SAFETY_NET)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + sig, err
    assert err.startswith("interrupted: 0/8 tasks of a") and err.count("\n") == 1, err
    manifest = store / "manifest.json"
    assert not manifest.exists() or "a/main" in json.loads(manifest.read_text())["experiments"]
    assert not list(store.rglob("*.tmp")) and not list(store.rglob("*.parquet"))
    wait_for(lambda: not any(alive(k) for k in kids), what="the cluster's processes ending")


def _maps(identity, name: str) -> bool:
    """The process has a file of ``name`` mapped (psutil's C extension, one that distributed
    always imports, about a third of the way through its imports)."""
    try:
        return name in Path(f"/proc/{identity[0]}/maps").read_text()
    except OSError:
        return False


def test_an_unused_cluster_starts_nothing_and_closes_twice_quietly():
    with DaskCluster(jobs=2) as c:
        assert list(c.map(print, None, [])) == []
        assert not c.started
    c.close()


def _free_scheduler(tmp_path) -> tuple[subprocess.Popen, str]:
    """``dask scheduler`` on a free port of 127.0.0.1 (it writes the one it took)."""
    info = tmp_path / "scheduler.json"
    proc = _dask(tmp_path, "scheduler", "--host", "127.0.0.1", "--port", "0")

    def address():  # the scheduler writes its file in place: it may exist and still be empty
        try:
            return json.loads(info.read_text()).get("address")
        except (OSError, ValueError):
            return None

    assert wait_for(address, proc, what="dask scheduler writing its address"), "it exited"
    return proc, address()


def _dask(tmp_path, command, *args) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    if not exe.exists():
        pytest.skip("no dask command beside this Python")
    extra = ["--scheduler-file", str(tmp_path / "scheduler.json")] if command == "scheduler" else []
    return subprocess.Popen(
        [str(exe), command, *args, "--no-dashboard", *extra],
        cwd=tmp_path,  # the workers' scratch space, apart from the store
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own group: the worker's nanny processes end with it
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_external_scheduler_and_workers_give_the_loky_store(tmp_path):
    specs = _specs(tmp_path)[:2]
    scheduler, address = _free_scheduler(tmp_path)
    worker = None
    try:
        worker = _dask(
            tmp_path, "worker", address, "--nworkers", "2", "--nthreads", "1",
            "--host", "127.0.0.1",
        )  # fmt: skip
        store = tmp_path / "ext"
        cmd = [sys.executable, "-m", "orl_cli", "run", *specs, "--results", str(store), "-q"]
        cmd += ["--backend", "dask", "--scheduler", address]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=SAFETY_NET)
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=SAFETY_NET)
        assert again.returncode == 0 and again.stderr.count("0 tasks computed") == 2
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                _stop(proc)
    assert _run(*specs, "--results", tmp_path / "loky", "--jobs", "2").exit_code == 0
    ext, loky = (stable_columns(ResultStore(s).read()) for s in (store, tmp_path / "loky"))
    assert len(ext) == (1 + 4) * 3
    pd.testing.assert_frame_equal(loky, ext)


def test_rows_computed_with_another_orl_or_world_are_not_stored(tmp_path, monkeypatch):
    import orl_cli.experiments.sweep as sweep
    from orl_cli.errors import OrlError
    from orl_cli.experiments.specs import load_spec

    real = sweep.run_task

    def elsewhere(spec, key, methods=None):  # a worker with other files at the spec's paths
        return [{**row, "spec_fingerprint": "0123abcd"} for row in real(spec, key, methods)]

    monkeypatch.setattr(sweep, "run_task", elsewhere)
    spec = load_spec(_specs(tmp_path)[1])
    with pytest.raises(OrlError, match=r"fingerprint 0123abcd.*same orl on every worker"):
        sweep.run_sweep(spec, ResultStore(tmp_path / "s"))
    assert not list((tmp_path / "s").rglob("*.parquet"))


def test_workers_added_to_a_grown_cluster_serve_no_http_either():
    import urllib.error
    import urllib.request

    with DaskCluster(jobs=2) as c:
        c.connect(1).wait_for_workers(1, timeout=SAFETY_NET)
        client = c.connect(5)  # grown to 2 workers
        client.wait_for_workers(2, timeout=SAFETY_NET)
        workers = client.scheduler_info()["workers"]
        assert len(workers) == 2
        for address, w in workers.items():
            assert address.startswith("tcp://127.0.0.1:")
            port = w["services"]["dashboard"]  # the HTTP server every worker starts
            with pytest.raises(urllib.error.HTTPError) as info:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=60)
            info.value.close()
            assert info.value.code == 404


def test_a_task_the_cluster_lost_is_a_one_line_error():
    from orl_cli.errors import OrlError
    from orl_cli.experiments.cluster import _result

    with DaskCluster(jobs=1) as c:
        client = c.connect(1)
        fut = client.submit(time.sleep, 1, pure=False)  # runs on, unseen, once cancelled
        client.cancel(fut)
        with pytest.raises(OrlError, match=r"lost a task .*run the same command again") as info:
            _result(fut)
        assert "\n" not in str(info.value)
        with pytest.raises(ZeroDivisionError):  # a task's own error stays itself
            _result(client.submit(divmod, 1, 0, pure=False))


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_losing_the_external_scheduler_mid_sweep_keeps_the_finished_tasks(tmp_path):
    spec = tmp_path / "many.toml"
    spec.write_text(OFFLINE.format(name="many", ns=[20, 30], runs=10, seed=3))
    scheduler, address = _free_scheduler(tmp_path)
    worker = _dask(tmp_path, "worker", address, "--nworkers", "1", "--nthreads", "1")
    store = tmp_path / "s"
    cmd = [sys.executable, "-m", "orl_cli", "run", str(spec), "--results", str(store), "-q"]
    proc = subprocess.Popen(
        cmd + ["--backend", "dask", "--scheduler", address], stderr=subprocess.PIPE, text=True
    )
    try:
        wait_for(lambda: len(list(store.rglob("*.parquet"))) >= 2, proc, what="2 tasks stored")
        _stop(scheduler)
        _, err = proc.communicate(timeout=SAFETY_NET)
    finally:
        _stop(worker)
        _stop(scheduler)
    done = len(list(store.rglob("*.parquet")))
    if proc.returncode == 0:  # finished before the scheduler went: nothing to check
        assert done == 20
    else:
        assert proc.returncode == 2, err
        assert err.startswith("error: the dask cluster lost a task") and err.count("\n") == 1
        assert "Traceback" not in err
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=SAFETY_NET)  # on loky
    assert res.returncode == 0 and f"{done} already stored" in res.stderr
