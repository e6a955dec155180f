"""Time orl's estimators against straightforward reference implementations (``naive.py``).

On the default world with N transitions (default 200) and 2-D (or ``--dim 10``) observations,
this times the fit of Single task, Comp(1), Comp(2) (n_init=10), Comp(CV) (5 folds x 9 grid
points x 10 restarts, plus the refit) and Sim(CV), ours against the naive version (restarts in
a Python loop, scikit-learn LogisticRegression M-steps, GridSearchCV), and the planning plus
exact evaluation of one model. It reports the KL to the true model of both on the same data
(they climb the same objective from the same start points, so they should agree), writes the
table to ``benchmarks/results.json`` (one entry per observation dimension) and prints PASS/MISS
against the targets (Comp(2) fit <= 20 ms, Comp(CV) <= 250 ms, medians). It never fails on a
MISS.

Timings are medians of ``time.perf_counter`` over repeats, after one warm-up run (ours only;
the naive fits are too slow to warm up). By default everything runs with BLAS and OpenMP
limited to one thread (``--threads 1``, threadpoolctl): on this 2-core machine the libraries'
default of 2 threads each makes these tiny matrix operations *slower* (OpenBLAS and OpenMP
threads spin against each other; the naive Comp(2) goes from ~6 s to ~70 s). Ours is also
timed with the libraries' default threads (column "ours dflt"), which is what a user gets:
orl's ``fit`` limits BLAS to one thread itself (``orl_cli/threads.py``), so the two columns
should agree (before that limit, Sim(CV) took 240-360 ms in "ours dflt" on a loaded machine
against 17 ms). ``--threads 0`` leaves the defaults everywhere (slow for the naive fits).

    .venv/bin/python benchmarks/bench.py            # 2-D, full (several minutes: naive CV)
    .venv/bin/python benchmarks/bench.py --quick    # fewer repeats
    .venv/bin/python benchmarks/bench.py --dim 10   # 10-D observations
    .venv/bin/python benchmarks/bench.py --profile  # plus a cProfile of our Comp(CV)
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import platform
import pstats
import subprocess
import sys
import time
import warnings
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import scipy
import sklearn
from threadpoolctl import threadpool_limits

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import naive  # noqa: E402

from orl_cli.datasets.dataset import sample_dataset  # noqa: E402
from orl_cli.estimators import ComponentCV, ComponentModel, Pooled, SimilarityCV, SingleTask  # noqa: E402
from orl_cli.planning.metrics import kl_divergence, policy_value  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402

TARGETS_MS = {"Comp(2)": 20.0, "Comp(CV)": 250.0}
KL_AGREE = 1e-3
RESULTS = HERE / "results.json"


def median_ms(fn, repeats: int, warmup: int = 1):
    """(median ms, all ms, last result) of fn() over repeats, after warmup unrecorded calls."""
    out = None
    for _ in range(warmup):
        out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), times, out


def table_of(est, ds):
    """(n_learnable, 4, 9) estimated outcome probabilities of every learnable pair."""
    p = est.predict_proba(ds.pair_tasks())
    return p.reshape(ds.world.n_learnable, 4, 9)


def chosen(est):
    """Hyper-parameters in effect: orl's chosen_params(), or a GridSearchCV's best_params_."""
    if hasattr(est, "chosen_params"):
        return est.chosen_params()
    p = getattr(est, "best_params_", {})
    if "n_components" in p:  # GridSearchCV over the naive Comp(M)
        return {"M": int(p["n_components"]), "reg": float(p["reg"])}
    return {k: float(v) for k, v in p.items()}


def gridsearch_comp(rkw, seed):
    """GridSearchCV over orl's ComponentModel with ComponentCV's grid, folds and tie order."""
    from sklearn.model_selection import GridSearchCV, KFold

    grid = {"n_components": [1, 2, 3], "reg": [1.0, 1e-1, 1e-3]}
    cv = KFold(5, shuffle=True, random_state=seed)
    return GridSearchCV(ComponentModel(**rkw), grid, cv=cv, error_score="raise")


def limits(threads: int):
    return threadpool_limits(limits=threads) if threads > 0 else contextlib.nullcontext()


def git_state():
    def run(*cmd):
        try:
            r = subprocess.run(cmd, cwd=HERE.parent, capture_output=True, text=True, timeout=10)
            return r.stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return None

    dirty = run("git", "status", "--porcelain", "--", "orl_cli")
    return {"commit": run("git", "rev-parse", "HEAD"), "orl_cli_dirty": bool(dirty)}


def run_bench(args):
    world = load_world()
    ds = sample_dataset(world, args.n, args.seed, obs_dim=args.dim)
    X, y, obs, n_tasks = ds.X, ds.y, ds.observations, ds.regions.n_tasks
    truth = world.true_outcome_probs
    kw = dict(observations=obs, n_tasks=n_tasks)
    rkw = dict(kw, random_state=args.seed)
    # the naive EM runs with our EM settings (restarts, tol, max_iter, smoothing)
    em = {k: ComponentModel().get_params()[k] for k in ("n_init", "tol", "max_iter", "smoothing")}
    rep = 3 if args.quick else args.repeats
    nrep = 1 if args.quick else args.naive_repeats

    methods = [
        ("Single task", lambda: SingleTask(**kw), lambda: naive.NaiveSingleTask(**kw), nrep),
        ("Comp(1)", lambda: Pooled(**kw), lambda: naive.NaivePooled(**kw), nrep),
        (
            "Comp(2)",
            lambda: ComponentModel(n_components=2, reg=1e-3, **rkw),
            lambda: naive.NaiveComponentModel(n_components=2, reg=1e-3, **em, **rkw),
            nrep,
        ),
        ("Comp(CV)", lambda: ComponentCV(**rkw), "naive_cv", 1),
        # the same selection driven by scikit-learn over orl's own Comp(M): 45 fold fits plus
        # a refit, one after another; the batched ComponentCV exists because of this row
        ("Comp(CV) by GridSearchCV", lambda: gridsearch_comp(rkw, args.seed), None, 0),
        ("Sim(CV)", lambda: SimilarityCV(**rkw), "sklearn_sim_cv", nrep),
    ]
    rows, ours_tables = [], {}
    for label, make_ours, make_naive, naive_reps in methods:
        print(f"  {label}: ours ...", end="", flush=True)
        with warnings.catch_warnings(), limits(args.threads):
            warnings.simplefilter("ignore")
            ours_ms, ours_all, est = median_ms(lambda mo=make_ours: mo().fit(X, y), rep)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dflt_ms, _, _ = median_ms(lambda mo=make_ours: mo().fit(X, y), rep)
        ours_tables[label] = table_of(est, ds)
        row = {
            "method": label,
            "ours_ms": ours_ms,
            "ours_ms_all": ours_all,
            "ours_default_threads_ms": dflt_ms,
            "kl_ours": kl_divergence(truth, ours_tables[label]),
            "chosen_ours": chosen(est),
        }
        if make_naive == "naive_cv" and args.skip_naive_cv:
            make_naive = None
        if make_naive is not None:
            print(" naive ...", end="", flush=True)
            if make_naive == "naive_cv":

                def fit_naive():
                    return naive.naive_component_cv(
                        X,
                        y,
                        obs,
                        n_tasks=n_tasks,
                        seed=args.seed,
                        n_init=em["n_init"],
                        tol=em["tol"],
                        max_iter=em["max_iter"],
                    )
            elif make_naive == "sklearn_sim_cv":

                def fit_naive():
                    return naive.sklearn_similarity_cv(X, y, obs, n_tasks=n_tasks, seed=args.seed)
            else:

                def fit_naive(mn=make_naive):
                    return mn().fit(X, y)

            with warnings.catch_warnings(), limits(args.threads):
                warnings.simplefilter("ignore")
                naive_ms, naive_all, nest = median_ms(fit_naive, naive_reps, warmup=0)
            kl_naive = kl_divergence(truth, table_of(nest, ds))
            row.update(
                naive_ms=naive_ms,
                naive_ms_all=naive_all,
                speedup=naive_ms / ours_ms,
                kl_naive=kl_naive,
                abs_dkl=abs(row["kl_ours"] - kl_naive),
                chosen_naive=chosen(nest),
            )
        print(" done", flush=True)
        rows.append(row)

    # planning on one estimated model (Comp(2)) and exact evaluation on the truth
    probs = ours_tables["Comp(2)"]
    with limits(args.threads):
        plan_ms, plan_all, value = median_ms(lambda: policy_value(world, probs), rep)
    with warnings.catch_warnings():
        dflt_ms, _, _ = median_ms(lambda: policy_value(world, probs), rep)
    rows.append(
        {
            "method": "Plan+eval (Comp(2) model)",
            "ours_ms": plan_ms,
            "ours_ms_all": plan_all,
            "ours_default_threads_ms": dflt_ms,
            "value": value,
        }
    )
    return em, rows, rep, nrep


def fmt(x, spec):
    width = int(spec.split(".")[0])
    return "-".rjust(width) if x is None else format(x, spec)


def print_table(rows, args):
    head = (
        f"{'method':<26}{'ours ms':>10}{'ours dflt':>11}{'naive ms':>12}{'speed-up':>10}"
        f"{'KL ours':>10}{'KL naive':>10}{'|dKL|':>10}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['method']:<26}{fmt(r['ours_ms'], '10.2f')}"
            f"{fmt(r.get('ours_default_threads_ms'), '11.2f')}"
            f"{fmt(r.get('naive_ms'), '12.1f')}{fmt(r.get('speedup'), '9.1f')}"
            f"{'x' if r.get('speedup') else ' '}"
            f"{fmt(r.get('kl_ours'), '10.4f')}{fmt(r.get('kl_naive'), '10.4f')}"
            f"{fmt(r.get('abs_dkl'), '10.1e')}"
        )
    for r in rows:
        if r.get("chosen_ours") and "(CV)" in r["method"]:
            print(
                f"  {r['method']} chosen: ours {r['chosen_ours']}"
                + (f", naive {r['chosen_naive']}" if "chosen_naive" in r else "")
            )
        if "value" in r:
            print(f"  {r['method']}: value from S = {r['value']:.4f}")
    thr = f"{args.threads} thread(s)" if args.threads > 0 else "library default threads"
    print(
        f"  'ours ms' and 'naive ms' with BLAS/OpenMP at {thr}; "
        "'ours dflt' with the libraries' default threads."
    )


def check_targets(rows):
    out = []
    by = {r["method"]: r for r in rows}
    for label, target in TARGETS_MS.items():
        r = by[label]
        for col, name in (("ours_ms", "ours"), ("ours_default_threads_ms", "ours dflt")):
            ok = r[col] <= target
            out.append(
                {"method": label, "column": name, "ms": r[col], "target_ms": target, "pass": ok}
            )
            verdict = "PASS" if ok else "MISS"
            print(f"  {verdict}  {label:<9} {name:<9} {r[col]:8.1f} ms (target <= {target:g} ms)")
    r = by["Comp(2)"]
    if "abs_dkl" in r:
        ok = r["abs_dkl"] <= KL_AGREE
        verdict = "PASS" if ok else "MISS"
        print(f"  {verdict}  Comp(2) |KL ours - KL naive| = {r['abs_dkl']:.1e} (<= {KL_AGREE:g})")
        out.append({"method": "Comp(2)", "column": "abs_dkl", "value": r["abs_dkl"], "pass": ok})
    return out


def profile_component_cv(args, top=25):
    """cProfile of our ComponentCV on the benchmark dataset; prints the top functions."""
    world = load_world()
    ds = sample_dataset(world, args.n, args.seed, obs_dim=args.dim)
    est = ComponentCV(
        observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=args.seed
    )
    with warnings.catch_warnings(), limits(args.threads):
        warnings.simplefilter("ignore")
        est.fit(ds.X, ds.y)
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(3):
            est.fit(ds.X, ds.y)
        pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    print(s.getvalue())


def spread_over_datasets(args, k: int) -> dict:
    """Our Comp(2) and Comp(CV) medians on k datasets (seeds 0..k-1): EM iteration counts,
    hence times, vary from one dataset to the next, so one dataset alone can mislead."""
    world = load_world()
    out = {"Comp(2)": [], "Comp(CV)": []}
    with warnings.catch_warnings(), limits(args.threads):
        warnings.simplefilter("ignore")
        for seed in range(k):
            ds = sample_dataset(world, args.n, seed, obs_dim=args.dim)
            kw = dict(observations=ds.observations, n_tasks=ds.regions.n_tasks, random_state=seed)
            c2 = median_ms(lambda d=ds, k=kw: ComponentModel(n_components=2, **k).fit(d.X, d.y), 5)
            cv = median_ms(lambda d=ds, k=kw: ComponentCV(**k).fit(d.X, d.y), 3)
            out["Comp(2)"].append(c2[0])
            out["Comp(CV)"].append(cv[0])
    summary = {}
    for label, ms in out.items():
        summary[label] = {
            "median_ms": float(np.median(ms)),
            "min_ms": min(ms),
            "max_ms": max(ms),
            "ms": ms,
            "target_ms": TARGETS_MS[label],
        }
        print(
            f"  {label:<9} over {k} datasets: median {np.median(ms):7.1f} ms "
            f"(range {min(ms):.1f}-{max(ms):.1f}; target <= {TARGETS_MS[label]:g} ms)"
        )
    return summary


def save(rows, targets, args, rep, nrep, t_start, load_start):
    data = {}
    if RESULTS.exists():
        with contextlib.suppress(ValueError, OSError):
            data = json.loads(RESULTS.read_text())
    data.setdefault("runs", {})
    data["schema_version"] = 1
    data["runs"][f"dim={args.dim}"] = {
        "generated": datetime.now(UTC).isoformat(timespec="seconds"),
        "settings": {
            "world": "default",
            "n": args.n,
            "obs_dim": args.dim,
            "seed": args.seed,
            "repeats_ours": rep,
            "repeats_naive": nrep,
            "repeats_naive_comp_cv": 1,
            "threads": args.threads,
            "em": args.em,
            "quick": args.quick,
        },
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "sklearn": sklearn.__version__,
            "loadavg_start": load_start,
            "loadavg_end": list(os.getloadavg()),
            "wall_s": time.perf_counter() - t_start,
        },
        "git": git_state(),
        "rows": rows,
        "targets": targets,
        "spread": args.spread_result,
    }
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, RESULTS)
    print(f"wrote {RESULTS.relative_to(HERE.parent)} (entry dim={args.dim})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 repeats for ours, 1 for naive")
    ap.add_argument("--dim", type=int, default=2, choices=(2, 10), help="observation dims")
    ap.add_argument("--n", type=int, default=200, help="number of transitions")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=15, help="repeats of our fits")
    ap.add_argument("--naive-repeats", type=int, default=3, help="(naive Comp(CV): always 1)")
    ap.add_argument("--threads", type=int, default=1, help="BLAS/OpenMP threads; 0 = default")
    ap.add_argument("--skip-naive-cv", action="store_true", help="skip the slow naive Comp(CV)")
    ap.add_argument("--profile", action="store_true", help="also cProfile our Comp(CV)")
    ap.add_argument("--no-save", action="store_true", help="do not write results.json")
    ap.add_argument("--datasets", type=int, default=10, help="datasets for the spread; 0 = none")
    args = ap.parse_args(argv)

    t_start, load_start = time.perf_counter(), list(os.getloadavg())
    print(
        f"orl benchmark: default world, N={args.n}, {args.dim}-D observations, seed {args.seed}, "
        f"{os.cpu_count()} CPUs, load average {load_start[0]:.2f}"
    )
    em, rows, rep, nrep = run_bench(args)
    args.em = em
    print(f"\nmedian of {rep} (ours) / {nrep} (naive; naive Comp(CV): 1) runs\n")
    print_table(rows, args)
    print()
    targets = check_targets(rows)
    args.spread_result = None
    if args.datasets > 0:
        print()
        args.spread_result = spread_over_datasets(args, args.datasets)
    if not args.no_save:
        save(rows, targets, args, rep, nrep, t_start, load_start)
    if args.profile:
        print("\ncProfile of our Comp(CV) (3 fits, sorted by own time):")
        profile_component_cv(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
