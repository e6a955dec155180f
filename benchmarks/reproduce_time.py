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


def ours(store: Path) -> dict:
    """This checkout's ``make reproduce``, and its sweep alone (from the run's own lines)."""
    t0 = time.perf_counter()
    out = subprocess.run(
        ["make", "reproduce", f"RESULTS={store}"],
        cwd=ROOT,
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


def summary(xs: list[float]) -> dict:
    return {"median": float(np.median(xs)), "min": min(xs), "max": max(xs), "all": xs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", action="append", default=[], help="another commit to time")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-save", action="store_true")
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
        runs: dict = {"HEAD": []} | {ref: [] for ref in args.ref}
        for k in range(args.repeats):
            for name in runs:
                store = tmp / f"store-{name}-{k}"
                cpu = cpu_seconds()
                r = ours(store) if name == "HEAD" else theirs(trees[name], store)
                r["cpu_s"] = cpu_seconds() - cpu
                runs[name].append(r)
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
    if not args.no_save:
        save_entry("reproduce", {"versions": res})
    return 0


if __name__ == "__main__":
    sys.exit(main())
