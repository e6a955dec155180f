"""Scale benchmarks: planning against QuantEcon, Sim(CV) and Comp(CV) on large worlds with
their peak memory, ``orl eval`` on a large world, and the start-up of ``orl fit/eval/data``.

Worlds are ``orl world random --size K --seed 0`` (15: the paper's default world). Every case
that reports memory runs in a child process of its own (peak RSS from ``wait4``, an address
space limit of ``--limit-gb`` as a guard), after building its world and dataset there; a
child that only builds them gives the baseline, so that the fit's own memory per region can be
stated; data generation's arrays are measured by ``tracemalloc`` (NumPy reports its buffers).
Timings of orl against a peer are interleaved (ours, theirs, ours, ...) and reported as median
(min-max).

    .venv/bin/python benchmarks/scale.py                   # 15x15 and 100x100 (~1 min)
    .venv/bin/python benchmarks/scale.py --full            # plus 200x200 (~5 min more)
    .venv/bin/python benchmarks/scale.py --full --compare  # plus orl compare at N = 1e6

Peers: QuantEcon's ``DiscreteDP`` in state-action form on the same sparse model (plus one
absorbing state for the mass that leaves the chain) with the same stop rule (sup-norm change
below 1e-10, from v = 0); for policy iteration, its modified policy iteration (k = 20) at the
same epsilon; for Sim(CV), the dense computation it replaced (``naive.dense_similarity_cv``).
Results go to ``benchmarks/results.json`` (key ``scale``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from orl_cli.datasets.dataset import sample_dataset, save_dataset  # noqa: E402
from orl_cli.utils.atomic import write_text_atomic  # noqa: E402
from orl_cli.world.files import load_world
from orl_cli.world.layouts import random_layout  # noqa: E402
from orl_cli.world.worlds import World

RESULTS = HERE / "results.json"
N_OF_SIZE = {15: 200, 100: 50_000, 200: 200_000}
VI_TOL = 1e-10
ORL = str(Path(sys.executable).with_name("orl"))


def world_of(size: int) -> World:
    return load_world() if size == 15 else World(random_layout(size, 0))


def spread(xs) -> dict:
    return {"median": float(np.median(xs)), "min": float(min(xs)), "max": float(max(xs))}


def fmt(s: dict, unit="ms", scale=1e3) -> str:
    digits = 2 if unit == "s" else 1
    lo, mid, hi = (f"{s[k] * scale:.{digits}f}" for k in ("min", "median", "max"))
    return f"{mid} ({lo}-{hi}) {unit}"


# --- planning -------------------------------------------------------------------------------
def quantecon_ddp(model):
    """DiscreteDP of our sparse model: learnable states plus one absorbing 'ended' state."""
    import scipy.sparse as sp
    from quantecon.markov import DiscreteDP

    n = model.n_states
    leak = np.maximum(1.0 - np.asarray(model.P.sum(axis=1)).ravel(), 0.0)
    end = sp.csr_matrix(([1.0], ([0], [n])), shape=(1, n + 1))
    Q = sp.vstack([sp.hstack([model.P, sp.csr_matrix(leak[:, None])]), end]).tocsr()
    s = np.append(np.repeat(np.arange(n), 4), n)
    a = np.append(np.tile(np.arange(4), n), 0)
    return DiscreteDP(np.append(model.r, 0.0), Q, model.gamma, s_indices=s, a_indices=a)


def bench_planning(size: int, repeats: int) -> dict:
    from orl_cli.planning.solve import SparseModel, policy_iteration, sparse_model, value_iteration

    w = world_of(size)
    model = sparse_model(w, w.true_outcome_probs)
    ddp = quantecon_ddp(model)
    eps = VI_TOL * 2 * model.gamma / (1 - model.gamma)  # quantecon's tol = eps (1-b) / (2b)
    v0 = np.zeros(model.n_states + 1)
    times = {"orl_vi": [], "qe_vi": [], "orl_pi": [], "qe_mpi": []}
    for _ in range(repeats):  # interleaved; a fresh model each time (no cached row order)
        fresh = SparseModel(model.P, model.r, model.gamma, model.start)
        t0 = time.perf_counter()
        V, pol_vi = value_iteration(fresh, tol=VI_TOL)
        t1 = time.perf_counter()
        res = ddp.value_iteration(v_init=v0, epsilon=eps, max_iter=10**6)
        t2 = time.perf_counter()
        fresh = SparseModel(model.P, model.r, model.gamma, model.start)
        V_pi, pol_pi = policy_iteration(fresh)
        t3 = time.perf_counter()
        mpi = ddp.modified_policy_iteration(epsilon=eps, k=20)
        t4 = time.perf_counter()
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            times[key].append(dt)
    return {
        "size": size,
        "n_states": int(model.n_states),
        "repeats": repeats,
        **{k: spread(v) for k, v in times.items()},
        "vi_iterations": int(res.num_iter),
        "vi_max_abs_diff": float(np.abs(V - res.v[:-1]).max()),
        "pi_vs_qe_mpi_max_abs_diff": float(np.abs(V_pi - mpi.v[:-1]).max()),
        "pi_vs_qe_mpi_policies_differ": int((pol_pi != mpi.sigma[:-1]).sum()),
    }


# --- children: one fit, one dataset, one command ----------------------------------------------
def child_fit(size: int, n: int, method: str) -> dict:
    import warnings

    import naive

    from orl_cli.estimators import parse_method

    w = world_of(size)
    ds = sample_dataset(w, n, 0)
    X, y, obs, n_tasks = ds.X, ds.y, ds.observations, ds.regions.n_tasks
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if method == "none":  # the baseline: the same imports, world and dataset
            chosen = {}
        elif method == "dense Sim(CV)":
            _, best, _ = naive.dense_similarity_cv(X, y, obs, n_tasks, 0)
            chosen = {"sigma": best}
        else:
            est = parse_method(method).make(obs, n_tasks=n_tasks, seed=0).fit(X, y)
            chosen = est.chosen_params()
    return {"seconds": time.perf_counter() - t0, "chosen": chosen, "U": len(obs)}


def child_data(size: int, n: int) -> dict:
    w = world_of(size)
    sample_dataset(w, 10, 0)  # imports and the world's tables, before tracing
    tracemalloc.start()
    t0 = time.perf_counter()
    ds = sample_dataset(w, n, 0)
    seconds = time.perf_counter() - t0
    _, traced = tracemalloc.get_traced_memory()
    return {"seconds": seconds, "traced_bytes": traced, "n": ds.n}


def run_child(args: list[str], limit_gb: float = 8.0) -> dict:
    """Run a command (``--child ...``: this script) in a child process: its JSON output (for
    this script), wall time, CPU time (user + system) and peak RSS, all of this child alone."""

    def guard():
        limit = int(limit_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    ours = args[0] == "--child"
    cmd = [sys.executable, __file__, *args] if ours else args
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, preexec_fn=guard)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        text, error = out.read().decode(), err.read().decode()
    if proc.returncode != 0:
        return {"error": (error.strip().splitlines() or ["failed"])[-1], "wall_s": wall}
    info = json.loads(text.splitlines()[-1]) if ours else {}
    cpu = usage.ru_utime + usage.ru_stime
    return {**info, "wall_s": wall, "cpu_s": cpu, "peak_rss_bytes": usage.ru_maxrss * 1024}


def bench_fits(sizes, limit_gb, full: bool) -> list[dict]:
    """Sim(CV) and Comp(CV) per size; the dense Sim(CV) at 15x15 (and 100x100 with --full:
    a minute and 2 GB; at 200x200 its (U, U) kernels do not fit)."""
    rows = []
    for size in sizes:
        n = N_OF_SIZE[size]
        base = run_child(["--child", "fit", str(size), str(n), "none"], limit_gb)
        dense = size == 15 or (full and size == 100)
        methods = ["Sim(CV)", "Comp(CV)"] + (["dense Sim(CV)"] if dense else [])
        for method in methods:
            print(f"  {method} {size}x{size}, N = {n} ...", end="", flush=True)
            r = run_child(["--child", "fit", str(size), str(n), method], limit_gb)
            r.update(size=size, n=n, method=method, dataset_peak_rss_bytes=base["peak_rss_bytes"])
            secs, mb = r.get("seconds", float("nan")), r.get("peak_rss_bytes", 0) / 2**20
            print(f" {secs:.1f} s, {mb:.0f} MB {r.get('error', '')}")
            rows.append(r)
    return rows


def bench_data(size: int, ns, limit_gb) -> dict:
    """Peak memory of drawing N transitions at two N: the slope is bytes per transition."""
    runs = [run_child(["--child", "data", str(size), str(n)], limit_gb) for n in ns]
    slope = (runs[1]["peak_rss_bytes"] - runs[0]["peak_rss_bytes"]) / (ns[1] - ns[0])
    traced = runs[1]["traced_bytes"] / ns[1]
    return {
        "size": size,
        "n": list(ns),
        "runs": runs,
        "rss_bytes_per_transition": slope,
        "traced_bytes_per_transition": traced,
    }


def bench_eval(size: int, limit_gb, tmp: Path) -> dict:
    """``orl eval DIR --model M`` end to end on a size x size world (a Comp(1) model)."""
    d = tmp / f"eval{size}"
    if not (d / "model.parquet").exists():
        save_dataset(sample_dataset(world_of(size), N_OF_SIZE[size], 0), d)
        subprocess.run(
            [ORL, "fit", str(d), "-m", "Comp(1)", "--out", str(d / "model.parquet")],
            check=True,
            capture_output=True,
        )
    runs = [
        run_child([ORL, "eval", str(d), "--model", str(d / "model.parquet")], limit_gb)
        for _ in range(3)
    ]
    return {
        "size": size,
        "n": N_OF_SIZE[size],
        "wall_s": spread([r["wall_s"] for r in runs]),
        "peak_rss_bytes": max(r["peak_rss_bytes"] for r in runs),
    }


def bench_compare(limit_gb, tmp: Path) -> dict:
    """Every method of the paper in one ``orl compare`` on 200x200, N = 1e6."""
    d, n = tmp / "compare200", 1_000_000
    if not (d / "world.json").exists():
        save_dataset(sample_dataset(world_of(200), n, 0), d)
    methods = ["Comp(1)", "Comp(2)", "Comp(3)", "Comp(CV)", "Sim(fixed)", "Sim(CV)", "Single task"]
    cmd = [ORL, "compare", str(d), "--json"] + [a for m in methods for a in ("-m", m)]
    r = run_child(cmd, limit_gb)
    return {"size": 200, "n": n, "methods": methods, **r}


# --- start-up -------------------------------------------------------------------------------
PROBE = """
import importlib, sys
import orl_cli.cli as cli
class WorkBegins(Exception):
    pass
def begin(*a, **k):
    raise WorkBegins
setattr(importlib.import_module({module!r}), {func!r}, begin)
sys.argv = ["orl", *{args!r}]
try:
    cli.main()  # the orl entry point
except WorkBegins:
    sys.exit(0)
sys.exit(3)  # the command never reached its work
"""


def bench_startup(tmp: Path, repeats: int) -> dict:
    """Time from process start to the command's work, the call that reads or draws its data
    (load_dataset, sample_dataset), against ``orl --help``: wall and CPU of the process."""
    d = tmp / "startup"
    if not d.exists():
        save_dataset(sample_dataset(load_world(), 200, 0), d)
    probes = {
        "orl fit": (
            ["fit", str(d), "-m", "Comp(CV)", "--out", str(tmp / "m.parquet")],
            "orl_cli.datasets.dataset",
            "load_dataset",
        ),
        "orl eval": (["eval", str(d)], "orl_cli.datasets.dataset", "load_dataset"),
        "orl data": (
            ["data", "--out", str(tmp / "new")],
            "orl_cli.datasets.dataset",
            "sample_dataset",
        ),
    }
    cmds = {"orl --help": [ORL, "--help"]}
    for name, (args, module, func) in probes.items():
        cmds[name] = [sys.executable, "-c", PROBE.format(module=module, func=func, args=args)]
    wall, cpu = {k: [] for k in cmds}, {k: [] for k in cmds}
    for _ in range(repeats):  # interleaved
        for name, cmd in cmds.items():
            r = run_child(cmd)
            if "error" in r:
                raise RuntimeError(f"{name}: {r['error']}")
            wall[name].append(r["wall_s"])
            cpu[name].append(r["cpu_s"])
    return {k: {"wall_s": spread(wall[k]), "cpu_s": spread(cpu[k])} for k in cmds}


# --- report ---------------------------------------------------------------------------------
def print_report(res: dict):
    print("\nplanning, true model (ms, median (min-max) of interleaved runs)")
    for p in res["planning"]:
        print(
            f"  {p['size']}x{p['size']} ({p['n_states']} states): VI orl {fmt(p['orl_vi'])} vs "
            f"QuantEcon {fmt(p['qe_vi'])} ({p['vi_iterations']} sweeps, |dV| "
            f"{p['vi_max_abs_diff']:.0e}); PI orl {fmt(p['orl_pi'])} vs QuantEcon MPI "
            f"{fmt(p['qe_mpi'])}"
        )
    print("\nfits (one child process each; RSS includes the world and the dataset)")
    for r in res["fits"]:
        if "error" in r:
            print(f"  {r['method']} {r['size']}x{r['size']}: {r['error']}")
            continue
        own = r["peak_rss_bytes"] - r["dataset_peak_rss_bytes"]
        print(
            f"  {r['method']:<14} {r['size']:>3}x{r['size']:<3} N={r['n']:<7} {r['seconds']:7.2f} s"
            f"  peak RSS {r['peak_rss_bytes'] / 2**20:6.0f} MB (world and dataset alone "
            f"{r['dataset_peak_rss_bytes'] / 2**20:.0f} MB; the fit's {own / r['U'] / 1024:.1f}"
            " kB per region)"
        )
    dg = res["data"]
    print(
        f"\ndata generation: {dg['rss_bytes_per_transition']:.0f} B/transition (RSS slope), "
        f"{dg['traced_bytes_per_transition']:.0f} B/transition (arrays)"
    )
    for e in res.get("eval", []):
        print(
            f"orl eval {e['size']}x{e['size']}: {fmt(e['wall_s'], 's', 1)}, "
            f"{e['peak_rss_bytes'] / 2**20:.0f} MB"
        )
    print("start-up, to the call that reads or draws the data, wall / CPU:")
    for k, v in res["startup"].items():
        print(f"  {k:<10} {fmt(v['wall_s'], 's', 1)} / {fmt(v['cpu_s'], 's', 1)}")
    if "compare" in res:
        c = res["compare"]
        print(
            f"orl compare (7 methods) 200x200 N=1e6: {c.get('wall_s', 0):.0f} s, "
            f"{c.get('peak_rss_bytes', 0) / 2**30:.2f} GB {c.get('error', '')}"
        )


KEYS = {"planning": ("size",), "fits": ("size", "method"), "eval": ("size",)}


def save(res: dict):
    """Into results.json's ``scale``: rows of this run replace those of the same case (size,
    method), the others stay (a default run keeps a --full run's 200x200 rows); each row
    says when and at which commit it was measured."""
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {"schema_version": 1}
    old = data.get("scale", {})
    stamp = {"measured": time.strftime("%Y-%m-%dT%H:%M:%S"), "commit": git_head()}
    out = {**old, **{k: v for k, v in res.items() if k not in KEYS}}
    for section, key in KEYS.items():
        new = [{**row, **stamp} for row in res[section]]
        seen = {tuple(r[k] for k in key) for r in new}
        kept = [r for r in old.get(section, []) if tuple(r.get(k) for k in key) not in seen]
        out[section] = sorted(kept + new, key=lambda r: (r["size"], str(r.get("method", ""))))
    for section in ("data", "startup", "compare"):
        if section in res:
            out[section] = {**res[section], **stamp}
    data["scale"] = out
    write_text_atomic(RESULTS, json.dumps(data, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(ROOT)} (key scale)")


def git_head() -> str | None:
    r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return r.stdout.strip() or None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--full", action="store_true", help="also the 200x200 cases")
    ap.add_argument("--compare", action="store_true", help="also orl compare at N = 1e6")
    ap.add_argument("--limit-gb", type=float, default=8.0, help="address space of a child")
    ap.add_argument("--no-save", action="store_true")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, *rest = args.child
        fn = {"fit": child_fit, "data": child_data}[kind]
        print(json.dumps(fn(int(rest[0]), int(rest[1]), *rest[2:]), default=str))
        return 0
    from threadpoolctl import threadpool_limits

    sizes = [15, 100] + ([200] if args.full else [])
    tmp = Path(os.environ.get("TMPDIR", "/tmp")) / "orl-bench-scale"
    tmp.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    res = {"sizes": sizes, "machine": {"cpus": os.cpu_count(), "load_start": os.getloadavg()}}
    print(f"orl scale benchmark: sizes {sizes}, load average {os.getloadavg()[0]:.2f}")
    with threadpool_limits(limits=1):  # both sides at one BLAS thread, as orl's fits are
        res["planning"] = [bench_planning(s, 5 if s < 200 else 3) for s in sizes]
    res["fits"] = bench_fits(sizes, args.limit_gb, args.full)
    res["data"] = bench_data(100, (100_000, 1_000_000), args.limit_gb)
    res["eval"] = [bench_eval(s, args.limit_gb, tmp) for s in sizes if s >= 100]
    res["startup"] = bench_startup(tmp, 5)
    if args.compare:
        res["compare"] = bench_compare(args.limit_gb, tmp)
    res["machine"].update(load_end=os.getloadavg(), wall_s=time.perf_counter() - t0)
    print_report(res)
    if not args.no_save:
        save(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
