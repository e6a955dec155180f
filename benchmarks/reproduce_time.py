"""Wall time of ``make reproduce`` from an empty result store, stage by stage, optionally
interleaved with the same pipeline at other commits (the old code on the same machine load),
with the CPU seconds it takes (all processes: on a shared machine, the number that does not
grow with the others' load; half of it is the wall time two idle cores would need).

For each repeat and each version (this checkout, then every ``--ref``), in turn: ``orl run``
of the four paper specs (``--jobs 2``) into a fresh directory, then the report (Markdown and
LaTeX) and the figures. This checkout runs ``make reproduce`` itself (report and figures at
the same time); another commit runs from a temporary ``git worktree`` with this interpreter
(``PYTHONPATH``), its stages one after another as its Makefile did. Medians with min-max.

    .venv/bin/python benchmarks/reproduce_time.py                     # this checkout, once
    .venv/bin/python benchmarks/reproduce_time.py --ref e74c212 --repeats 3
    .venv/bin/python benchmarks/reproduce_time.py --em numpy --em compiled --cold-cache

``--em ENGINE`` (repeatable) runs this checkout once per EM engine (``ORL_EM``, inherited by
every worker) instead of once, and says whether their report.md files are byte-identical (or
how many lines differ). ``--cold-cache`` builds the compiled loop's C extension afresh
before each compiled run (setuptools' build_ext, forced, in place: what ``pip install`` does on
a fresh clone) and times the build with it.

Results go to ``benchmarks/results.json`` (key ``reproduce``).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from results_file import PAPER_SPECS as SPECS  # noqa: E402
from results_file import ROOT, save_entry  # noqa: E402


def cpu_seconds() -> float:
    """User + system CPU time of every finished child process (and theirs: loky workers)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd, env=None, cwd=ROOT) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def compile_cold() -> float:
    """Build the compiled loop's C extension afresh, in place, as ``pip install`` does."""
    build = "from setuptools import setup; setup()"
    cmd = [sys.executable, "-c", build, "build_ext", "--inplace", "--force", "-q"]
    return timed(cmd)


def ours(store: Path, engine: str | None = None, cold: bool = False) -> dict:
    """This checkout's ``make reproduce``, and its sweep alone (from the run's own lines)."""
    env = dict(os.environ)
    if engine is not None:
        env["ORL_EM"] = engine
    t0 = time.perf_counter()
    if cold and engine == "compiled":
        compile_cold()
    out = subprocess.run(
        ["make", "reproduce", f"RESULTS={store}"],
        cwd=ROOT,
        env=env,
        check=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    ).stdout.decode()
    total = time.perf_counter() - t0
    sweeps = [
        float(line.split(" in ")[1].split(" s")[0])
        for line in out.splitlines()
        if " tasks computed, " in line
    ]
    return {"total_s": total, "run_s": sum(sweeps)}


def theirs(tree: Path, store: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    orl = [sys.executable, "-m", "orl_cli"]
    run = timed([*orl, "run", *SPECS, "--results", str(store), "--jobs", "2", "-q"], env, tree)
    md, tex = store / "report.md", store / "report.tex"
    rep = timed([*orl, "report", str(store), "--out", str(md), "--out", str(tex)], env, tree)
    fig = timed([*orl, "figures", str(store), "--out", str(store)], env, tree)
    show = timed([*orl, "report", str(store)], env, tree)
    return {"total_s": run + rep + fig + show, "run_s": run}


def rows_of(store: Path) -> dict:
    """{(experiment, file, method): row} of every task file in a store (pyarrow)."""
    import pyarrow.parquet as pq

    out = {}
    for f in sorted(store.rglob("d*-n*-r*.parquet")):
        for row in pq.read_table(f).to_pylist():
            out[(row["experiment"], f.name, row["method"])] = row
    return out


def compare_rows(a: dict, b: dict) -> dict:
    """How two stores' rows differ: the columns that must be equal, and the largest gaps in
    kl and value (fit_seconds and eval_seconds aside)."""
    assert a.keys() == b.keys(), "the stores hold different tasks"
    exact = ("params", "converged", "n_iter", "warnings")
    res = {"rows": len(a), **{f"{c}_differ": 0 for c in exact}}
    for col in ("kl", "value"):
        gaps = [
            abs(a[k][col] - b[k][col])
            for k in a
            if a[k][col] is not None and a[k][col] != b[k][col]
        ]
        res[f"{col}_differ"] = len(gaps)
        res[f"{col}_max_abs_diff"] = max(gaps, default=0.0)
    for k in a:
        for c in exact:
            res[f"{c}_differ"] += a[k][c] != b[k][c]
    return res


def summary(xs: list[float]) -> dict:
    return {"median": float(np.median(xs)), "min": min(xs), "max": max(xs), "all": xs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", action="append", default=[], help="another commit to time")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--em", action="append", default=[], choices=["numpy", "compiled"])
    ap.add_argument("--cold-cache", action="store_true")
    ap.add_argument("--keep", type=Path, help="move each run's result store into this directory")
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--key", default="reproduce", help="results.json key (default reproduce)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="orl-reproduce-"))
    trees = {}
    try:
        for ref in args.ref:
            trees[ref] = tmp / f"tree-{ref}"
            subprocess.run(
                ["git", "worktree", "add", "--detach", str(trees[ref]), ref],
                cwd=ROOT,
                check=True,
                capture_output=True,
            )
        heads = [f"HEAD:{e}" for e in args.em] or ["HEAD"]
        runs: dict = {h: [] for h in heads} | {ref: [] for ref in args.ref}
        reports: dict = {}
        stores: dict = {}
        for k in range(args.repeats):
            names = list(runs) if k % 2 == 0 else list(runs)[::-1]  # alternate the order
            for name in names:
                store = tmp / f"store-{name.replace(':', '-')}-{k}"
                cpu = cpu_seconds()
                if name.startswith("HEAD"):
                    engine = name.split(":")[1] if ":" in name else None
                    r = ours(store, engine, args.cold_cache)
                else:
                    r = theirs(trees[name], store)
                r["cpu_s"] = cpu_seconds() - cpu
                runs[name].append(r)
                reports.setdefault(name, []).append((store / "report.md").read_bytes())
                stores.setdefault(name, []).append(rows_of(store))
                if args.keep:
                    args.keep.mkdir(parents=True, exist_ok=True)
                    shutil.move(store, args.keep / store.name)
                shutil.rmtree(store, ignore_errors=True)
                print(
                    f"{name:>8} repeat {k}: total {r['total_s']:.1f} s, sweeps {r['run_s']:.1f} s"
                )
    finally:
        for tree in trees.values():
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT)
        shutil.rmtree(tmp, ignore_errors=True)
    res = {
        name: {k: summary([r[k] for r in rs]) for k in ("total_s", "run_s")}
        for name, rs in runs.items()
    }
    for name, rs in runs.items():
        res[name]["cpu_s"] = summary([r["cpu_s"] for r in rs])
    for name, r in res.items():
        t, s = r["total_s"], r["run_s"]
        print(
            f"{name:>8}: make reproduce {t['median']:.1f} s ({t['min']:.1f}-{t['max']:.1f}), "
            f"sweeps {s['median']:.1f} s ({s['min']:.1f}-{s['max']:.1f}), "
            f"CPU {r['cpu_s']['median']:.1f} s"
        )
    first = reports[next(iter(reports))][0]
    same = {
        name: [rep == first for rep in reps] for name, reps in reports.items()
    }  # byte-identical to the first run's report.md
    lines = {
        name: [
            sum(a != b for a, b in zip(first.splitlines(), rep.splitlines(), strict=False))
            for rep in reps
        ]
        for name, reps in reports.items()
    }
    print(f"report.md identical to the first run's: {same}; differing lines: {lines}")
    base = stores[next(iter(stores))][0]
    rows = {name: [compare_rows(base, r) for r in rs] for name, rs in stores.items()}
    for name, rs in rows.items():
        print(f"{name:>8} rows against the first run's: {rs}")
    if not args.no_save:
        save_entry(
            args.key,
            {"versions": res, "report_md_identical": same, "rows": rows, "cold": args.cold_cache},
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
