"""One `orl fit` on NumPy's EM loop against the compiled one, whole processes side by side.

When the compiled loop was numba's, a process that fitted once paid its load from numba's
cache (about 1.1 s of CPU) before the first fit, so `orl fit` ran NumPy's loop below 1500
regions; the C extension loads in milliseconds, so `orl fit` now runs the compiled loop at
every size. This times `orl fit DIR --method "Comp(CV)"` with ORL_EM=numpy and
ORL_EM=compiled, the order alternating per round, on datasets of the default world (168
regions) and of seeded random worlds of 30x30 (784) and 50x50 (2304) with 2 transitions per
cell, and prints the median CPU time (min-max) of each.

    .venv/bin/python benchmarks/single_fit_engine.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ORL = [sys.executable, "-m", "orl_cli"]
CASES = (
    ("default world", []),
    ("30x30", ["--random-size", "30"]),
    ("50x50", ["--random-size", "50"]),
)


def cpu_of(cmd: list[str], env: dict) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    print(f"CPU: {platform.processor() or platform.machine()}; {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        for name, world in CASES:
            d = Path(tmp) / name.replace(" ", "-")
            n = "200" if not world else str(2 * int(world[1]) ** 2)
            subprocess.run(ORL + ["data", "--out", str(d), "-n", n, "--seed", "1", *world],
                           check=True, capture_output=True)  # fmt: skip
            fit = ORL + ["fit", str(d), "--method", "Comp(CV)", "--out", str(d / "m.parquet")]
            times = {"numpy": [], "compiled": []}
            for r in range(args.rounds):
                order = ("numpy", "compiled") if r % 2 == 0 else ("compiled", "numpy")
                for engine in order:
                    times[engine].append(cpu_of(fit, {**os.environ, "ORL_EM": engine}))
            cells = [
                f"{e} {statistics.median(t):.2f} s ({min(t):.2f}-{max(t):.2f})"
                for e, t in times.items()
            ]
            print(f"{name} (N = {n}): CPU of one orl fit Comp(CV): " + ", ".join(cells))


if __name__ == "__main__":
    main()
