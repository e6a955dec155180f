"""How far orl's EM is from this machine's arithmetic limit (issue 11's limit ratios).

For Comp(2) (10 restarts) and Comp(CV) (5 folds x 9 grid points x 10 restarts, plus the
refit) on the benchmark datasets (default world, N = 200, 2-D and 10-D observations, seeds
0..k-1), it counts the work EM really does, problem by problem and iteration by iteration:

- the two matrix products of every evaluation and M-step, (B, M, C) x (C, U) with C the seen
  cells and U the regions with data: 2 B M C U flops each;
- the exponentials of the E-step and of the softmax gating: B M U each per evaluation;

then prices it at this process's own measured peak: one-core ``np.dot`` on 512 x 512 blocks
(GFLOP/s) and ``np.exp`` on 10^6 elements (per second). The limit is that price; the ratio is
the measured median fit time (CPU) over it, for each EM loop (``ORL_EM=numpy`` and
``compiled``; the work is counted on the NumPy loop, which does the same iterations).
Everything else (reductions, the gating's Newton systems, the bookkeeping) counts as zero in
the limit, so the ratio is an upper bound on what a perfect kernel could gain.

    .venv/bin/python benchmarks/em_limit.py [--datasets 5] [--repeats 5] [--no-save]

Results go to ``benchmarks/results.json`` (key ``em_limit``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from results_file import save_entry  # noqa: E402

from orl_cli.datasets.dataset import sample_dataset  # noqa: E402
from orl_cli.estimators import ComponentCV, ComponentModel  # noqa: E402
from orl_cli.estimators import components as C  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402


class Work:
    """Counts flops and exponentials of every ``_EMState.evaluate`` and ``m_step_beta``."""

    def __init__(self):
        self.flops = self.exps = 0

    def __enter__(self):
        self._evaluate, self._m_step = C._EMState.evaluate, C._EMState.m_step_beta
        work = self

        def evaluate(st, gate):
            B, M, U = len(st.R), st.M, st.cT.shape[1]
            work.flops += 2 * B * M * len(st.cells) * U
            work.exps += 2 * B * M * U  # the E-step's, the softmax gate's
            return work._evaluate(st, gate)

        def m_step(st):
            work.flops += 2 * len(st.R) * st.M * len(st.cells) * st.cT.shape[1]
            return work._m_step(st)

        C._EMState.evaluate, C._EMState.m_step_beta = evaluate, m_step
        return self

    def __exit__(self, *exc):
        C._EMState.evaluate, C._EMState.m_step_beta = self._evaluate, self._m_step


def peak_rates() -> dict:
    """One-core dgemm GFLOP/s and exp/s, the best of several timings."""
    a, b = np.random.default_rng(0).random((2, 512, 512))
    t = min(timeit.repeat(lambda: a @ b, number=20, repeat=5)) / 20
    x = np.random.default_rng(1).random(10**6) - 0.5
    e = min(timeit.repeat(lambda: np.exp(x), number=20, repeat=5)) / 20
    return {"dgemm_gflops": 2 * 512**3 / t / 1e9, "exp_per_s": 10**6 / e}


ENGINES = ("numpy", "compiled")


def datasets(dim: int, k: int):
    world = load_world()
    return [sample_dataset(world, 200, seed, obs_dim=dim) for seed in range(k)]


def estimator(name: str, ds):
    kw = dict(observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=0)
    return ComponentModel(n_components=2, **kw) if name == "Comp(2)" else ComponentCV(**kw)


def with_engine(engine: str):
    """Set ``ORL_EM`` (the EM loop em_fit runs) and return the previous value."""
    old = os.environ.get("ORL_EM")
    os.environ["ORL_EM"] = engine
    return old


def measure(name: str, data, repeats: int, rates: dict, engine: str) -> dict:
    """The work is counted on the NumPy loop (the compiled loop does the same problems,
    iteration for iteration: tests/estimators/test_em_compiled.py); the time on ``engine``."""
    old = with_engine("numpy")
    with Work() as w:
        for ds in data:
            estimator(name, ds).fit(ds.X, ds.y)
    flops, exps = w.flops / len(data), w.exps / len(data)
    with_engine(engine)
    times = []
    for _ in range(repeats):  # interleaved over the datasets: the load hits all alike
        t0 = time.process_time()  # CPU: the machine is shared
        for ds in data:
            estimator(name, ds).fit(ds.X, ds.y)
        times.append((time.process_time() - t0) / len(data))
    if old is None:
        os.environ.pop("ORL_EM")
    else:
        os.environ["ORL_EM"] = old
    limit = flops / (rates["dgemm_gflops"] * 1e9) + exps / rates["exp_per_s"]
    med = float(np.median(times))
    return {
        "method": name,
        "engine": engine,
        "median_ms": 1e3 * med,
        "min_ms": 1e3 * min(times),
        "max_ms": 1e3 * max(times),
        "mflop": flops / 1e6,
        "mexp": exps / 1e6,
        "limit_ms": 1e3 * limit,
        "ratio": med / limit,
        "achieved_gflops": flops / med / 1e9,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    with threadpool_limits(limits=1):
        rates = peak_rates()
        print(
            f"one core: dgemm {rates['dgemm_gflops']:.1f} GFLOP/s, exp "
            f"{rates['exp_per_s'] / 1e6:.0f} M/s; load average {os.getloadavg()[0]:.2f}"
        )
        rows = []
        for dim in (2, 10):
            data = datasets(dim, args.datasets)
            for name, engine in [(n, e) for n in ("Comp(2)", "Comp(CV)") for e in ENGINES]:
                r = {"obs_dim": dim, **measure(name, data, args.repeats, rates, engine)}
                rows.append(r)
                print(
                    f"{dim:>2}-D {name:<9} {engine:<8} {r['median_ms']:7.1f} ms ({r['min_ms']:.1f}-"
                    f"{r['max_ms']:.1f}); work {r['mflop']:.0f} MFLOP + {r['mexp']:.2f} M exp; "
                    f"limit {r['limit_ms']:.2f} ms; ratio {r['ratio']:.0f}x"
                )
    if not args.no_save:
        save_entry("em_limit", {"rates": rates, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
