"""Memory estimates that match what runs (issue 21, item 4): the benchmark's rows are this
code's estimates and lie within 0.8-3x of the measured peaks, and the 200x200 Sim(CV) fit of
N = 2e5 is accepted (and runs) under a 6 GB ``ulimit -v``."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from orl_cli.estimators import parse_method
from orl_cli.estimators.memory import fit_bytes, fit_peak_bytes

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results.json"
SIX_GB = 6 * 2**30
METHODS = ["Single task", "Comp(1)", "Comp(2)", "Comp(CV)", "Sim(fixed)", "Sim(CV)"]


def _rows():
    return json.loads(RESULTS.read_text())["memory_estimates"]["rows"]


def test_the_benchmark_covers_every_method_and_size_within_the_target():
    rows = _rows()
    cases = {(r["size"], r["what"]) for r in rows if "ratio" in r}
    want = {(k, f"orl fit {m}") for k in (15, 100, 200) for m in METHODS}
    want |= {(k, what) for k in (15, 100, 200) for what in ("orl data", "orl world show")}
    assert want <= cases, sorted(want - cases)
    for r in rows:
        assert 0.8 <= r["estimate_bytes"] / r["peak_bytes"] <= 3, r


def _benchmark():
    """benchmarks/memory_estimates.py as a module: its ``estimate`` is the one definition of
    a row's estimate by this checkout's formulas."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "memory_estimates", RESULTS.parent / "memory_estimates.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_benchmark_rows_are_this_codes_estimates():
    """Change a formula and the stored ratios no longer hold: rerun the benchmark."""
    estimate = _benchmark().estimate
    for r in _rows():
        est = estimate({k: v for k, v in r.items() if k != "estimate_bytes"})["estimate_bytes"]
        assert est == r["estimate_bytes"], r


def test_sim_kernel_is_priced_linear_in_regions():
    """The tiled kernel (kernel.py) never builds a (U, U) matrix: doubling U about doubles
    Sim(CV)'s estimate (the dense kernel quadrupled it)."""
    sim = parse_method("Sim(CV)")
    one, two = (fit_bytes(sim, u, u, 2, 10 * u, 0) for u in (20_000, 40_000))
    assert 1.8 < two / one < 2.2


CHILD = """
import json, resource, sys
from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import parse_method
from orl_cli.estimators.memory import check_fit, fit_bytes
from orl_cli.utils.limits import memory_limit
from orl_cli.world.layouts import random_layout
from orl_cli.world.worlds import World

ds = sample_dataset(World(random_layout(200, 0)), 200_000, 0)
m = parse_method("Sim(CV)")
check_fit(ds, m)  # refused before (about 35.2 GB: a dense (U, U) kernel)
u = ds.regions.n_regions
need = fit_bytes(m, u, ds.regions.n_tasks, ds.observations.shape[1], ds.n, 0)
print(json.dumps({"need": need, "limit": memory_limit(), "U": u}))
"""


def _six_gb():
    resource.setrlimit(resource.RLIMIT_AS, (SIX_GB, SIX_GB))


def _clean_env():
    return {k: v for k, v in os.environ.items() if k != "ORL_MEMORY_LIMIT"}


def test_sim_cv_on_200x200_with_2e5_transitions_is_accepted_under_6_gb():
    res = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(CHILD)],
        capture_output=True,
        text=True,
        preexec_fn=_six_gb,
        env=_clean_env(),
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.splitlines()[-1])
    assert out["U"] > 39_000 and out["need"] < 2**30 < out["limit"] < SIX_GB, out


@pytest.mark.slow
def test_sim_cv_on_200x200_runs_under_6_gb_within_its_estimate(tmp_path):
    """The whole ``orl fit`` under ``ulimit -v 6G``: it finishes, and its peak RSS is within
    the benchmark's target of the estimate."""
    orl = [sys.executable, "-m", "orl_cli"]
    world, data = tmp_path / "w.txt", tmp_path / "d"
    env = _clean_env()
    subprocess.run(
        [*orl, "world", "random", "--size", "200", "--seed", "0", "--out", world],
        check=True,
        capture_output=True,
        env=env,
    )
    make = [*orl, "data", "--world", world, "-n", "200000", "--seed", "0", "--out", data]
    subprocess.run(make, check=True, capture_output=True, env=env)
    fit = [*orl, "fit", data, "-m", "Sim(CV)", "--out", tmp_path / "m.parquet"]
    proc = subprocess.Popen(
        fit, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_six_gb, env=env
    )
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode()
    assert os.waitstatus_to_exitcode(status) == 0, err[-2000:]
    from orl_cli.datasets.dataset import load_dataset

    ds = load_dataset(data)
    dims = dict(
        n_states=ds.world.n_states,
        n_regions=ds.regions.n_regions,
        n_tasks=ds.regions.n_tasks,
        obs_dim=ds.observations.shape[1],
        n=ds.n,
    )
    est = fit_peak_bytes(parse_method("Sim(CV)"), **dims, levels=0)
    peak = usage.ru_maxrss * 1024
    assert 0.8 <= est / peak <= 3, (est, peak)


def test_the_docs_table_is_the_benchmarks():
    """docs/performance.md's estimate / peak table is the stored rows, as the benchmark
    prints them (``--reestimate --markdown``)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "memory_estimates", RESULTS.parent / "memory_estimates.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    doc = (ROOT / "docs" / "performance.md").read_text()
    table = doc.split("<!-- memory-estimates -->\n")[1].split("\n<!-- /memory-estimates -->")[0]
    assert table == bench.markdown(_rows())
