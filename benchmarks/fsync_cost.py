"""What fsync before os.replace costs a sweep (issue 10, item 11).

Runs ``orl run paper-2d --runs R`` (in-process ``run_sweep``, one worker) into a fresh store
under ``--dir`` (default: ``benchmarks/.fsync-tmp`` on the repository's filesystem, not a
tmpfs), alternately with the real ``os.fsync`` and with it replaced by a no-op, ``--repeats``
times each, interleaved (on, off, on, off, ...), and prints the median, min and max wall time
of both and the number of fsync calls per sweep. Then the same for the task-file write alone
(``ResultStore.write_task`` of one task's rows, ``--writes`` times per block).

    .venv/bin/python benchmarks/fsync_cost.py                 # paper-2d --runs 5, 3 x 2 sweeps
    .venv/bin/python benchmarks/fsync_cost.py --runs 2 --repeats 2
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from orl_cli.experiments.specs import load_spec  # noqa: E402
from orl_cli.experiments.sweep import run_sweep, run_task  # noqa: E402
from orl_cli.store.results import ResultStore  # noqa: E402

REAL_FSYNC = os.fsync


class Counting:
    """os.fsync, real or a no-op, counting its calls."""

    def __init__(self, real: bool):
        self.real, self.calls = real, 0

    def __call__(self, fd):
        self.calls += 1
        if self.real:
            REAL_FSYNC(fd)


def _sweep(spec, root: Path, real: bool) -> tuple[float, int]:
    shutil.rmtree(root, ignore_errors=True)
    os.fsync = fsync = Counting(real)
    try:
        t0 = time.perf_counter()
        run_sweep(spec, ResultStore(root))
        return time.perf_counter() - t0, fsync.calls
    finally:
        os.fsync = REAL_FSYNC


def _writes(spec, root: Path, rows, real: bool, n: int) -> float:
    shutil.rmtree(root, ignore_errors=True)
    store = ResultStore(root)
    store.open(spec)
    os.fsync = Counting(real)
    try:
        t0 = time.perf_counter()
        for r in range(n):
            store.write_task(spec, "main", (2, 50, r), [dict(row, run=r) for row in rows])
        return (time.perf_counter() - t0) / n
    finally:
        os.fsync = REAL_FSYNC


def _summary(name: str, xs: list[float], unit: str, scale: float) -> str:
    xs = [x * scale for x in xs]
    return (
        f"{name:13s} median {statistics.median(xs):8.2f} {unit}  "
        f"min {min(xs):8.2f}  max {max(xs):8.2f}  (n = {len(xs)})"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--writes", type=int, default=100)
    ap.add_argument("--dir", type=Path, default=REPO / "benchmarks" / ".fsync-tmp")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    spec = load_spec("paper-2d").with_runs(args.runs)
    root = args.dir / "store"
    times = {True: [], False: []}
    calls = {}
    try:
        for i in range(args.repeats):
            for real in (True, False) if i % 2 == 0 else (False, True):  # interleaved
                t, calls[real] = _sweep(spec, root, real)
                times[real].append(t)
                print(f"  sweep {i + 1} fsync {'on ' if real else 'off'}: {t:.2f} s", flush=True)
        n_tasks = len(spec.tasks())
        print(f"orl run paper-2d --runs {args.runs} ({n_tasks} tasks, one worker):")
        print(_summary("fsync on", times[True], "s", 1))
        print(_summary("fsync off", times[False], "s", 1))
        med_on, med_off = statistics.median(times[True]), statistics.median(times[False])
        print(
            f"cost: {med_on - med_off:+.2f} s per sweep ({100 * (med_on / med_off - 1):+.1f} %), "
            f"{calls[True]} fsync calls per sweep ({calls[True] / n_tasks:.1f} per task)"
        )
        rows = [dict(r, run_id="main") for r in run_task(spec, (2, 50, 0))]
        per = {True: [], False: []}
        for i in range(2 * args.repeats):
            for real in (True, False) if i % 2 == 0 else (False, True):
                per[real].append(_writes(spec, root, rows, real, args.writes))
        print(f"one task file written ({len(rows)} rows), mean of {args.writes} per block:")
        print(_summary("fsync on", per[True], "ms", 1e3))
        print(_summary("fsync off", per[False], "ms", 1e3))
    finally:
        shutil.rmtree(args.dir, ignore_errors=True)


if __name__ == "__main__":
    main()
