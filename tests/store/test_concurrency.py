"""Several ``orl run`` processes on one store (issue 10, item 7), and signals at random points
(item 9): the manifest stays complete, every task is computed exactly once, the values equal
a single run's, and after SIGTERM or SIGKILL a resume gives the same store with no temporary
file and no process left behind."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from helpers import SAFETY_NET, alive, descendants, wait_for

from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_sweep, stable_columns
from orl_cli.store.results import ResultStore

SPEC = """name = "{name}"
obs_dims = [2]
ns = [20, 30]
runs = {runs}
methods = ["Single task", "Comp(1)", "Sim(fixed)"]
metrics = ["kl", "value"]
base_seed = {seed}
"""
pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc for processes")


def _spec(tmp_path, name, runs=3, seed=7):
    p = tmp_path / f"{name}.toml"
    p.write_text(SPEC.format(name=name, runs=runs, seed=seed))
    return p


def _orl(*args) -> list[str]:
    return [sys.executable, "-m", "orl_cli", "run", *map(str, args), "-q"]


def _rows(store, experiment=None):
    df = stable_columns(ResultStore(store).read(experiment))
    return df.reset_index(drop=True)


def _single_run(tmp_path, spec_file, runs=None):
    """The store a lone sweep writes, in-process."""
    out = tmp_path / f"single-{Path(spec_file).stem}"
    run_sweep(load_spec(spec_file).with_runs(runs), ResultStore(out))
    return out


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_several_runs_of_same_and_other_specs_on_one_store(tmp_path):
    a, b, c = (_spec(tmp_path, n, seed=s) for n, s in (("a", 7), ("b", 8), ("c", 9)))
    store = tmp_path / "s"
    cmds = [_orl(a, "--results", store) for _ in range(3)]  # three runs of the same spec
    cmds += [_orl(b, "--results", store, "--jobs", "2"), _orl(c, "--results", store)]
    cmds += [_orl(a, b, "--results", store)]  # and one of two specs in a row
    procs = [subprocess.Popen(c, stderr=subprocess.PIPE, text=True) for c in cmds]
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0] * len(procs), errs
    manifest = json.loads((store / "manifest.json").read_text())
    assert sorted(manifest["experiments"]) == ["a/main", "b/main", "c/main"]  # none lost
    computed = {"a": 0, "b": 0, "c": 0}
    for err in errs:
        for name, k in re.findall(r"^(\w+): (\d+) tasks computed", err, re.M):
            computed[name] += int(k)
    assert computed == {"a": 6, "b": 6, "c": 6}, errs  # every task computed exactly once
    for name, spec_file in (("a", a), ("b", b), ("c", c)):
        files = sorted(p.name for p in (store / name / "main").iterdir())
        assert files == sorted(f"d2-n{n}-r{r}.parquet" for n in (20, 30) for r in range(3))
        pd.testing.assert_frame_equal(_rows(store, name), _rows(_single_run(tmp_path, spec_file)))
    assert not list(store.rglob("*.tmp"))


def test_a_second_run_of_a_spec_waits_for_the_first_ones_tasks(tmp_path):
    """Started together, two runs split the tasks; each reports the other's share."""
    a = _spec(tmp_path, "a", runs=4)
    store = tmp_path / "s"
    procs = [subprocess.Popen(_orl(a, "--results", store), stderr=subprocess.PIPE, text=True)]
    wait_for((store / "manifest.json").exists, procs[0], what="the first run opening the store")
    procs.append(subprocess.Popen(_orl(a, "--results", store), stderr=subprocess.PIPE, text=True))
    errs = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    computed = [int(re.search(r"(\d+) tasks computed", e).group(1)) for e in errs]
    assert sum(computed) == 8, errs  # each task once, by one of them; both end complete
    pd.testing.assert_frame_equal(_rows(store), _rows(_single_run(tmp_path, a)))


# --- signals ----------------------------------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
# seed 1: the same paths at other random points, > 30 s each under load (make test-slow)
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow)])
def test_signal_at_a_random_point_then_resume(tmp_path, sig, seed):
    rng = random.Random(f"{sig}-{seed}")
    a = _spec(tmp_path, "a", runs=4)
    store = tmp_path / "s"
    cmd = _orl(a, "--results", store, "--jobs", "2")
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    wait_for_files = rng.randint(0, 4)  # finished task files before the signal, then a little
    kids = set()

    def opened_and_stored() -> bool:  # the sweep has opened the store and stored enough
        kids.update(descendants(proc.pid))
        return (store / "manifest.json").exists() and (
            len(list(store.glob("a/main/*.parquet"))) >= wait_for_files
        )

    wait_for(opened_and_stored, proc, what="the sweep storing its tasks")
    time.sleep(rng.uniform(0, 0.5))  # the random point: any outcome below is a pass
    kids |= descendants(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=SAFETY_NET)
    if sig == signal.SIGTERM:
        # 0: it finished before the signal; -15: the signal came during the interpreter's own
        # clean-up after the sweep had ended (Python gives SIGTERM back its default action
        # there), which the report line before it shows
        finished = "tasks computed" in err and "interrupted" not in err
        assert proc.returncode in (0, 143) or (finished and proc.returncode == -15), err
        if proc.returncode == 143:
            assert "run the same command again to resume" in err and "Traceback" not in err
    else:
        assert proc.returncode == -signal.SIGKILL
    # workers end with their parent (PR_SET_PDEATHSIG, else a poll every 0.1 s); then loky's
    # tracker removes the folders
    wait_for(lambda: not any(alive(k) for k in kids), what="the workers ending")
    assert not [k for k in kids if alive(k)], "orphan processes"
    shm = Path("/dev/shm")
    folders = f"joblib_memmapping_folder_{proc.pid}_*"
    wait_for(lambda: not list(shm.glob(folders)), what="loky removing its folders")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert not list(store.rglob("*.tmp"))
    files = sorted(p.name for p in (store / "a" / "main").iterdir())
    assert files == sorted(f"d2-n{n}-r{r}.parquet" for n in (20, 30) for r in range(4))
    pd.testing.assert_frame_equal(_rows(store), _rows(_single_run(tmp_path, a)))
    assert os.path.exists(store / "manifest.json")


def test_ctrl_c_on_the_dask_backend_prints_one_message(tmp_path):
    """Ctrl-C reaches the whole process group (orl, the nannies' workers): one line, 130."""
    pytest.importorskip("dask.distributed")
    a = _spec(tmp_path, "a", runs=4)
    store = tmp_path / "s"
    cmd = _orl(a, "--results", store, "--backend", "dask", "--jobs", "2")
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for(lambda: len(list(store.glob("a/main/*.parquet"))) >= 2, proc, what="2 tasks stored")
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
    _, err = proc.communicate(timeout=SAFETY_NET)
    if proc.returncode == 0:  # finished first: nothing to check
        return
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    # one message; a sweep that finished just before the signal (caught while the shared
    # cluster closes) has its summary line above it
    lines = err.strip().splitlines()
    assert lines[-1].startswith("interrupted:") and "resume" in lines[-1], err
    assert all(" tasks computed, " in line for line in lines[:-1]), err
