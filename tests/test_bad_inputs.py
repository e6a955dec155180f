"""Every bad input is a clean error (issue 10, classes 1-6): exit status 2, one line on
stderr starting 'error:', no traceback, and nothing written (the directory the test works in
is the same before and after). One test per class, each over many cases; hypothesis where a
class is a range.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from helpers import SMALL
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.utils.limits import MEMORY_ENV, SEED_MAX, max_jobs
from orl_cli.world.worlds import World

runner = CliRunner()
SEED_RULE = f"a seed must be a whole number from 0 to {SEED_MAX}"
SPEC = """name = "tiny"
obs_dims = [2]
ns = [20]
runs = 1
methods = ["Single task"]
metrics = ["kl"]
base_seed = 7
"""
SECRET = "root:x:0:0:SECRET-TOKEN-42:/root:/bin/bash\n"


def snapshot(root) -> dict:
    """Every path under root with its size and mtime: equal before and after = nothing written."""
    return {
        str(p.relative_to(root)): (p.is_dir(), p.lstat().st_size, p.lstat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
    }


def check_clean_error(tmp, args, fragment=None, absent=()):
    """Run orl; assert the clean one-line error and that nothing changed under tmp."""
    before = snapshot(tmp)
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 2, (args, res.stdout, res.stderr, res.exception)
    assert isinstance(res.exception, SystemExit), res.exception  # not an uncaught exception
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, res.stderr)
    assert "Traceback" not in res.output
    assert res.stdout == ""
    if fragment:
        assert fragment in lines[0], (fragment, lines[0])
    for text in absent:
        assert text not in res.output, (text, res.output)
    assert snapshot(tmp) == before, f"{args} wrote or changed files"
    return lines[0]


def _spec(tmp, text=SPEC, name="spec.toml"):
    path = tmp / "in" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return path


def _spec_with(tmp, **changes):
    lines = [ln for ln in SPEC.splitlines() if ln.split(" =")[0] not in changes]
    lines += [f"{k} = {v}" for k, v in changes.items()]
    return _spec(tmp, "\n".join(lines) + "\n")


def _dataset(tmp, n=30, name="ds"):
    return save_dataset(sample_dataset(World(SMALL), n, 0), tmp / "in" / name)


def _store(tmp):
    """A finished little store to read (run once, in the fixture's setup)."""
    s = tmp / "in" / "store"
    res = runner.invoke(app, ["run", str(_spec(tmp)), "--results", str(s), "-q"])
    assert res.exit_code == 0, res.output
    return s


# --- class 1: seeds ---------------------------------------------------------------------------
SEED_CASES = {
    "world random -1": lambda t: ["world", "random", "--seed", "-1"],
    "world random 2**32": lambda t: ["world", "random", "--seed", str(2**32)],
    "world show layout seed": lambda t: [
        "world",
        "show",
        "--random-size",
        "7",
        "--layout-seed",
        "-3",
    ],
    "data seed": lambda t: ["data", "--out", t / "out", "--seed", "-1"],
    "data huge seed": lambda t: ["data", "--out", t / "out", "--seed", str(10**30)],
    "data layout seed": lambda t: [
        "data",
        "--out",
        t / "out",
        "--random-size",
        "7",
        "--layout-seed",
        str(2**40),
    ],
    "fit seed": lambda t: ["fit", _dataset(t), "--seed", "-1", "--out", t / "m.parquet"],
    "fit seed 2**32 Sim(CV)": lambda t: [
        "fit",
        _dataset(t),
        "-m",
        "Sim(CV)",
        "--seed",
        str(2**32),
        "--out",
        t / "m.parquet",
    ],
    "figures seed": lambda t: ["figures", t / "none", "--out", t / "figs", "--seed", "-1"],
    "eval seed": lambda t: ["eval", _dataset(t), "--seed", "-1"],
    "compare seed": lambda t: ["compare", _dataset(t), "-m", "Single task", "--seed", str(2**33)],
    "learn seed": lambda t: ["learn", "--seed", "-1", "--steps", "10"],
    "spec base_seed": lambda t: ["run", _spec_with(t, base_seed=-1), "--results", t / "s"],
    "spec base_seed huge": lambda t: ["run", _spec_with(t, base_seed=2**32), "--results", t / "s"],
    "spec base_seed float": lambda t: ["run", _spec_with(t, base_seed=7.0), "--results", t / "s"],
    "spec layout_seed": lambda t: [
        "run",
        _spec_with(t, random_size=7, layout_seed=-2),
        "--results",
        t / "s",
    ],
}


@pytest.mark.parametrize("case", list(SEED_CASES))
def test_class1_seeds_out_of_range_are_one_message(tmp_path, case):
    args = SEED_CASES[case](tmp_path)
    check_clean_error(tmp_path, args, SEED_RULE)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.one_of(st.integers(max_value=-1), st.integers(min_value=SEED_MAX + 1)))
def test_class1_any_seed_outside_the_range_is_refused(tmp_path, seed):
    check_clean_error(tmp_path, ["world", "random", "--size", "5", "--seed", seed], SEED_RULE)


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(min_value=0, max_value=SEED_MAX))
def test_class1_every_seed_in_the_range_works(seed):
    res = runner.invoke(app, ["world", "random", "--size", "5", "--seed", str(seed)])
    assert res.exit_code == 0 and len(res.stdout.splitlines()) == 5


# --- class 2: sizes (memory estimated before anything is allocated or written) --------------
def _layout_file(tmp, k):
    f = tmp / "in" / f"big{k}.txt"
    f.parent.mkdir(exist_ok=True)
    inner = "#" + "." * (k - 2) + "#\n"
    f.write_text("#" * k + "\n" + "#S" + "." * (k - 4) + "G#\n" + inner * (k - 3) + "#" * k + "\n")
    return f


def _huge_levels_dataset(tmp):
    """Integer observations near 1e12: Naive Bayes tables would have 1e12 levels."""
    d = _dataset(tmp, name="levels")
    n = World(SMALL).n_learnable
    pd.DataFrame({"region": np.arange(n), "obs_0": np.full(n, 10**12, dtype=np.int64)}).to_parquet(
        d / "observations.parquet", index=False
    )
    return d


SIZE_CASES = {
    "world random --size 100000": lambda t: ["world", "random", "--size", "100000"],
    "world show --random-size 3000": lambda t: ["world", "show", "--random-size", "3000"],
    "3000x3000 layout file": lambda t: ["world", "show", _layout_file(t, 3000)],
    "data -n 1e13": lambda t: ["data", "--out", t / "out", "-n", str(10**13)],
    "data --obs-dim 1e9": lambda t: ["data", "--out", t / "out", "--obs-dim", str(10**9)],
    "data --random-size 5000": lambda t: ["data", "--out", t / "out", "--random-size", "5000"],
    "fit Comp(1000)": lambda t: ["fit", _dataset(t), "-m", "Comp(1000)", "--out", t / "m.parquet"],
    "fit Naive Bayes levels 1e12": lambda t: [
        "fit",
        _huge_levels_dataset(t),
        "-m",
        "Comp(2)",
        "--out",
        t / "m.parquet",
    ],
    "spec random_size 1e9": lambda t: [
        "run",
        _spec_with(t, random_size=10**9),
        "--results",
        t / "s",
    ],
    "spec ns 1e15": lambda t: ["run", _spec_with(t, ns=f"[{10**15}]"), "--results", t / "s"],
    "spec obs_dims 1e9": lambda t: [
        "run",
        _spec_with(t, obs_dims=f"[{10**9}]"),
        "--results",
        t / "s",
    ],
    "spec runs 1e12": lambda t: ["run", _spec_with(t, runs=10**12), "--results", t / "s"],
    "run --runs 1e12": lambda t: ["run", _spec(t), "--runs", str(10**12), "--results", t / "s"],
    "spec Comp(1000)": lambda t: [
        "run",
        _spec_with(t, methods='["Comp(1000)"]'),
        "--results",
        t / "s",
    ],
}


@pytest.mark.parametrize("case", list(SIZE_CASES))
def test_class2_requests_too_big_for_memory_are_refused_first(tmp_path, monkeypatch, case):
    monkeypatch.setenv(MEMORY_ENV, "2G")  # the same limit on every machine
    args = SIZE_CASES[case](tmp_path)
    line = check_clean_error(tmp_path, args)
    assert ("memory" in line and MEMORY_ENV in line) or "tasks" in line, line


def test_class2_the_limit_can_be_raised_and_must_be_a_size(tmp_path, monkeypatch):
    args = ["data", "--out", tmp_path / "out", "-n", "5000000"]  # about 1.2 GB estimated
    monkeypatch.setenv(MEMORY_ENV, "100M")
    check_clean_error(tmp_path, args, "more than ORL_MEMORY_LIMIT (100.0 MB)")
    monkeypatch.setenv(MEMORY_ENV, "lots")
    check_clean_error(tmp_path, args, "ORL_MEMORY_LIMIT='lots' is not a size")
    monkeypatch.setenv(MEMORY_ENV, "64G")
    res = runner.invoke(app, ["data", "--out", str(tmp_path / "out"), "-n", "2000"])
    assert res.exit_code == 0, res.output


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(n=st.integers(min_value=10**10, max_value=10**30))
def test_class2_any_huge_transition_count_is_refused(tmp_path, n):
    check_clean_error(tmp_path, ["data", "--out", tmp_path / "out", "-n", n], "memory")


# --- class 3: hangs ---------------------------------------------------------------------------
HANG_CASES = {
    "--jobs 100000": lambda t: ["run", _spec(t), "--jobs", "100000", "--results", t / "s"],
    "--jobs above the cap": lambda t: [
        "run",
        _spec(t),
        "--jobs",
        str(max_jobs() + 1),
        "--results",
        t / "s",
    ],
    "--jobs 100000 dask": lambda t: [
        "run",
        _spec(t),
        "--jobs",
        "100000",
        "--backend",
        "dask",
        "--results",
        t / "s",
    ],
    "--jobs 0": lambda t: ["run", _spec(t), "--jobs", "0", "--results", t / "s"],
    "-j -5": lambda t: ["run", _spec(t), "-j", "-5", "--results", t / "s"],
    "world show 3000 (limit 4G)": lambda t: ["world", "show", "--random-size", "3000"],
    "eval on a 3000 layout (limit 4G)": lambda t: ["world", "show", _layout_file(t, 3000)],
}


@pytest.mark.parametrize("case", list(HANG_CASES))
def test_class3_requests_that_would_hang_are_refused(tmp_path, monkeypatch, case):
    monkeypatch.setenv(MEMORY_ENV, "4G")
    check_clean_error(tmp_path, HANG_CASES[case](tmp_path))


def test_class3_long_steps_on_big_worlds_show_a_spinner():
    from rich.console import Console
    from rich.progress import Progress

    from orl_cli.cli.io import busy

    big, small = World(_rows(150)), World(SMALL)
    tty, file = Console(force_terminal=True, stderr=True), Console(force_terminal=False)
    assert isinstance(busy(tty, big, "planning"), Progress)
    assert not isinstance(busy(tty, small, "planning"), Progress)
    assert not isinstance(busy(file, big, "planning"), Progress)  # no spinner into a file


def _rows(k):
    inner = "#" + "." * (k - 2) + "#"
    return ["#" * k, "#S" + "." * (k - 4) + "G#", *[inner] * (k - 3), "#" * k]


# --- class 4: extreme method labels -----------------------------------------------------------
LABELS = [
    "Comp(M=1e300)",
    "Comp(99999999999999999999)",
    "Comp(100000)",
    "Sim(sigma=1e308)",
    "Sim(sigma=1e-320)",
    "Sim(1e-200)",
    "Comp(M=2, reg=1e300)",
    "Comp(M=2, reg=0.1, reg=0.2)",
    "Sim(sigma=1, sigma=2)",
    "Comp(M=2, m=3)",
    "Sim(1_0)",
    "Comp(M=1_0)",
    "Comp(\uff12)",  # full-width 2
    "Sim(sigma=\uff11)",
    "Sim(\u0661)",  # Arabic-Indic 1
    "Sim(nan)",
    "Comp(M=inf)",
    "Sim(sigma=-inf)",
]


@pytest.mark.parametrize("label", LABELS)
def test_class4_extreme_method_labels_are_refused(tmp_path, label):
    ds = _dataset(tmp_path)
    check_clean_error(tmp_path, ["fit", ds, "-m", label, "--out", tmp_path / "m.parquet"])
    spec = _spec_with(tmp_path, methods=json.dumps([label]))
    check_clean_error(tmp_path, ["run", spec, "--results", tmp_path / "s"])


@settings(max_examples=40, deadline=None)
@given(
    sigma=st.one_of(
        st.floats(min_value=0, max_value=1e-151, allow_subnormal=True),
        st.floats(min_value=1.01e150, allow_infinity=False),
    )
)
def test_class4_sigma_outside_the_computable_range_is_refused(sigma):
    from orl_cli.errors import OrlError
    from orl_cli.estimators import parse_method

    with pytest.raises(OrlError, match="sigma"):
        parse_method(f"Sim(sigma={sigma!r})")


def test_class4_a_nan_result_is_an_error_never_stored(tmp_path, monkeypatch):
    """A NaN shows only once a task ran (the store is open by then): the sweep stops with the
    one-line error naming task and method, and no task file holds it."""
    from orl_cli.experiments import sweep

    monkeypatch.setattr(sweep, "kl_divergence", lambda p, q, world=None: float("nan"))
    res = runner.invoke(app, ["run", str(_spec(tmp_path)), "--results", str(tmp_path / "s")])
    assert res.exit_code == 2 and isinstance(res.exception, SystemExit)
    line = res.stderr.splitlines()[-1]
    assert line.startswith("error: ") and "kl = nan" in line and "d2-n20-r0" in line
    assert "Traceback" not in res.output
    assert not list((tmp_path / "s").rglob("*.parquet"))
    assert not list((tmp_path / "s").rglob("*.tmp"))


def test_class4_nan_probabilities_write_no_model(tmp_path, monkeypatch):
    from orl_cli.estimators import SingleTask

    ds = _dataset(tmp_path)
    real = SingleTask.predict_proba
    monkeypatch.setattr(SingleTask, "predict_proba", lambda self, X: real(self, X) * np.nan)
    args = ["fit", ds, "-m", "Single task", "--out", tmp_path / "m.parquet"]
    check_clean_error(tmp_path, args, "NaN or infinite probabilities")


# --- class 5: structural oddities -------------------------------------------------------------
def _dir_as_transitions(t):
    d = _dataset(t)
    (d / "transitions.parquet").unlink()
    (d / "transitions.parquet").mkdir()
    return ["fit", d, "--out", t / "m.parquet"]


def _dir_as_observations(t):
    d = _dataset(t)
    (d / "observations.parquet").unlink()
    (d / "observations.parquet").mkdir()
    return ["eval", d]


def _world_json(t, text):
    d = _dataset(t)
    (d / "world.json").write_text(text)
    return ["fit", d, "--out", t / "m.parquet"]


def _nested(t):
    return _world_json(t, "[" * 100_000 + "]" * 100_000)


def _string_gamma(t):
    d = _dataset(t)
    w = json.loads((d / "world.json").read_text())
    (d / "world.json").write_text(json.dumps({**w, "gamma": "0.5"}))
    return ["eval", d]


def _mkdir(t, name):
    p = t / "in" / name
    p.mkdir(parents=True)
    return p


def _dask_run(t, scheduler):
    return ["run", _spec(t), "--backend", "dask", "--scheduler", scheduler, "--results", t / "s"]


NOT_UTF8 = os.fsdecode(b"out\xff")  # a byte that is not UTF-8, as a str (surrogate escape)

ODD_CASES = {
    "transitions.parquet is a directory": (_dir_as_transitions, "is a directory"),
    "observations.parquet is a directory": (_dir_as_observations, "is a directory"),
    "--model DIR": (lambda t: ["eval", _dataset(t), "--model", _mkdir(t, "m")], "is a directory"),
    "--paper DIR": (
        lambda t: ["report", t / "none", "--paper", _mkdir(t, "p")],
        "is a directory",
    ),
    "spec is a directory": (
        lambda t: ["run", _mkdir(t, "spec"), "--results", t / "s"],
        "is a directory",
    ),
    "layout is a directory": (lambda t: ["world", "show", _mkdir(t, "lay")], "not a regular file"),
    "data --out is a file": (
        lambda t: ["data", "--out", _spec(t, name="afile")],
        "not a directory",
    ),
    "100000 nested brackets in world.json": (_nested, "nested too deeply"),
    "world.json gamma a string": (_string_gamma, "'gamma' must be a number"),
    "world.json gamma true": (
        lambda t: _world_json(t, json.dumps({"layout": list(SMALL), "gamma": True})),
        "'gamma' must be a number",
    ),
    "--scheduler without --backend dask": (
        lambda t: ["run", _spec(t), "--scheduler", "tcp://127.0.0.1:8786", "--results", t / "s"],
        "--scheduler needs --backend dask",
    ),
    "--scheduler notaurl": (lambda t: _dask_run(t, "notaurl"), "not a dask scheduler address"),
    "--scheduler http://": (lambda t: _dask_run(t, "http://x:1"), "not a dask scheduler address"),
    "--scheduler no port": (lambda t: _dask_run(t, "tcp://host"), "not a dask scheduler address"),
    "non-UTF-8 data --out": (
        lambda t: ["data", "--out", t / NOT_UTF8, "-n", "5"],
        "not valid UTF-8",
    ),
    "non-UTF-8 run --results": (
        lambda t: ["run", _spec(t), "--results", t / NOT_UTF8],
        "not valid UTF-8",
    ),
    "non-UTF-8 fit --out": (
        lambda t: ["fit", _dataset(t), "--out", t / f"{NOT_UTF8}.parquet"],
        "not valid UTF-8",
    ),
    "non-UTF-8 report --out": (
        lambda t: ["report", t / "none", "--out", t / f"{NOT_UTF8}.md"],
        "not valid UTF-8",
    ),
    "non-UTF-8 eval --model": (
        lambda t: ["eval", _dataset(t), "--model", str(t / NOT_UTF8)],
        "not valid UTF-8",
    ),
}


@pytest.mark.parametrize("case", list(ODD_CASES))
def test_class5_structural_oddities_are_named(tmp_path, case):
    make, fragment = ODD_CASES[case]
    check_clean_error(tmp_path, make(tmp_path), fragment)


@pytest.mark.parametrize(
    "args", [["run", "--list"], ["world", "show"], ["world", "show", "--json"]]
)
def test_class5_a_reader_that_closes_the_pipe_early_is_no_error(args):
    """``orl run --list | head -1``: exit 0, no traceback (rich's default was exit 1)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "orl_cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()  # the reader is gone before orl writes
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 0, stderr
    assert stderr == ""


# --- class 6: no echo of files that are not layouts -------------------------------------------
def _secret(t, text=SECRET, name="passwd"):
    p = t / "in" / name
    p.parent.mkdir(exist_ok=True)
    p.write_text(text)
    return p


SECRET_CASES = {
    "spec layout = secret file": lambda t: [
        "run",
        _spec_with(t, layout=json.dumps(str(_secret(t)))),
        "--results",
        t / "s",
    ],
    "world show secret file": lambda t: ["world", "show", _secret(t)],
    "data --layout secret file": lambda t: ["data", "--out", t / "out", "--layout", _secret(t)],
    "secret below an edge row": lambda t: [
        "world",
        "show",
        _secret(t, "#####\n#S.G#\n" + SECRET + "#####\n"),
    ],
    "secret as a spec": lambda t: ["run", _secret(t), "--results", t / "s"],
    "secret as published tables": lambda t: ["report", t / "none", "--paper", _secret(t)],
    "secret as a model file": lambda t: ["eval", _dataset(t), "--model", _secret(t)],
    "binary layout": lambda t: [
        "world",
        "show",
        _secret(t, SECRET.encode("utf-16").decode("latin-1")),
    ],
}


@pytest.mark.parametrize("case", list(SECRET_CASES))
def test_class6_errors_never_echo_a_file_that_is_not_a_layout(tmp_path, case):
    args = SECRET_CASES[case](tmp_path)
    check_clean_error(tmp_path, args, absent=("SECRET", "TOKEN", "root:", "/bin/bash"))


def test_class6_a_real_layout_still_gets_the_place_of_its_bad_cell(tmp_path):
    f = _secret(tmp_path, "#####\n#S.G#\n#.x.#\n#####\n", name="typo.txt")
    check_clean_error(tmp_path, ["world", "show", f], "row 3, column 3 is not a cell character")
