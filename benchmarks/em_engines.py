"""The compiled EM loop (the C extension of ``em_compiled.py``) against the NumPy loop and
against the numba kernel it replaced (``benchmarks/em_numba.py``), side by side (issue 21).

On the benchmark datasets (default world, N = 200, 2-D and 10-D observations, seeds
0..k-1), each round fits every dataset with Comp(2) and Comp(CV) on every engine, the engine
order alternating between rounds, so the machine's load hits all alike. Per method: the
median time per fit with min-max (CPU time of this process, one thread, and wall), the
per-dataset ratio NumPy / compiled, and whether the fits agree (same chosen parameters and
iteration counts, largest table difference). Also: ``exp`` in ns per element (NumPy's
against the loop's polynomial), the one-off cost of each compiled loop in a fresh process
(as every sweep worker pays it: the extension's import; numba's import and cache load), and
what each costs to compile (the extension built by setuptools with pyproject.toml's flags;
numba on an empty cache), CPU seconds.

    .venv/bin/python benchmarks/em_engines.py [--datasets 5] [--rounds 5] [--no-save]

Results go to ``benchmarks/results.json`` (key ``em_engines``).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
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
from orl_cli.estimators.em_compiled import run as RUN  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402

ENGINES = ("numpy", "compiled", "numba")


def cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if "Model name" in ln)
    except (OSError, StopIteration):
        return platform.processor() or "unknown"


def exp_ns() -> dict:
    """ns per element (CPU) of np.exp and of the compiled loop's vexp, best of 5: on 2 000
    elements, in cache as in the loop (M U of one problem is 100-1 000), and on 10^6."""
    from orl_cli.estimators.em_compiled import vexp

    res = {}
    for n in (2000, 10**6):
        x = -30.0 * np.random.default_rng(1).random(n)
        out = np.empty(n)
        vexp(x, out)
        reps = max(20, 10**7 // n)
        calls = {
            "numpy": lambda x=x, out=out: np.exp(x, out=out),
            "compiled": lambda x=x, out=out: vexp(x, out),
        }
        for name, f in calls.items():
            best = np.inf
            for _ in range(5):
                c0 = time.process_time()
                for _ in range(reps):
                    f()
                best = min(best, (time.process_time() - c0) / reps)
            res[f"{name}_exp_ns_{n}"] = best / n * 1e9
    return res


SMALL_FIT = (
    "import numpy as np; from orl_cli.estimators.components import em_fit; "
    "rng = np.random.default_rng(0); c = rng.integers(0, 3, (1, 8, 36)).astype(float); "
    "em_fit(c, rng.normal(size=(8, 2)), 2, [1.0], seed=0)"
)


def use_numba() -> None:
    """The 'compiled' engine with the numba kernel in place of the C extension."""
    import em_numba

    import orl_cli.estimators.em_compiled as E

    E.run = em_numba.run


def fresh_process_cost() -> dict:
    """CPU and wall seconds of a fresh interpreter that runs a small softmax EM fit on each
    compiled loop (numba's cache loaded, not compiled: warmed first), minus those of one that
    only imports numpy and orl's estimators."""
    base = "import numpy, orl_cli.estimators.components"
    codes = {
        "base": base,
        "compiled": SMALL_FIT,
        "numba": f"import sys; sys.path.insert(0, {str(HERE)!r}); import em_engines; "
        f"em_engines.use_numba(); {SMALL_FIT}",
    }
    probe = (
        "import resource, sys, time; t = time.perf_counter(); exec(sys.argv[1]); "
        "r = resource.getrusage(resource.RUSAGE_SELF); "
        "print(r.ru_utime + r.ru_stime, time.perf_counter() - t)"
    )
    env = {**os.environ, "ORL_EM": "compiled"}
    subprocess.run([sys.executable, "-c", codes["numba"]], check=True, env=env)  # the cache
    res = {}
    for name, code in codes.items():
        runs = []
        for _ in range(3):
            out = subprocess.run(
                [sys.executable, "-c", probe, code],
                capture_output=True,
                text=True,
                check=True,
                env=env,
            )
            runs.append([float(v) for v in out.stdout.split()])
        res[name] = np.median(np.array(runs), axis=0)
    out = {}
    for name in ("compiled", "numba"):
        cpu, wall = res[name] - res["base"]
        out[name] = {"extra_cpu_s": float(cpu), "extra_wall_s": float(wall)}
    return out


def compile_cost() -> dict:
    """CPU seconds (of the child processes) to build the C extension as pip does
    (pyproject.toml's ext-modules, setuptools' build_ext, forced) and to compile the numba
    kernel on an empty cache (NUMBA_CACHE_DIR a fresh directory)."""
    import resource
    import tempfile

    def child_cpu():
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    build = (
        "import sys, tomllib; from setuptools import Distribution, Extension; "
        "cfg = tomllib.load(open('pyproject.toml', 'rb'))['tool']['setuptools']['ext-modules'][0]; "
        "ext = Extension(cfg['name'], cfg['sources'], depends=cfg['depends'], "
        "extra_compile_args=cfg['extra-compile-args']); "
        "d = Distribution({'ext_modules': [ext]}); cmd = d.get_command_obj('build_ext'); "
        "cmd.build_temp = sys.argv[1]; cmd.build_lib = sys.argv[1]; cmd.force = True; "
        "cmd.ensure_finalized(); cmd.run()"
    )
    numba = f"import sys; sys.path.insert(0, {str(HERE)!r}); import em_numba; em_numba.warm_cache()"
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        c0 = child_cpu()
        subprocess.run([sys.executable, "-c", build, tmp], cwd=ROOT, check=True,
                       capture_output=True)  # fmt: skip
        res["compiled_cpu_s"] = child_cpu() - c0
        c0 = child_cpu()
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        subprocess.run([sys.executable, "-c", numba], check=True, env=env)
        res["numba_cpu_s"] = child_cpu() - c0
    return res


def estimator(name: str, ds):
    kw = dict(observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=0)
    return ComponentModel(n_components=2, **kw) if name == "Comp(2)" else ComponentCV(**kw)


def fit(name, ds, engine):
    import orl_cli.estimators.em_compiled as E

    os.environ["ORL_EM"] = "numpy" if engine == "numpy" else "compiled"
    if engine == "numba":
        use_numba()
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        est = estimator(name, ds).fit(ds.X, ds.y)
        return est, time.process_time() - c0, time.perf_counter() - t0
    finally:
        E.run = RUN


def measure(name: str, data, rounds: int) -> dict:
    cpu = {e: np.zeros((rounds, len(data))) for e in ENGINES}
    wall = {e: np.zeros((rounds, len(data))) for e in ENGINES}
    fits = {}
    for e in ENGINES:  # warm-up, and the fits compared
        fits[e] = [fit(name, ds, e)[0] for ds in data]
    for r in range(rounds):
        order = ENGINES if r % 2 == 0 else ENGINES[::-1]
        for i, ds in enumerate(data):
            for e in order:
                _, cpu[e][r, i], wall[e][r, i] = fit(name, ds, e)
    row = {"method": name, "datasets": len(data)}
    for e, key in (("compiled", ""), ("numba", "numba_")):
        a, b = fits["numpy"], fits[e]
        row[f"{key}same_choices_and_n_iter"] = sum(
            x.chosen_params() == y.chosen_params() and x.n_iter_ == y.n_iter_
            for x, y in zip(a, b, strict=True)
        )
        row[f"{key}max_table_diff"] = max(
            float(np.abs(x.table_ - y.table_).max()) for x, y in zip(a, b, strict=True)
        )
    per_ds = np.median(cpu["numpy"], axis=0) / np.median(cpu["compiled"], axis=0)
    for e in ENGINES:
        per_fit = cpu[e].mean(axis=1)  # one round's mean over the datasets
        row[f"{e}_cpu_ms"] = {
            "median": 1e3 * float(np.median(per_fit)),
            "min": 1e3 * float(per_fit.min()),
            "max": 1e3 * float(per_fit.max()),
        }
        row[f"{e}_wall_ms"] = 1e3 * float(np.median(wall[e].mean(axis=1)))
    row["ratio_median"] = row["numpy_cpu_ms"]["median"] / row["compiled_cpu_ms"]["median"]
    row["ratio_per_dataset_min"] = float(per_ds.min())
    row["ratio_per_dataset_max"] = float(per_ds.max())
    row["numba_over_compiled"] = row["numba_cpu_ms"]["median"] / row["compiled_cpu_ms"]["median"]
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    saved = os.environ.get("ORL_EM")
    entry = {"cpu": cpu_name(), "load_start": os.getloadavg()[0]}
    from orl_cli.estimators.em_compiled import _emloop

    entry["isa"] = _emloop.isa()
    entry["compile"] = compile_cost()
    entry["fresh_process"] = fresh_process_cost()
    fp, cc = entry["fresh_process"], entry["compile"]
    print(
        f"{entry['cpu']} ({entry['isa']} code); load {entry['load_start']:.2f}; compile: C "
        f"{cc['compiled_cpu_s']:.1f} s CPU, numba {cc['numba_cpu_s']:.1f} s; a fresh process "
        f"pays {fp['compiled']['extra_cpu_s']:.2f} s CPU for the C loop, "
        f"{fp['numba']['extra_cpu_s']:.2f} s for numba's (cache loaded)"
    )
    rows = []
    try:
        with threadpool_limits(limits=1):
            entry["exp"] = exp_ns()
            x = entry["exp"]
            print(
                f"exp, ns per element: NumPy {x['numpy_exp_ns_2000']:.2f} (2 000 elements), "
                f"{x['numpy_exp_ns_1000000']:.2f} (10^6); compiled {x['compiled_exp_ns_2000']:.2f}"
                f", {x['compiled_exp_ns_1000000']:.2f}"
            )
            world = load_world()
            for dim in (2, 10):
                data = [sample_dataset(world, 200, s, obs_dim=dim) for s in range(args.datasets)]
                for name in ("Comp(2)", "Comp(CV)"):
                    r = {"obs_dim": dim, **measure(name, data, args.rounds)}
                    rows.append(r)
                    n, c, nb = (r[f"{e}_cpu_ms"] for e in ENGINES)
                    print(
                        f"{dim:>2}-D {name:<8} NumPy {n['median']:6.1f} ms ({n['min']:.1f}-"
                        f"{n['max']:.1f}), compiled {c['median']:6.1f} ms ({c['min']:.1f}-"
                        f"{c['max']:.1f}), numba {nb['median']:6.1f} ms CPU per fit: "
                        f"{r['ratio_median']:.2f}x (per dataset {r['ratio_per_dataset_min']:.2f}-"
                        f"{r['ratio_per_dataset_max']:.2f}), numba / C "
                        f"{r['numba_over_compiled']:.2f}; same choices and n_iter "
                        f"{r['same_choices_and_n_iter']}/{r['datasets']} (numba "
                        f"{r['numba_same_choices_and_n_iter']}), tables within "
                        f"{r['max_table_diff']:.1e}"
                    )
    finally:
        if saved is None:
            os.environ.pop("ORL_EM", None)
        else:
            os.environ["ORL_EM"] = saved
    entry["rows"] = rows
    if not args.no_save:
        save_entry("em_engines", entry)
    return 0


if __name__ == "__main__":
    sys.exit(main())
