"""The dask backend's overhead against loky: the wall time of ``orl run paper-2d paper-10d
fig3a fig3b --runs R`` (a fresh results directory each time) on

- ``loky``: ``--jobs 2``;
- ``dask``: ``--backend dask --jobs 2``, one local cluster for the four specs;
- ``per-spec``: the same from a ``git archive`` of ``--old`` (the commit before the shared
  cluster: one local cluster started and stopped per spec), to show what sharing gains;
- ``external``: ``--backend dask --scheduler tcp://127.0.0.1:P`` on a ``dask scheduler`` and
  a ``dask worker --nworkers 2 --nthreads 1`` this script starts once, before the timed runs
  (their start-up is reported apart: a cluster is usually up before a sweep is sent to it).

Rounds are interleaved (every case once, then again), each command a fresh process; reported
as median (min-max). It loads both cores for a few minutes: not part of ``make bench``.

    .venv/bin/python benchmarks/dask_overhead.py                  # --runs 1 3, 3 rounds (~5 min)
    .venv/bin/python benchmarks/dask_overhead.py --runs 1 --rounds 1 --no-save   # a quick look

Results go to ``benchmarks/results.json`` (key ``dask``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from results_file import PAPER_SPECS as SPECS  # noqa: E402
from results_file import save_entry  # noqa: E402
from scale import fmt, spread  # noqa: E402

OLD = "e74c212"  # main before the shared cluster: one LocalCluster per spec
DASK = str(Path(sys.executable).with_name("dask"))


def orl_run(tree: Path, runs: int, store: Path, *options: str) -> float:
    """Wall seconds of one ``orl run`` of the four specs, in a fresh process on ``tree``."""
    cmd = [sys.executable, "-m", "orl_cli", "run", *SPECS, "--runs", str(runs)]
    cmd += ["--results", str(store), "-q", *options]
    env = {**os.environ, "PYTHONPATH": str(tree)}  # this checkout's orl_cli, or the old one
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {res.stderr.strip()}")
    return seconds


def start_external(tmp: Path) -> tuple[list[subprocess.Popen], str, float]:
    """A scheduler on a free port of 127.0.0.1 and 2 one-thread workers; seconds until both
    workers are registered."""
    info = tmp / "scheduler.json"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.perf_counter()
    sched = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(info)], cwd=tmp, **quiet,
    )  # fmt: skip
    while not info.exists():
        time.sleep(0.05)
    address = json.loads(info.read_text())["address"]
    worker = subprocess.Popen(
        [DASK, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard",
         "--host", "127.0.0.1"], cwd=tmp, **quiet,
    )  # fmt: skip
    from dask.distributed import Client

    with Client(address) as client:
        client.wait_for_workers(2, timeout=120)
    return [worker, sched], address, time.perf_counter() - t0


def stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=60)


def old_tree(rev: str, tmp: Path) -> Path:
    """The orl package of ``rev`` (``git archive``), to run from its own directory."""
    tree = tmp / f"old-{rev}"
    tree.mkdir()
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    return tree


def measure(runs_list, rounds: int, rev: str) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="orl-bench-dask-"))
    load_start = os.getloadavg()
    procs = []
    try:
        procs, address, startup = start_external(tmp)
        cases = {
            "loky": (ROOT, ("--jobs", "2")),
            "dask": (ROOT, ("--backend", "dask", "--jobs", "2")),
            "per-spec": (old_tree(rev, tmp), ("--backend", "dask", "--jobs", "2")),
            "external": (ROOT, ("--backend", "dask", "--scheduler", address)),
        }
        wall = {(r, c): [] for r in runs_list for c in cases}
        for i in range(rounds):
            for runs in runs_list:
                for name, (tree, options) in cases.items():
                    store = tmp / f"{name}-r{runs}-{i}"
                    wall[runs, name].append(orl_run(tree, runs, store, *options))
                    shutil.rmtree(store)
                    print(f"  round {i + 1} --runs {runs} {name}: {wall[runs, name][-1]:.2f} s")
    finally:
        stop(procs)
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [
        {"runs": r, "case": c, "wall_s": spread(xs), "samples": xs} for (r, c), xs in wall.items()
    ]
    return {
        "rows": rows,
        "external_startup_s": startup,
        "old": rev,
        "rounds": rounds,
        "load_start": load_start,
    }


def report(res: dict) -> None:
    print(f"\norl run {' '.join(SPECS)}: wall time, median (min-max) of {res['rounds']} rounds")
    for row in res["rows"]:
        print(f"  --runs {row['runs']}  {row['case']:<9} {fmt(row['wall_s'], 's', 1)}")
    print(f"external scheduler + 2 workers up in {res['external_startup_s']:.1f} s (not timed)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 3], help="--runs of orl run")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    ap.add_argument("--old", default=OLD, help="the per-spec-cluster commit to compare")
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    if not Path(DASK).exists():
        print("needs the dask extra: pip install 'orl[dask]'", file=sys.stderr)
        return 2
    print(f"dask overhead: --runs {args.runs}, load average {os.getloadavg()[0]:.2f}")
    res = measure(args.runs, args.rounds, args.old)
    report(res)
    if not args.no_save:
        save_entry("dask", res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
