"""Running experiment sweeps: one task = one dataset, every method fitted and evaluated.

Tasks run on joblib (loky) locally or on a dask.distributed cluster; results come back to the
calling process, which writes each finished task atomically into the store as it arrives, so
an interrupted sweep keeps everything finished and a rerun skips it. A task's numbers depend
only on its seeds, never on the backend, the number of workers or the order of completion.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from . import __version__
from .errors import OrlError
from .estimators import fit_dataset, parse_method
from .experiments import Spec, method_seed, task_seed
from .metrics import kl_divergence, optimal_value, policy_value
from .rewards import estimate_rewards
from .store import ResultStore
from .threads import one_thread

BACKENDS = ("loky", "dask")


def run_task(spec: Spec, key: tuple[int, int, int]) -> list[dict]:
    """Draw the task's dataset, fit and evaluate every method; one row per method.

    BLAS runs single-threaded in every task, whatever the backend (``orl_cli/threads.py``).
    """
    with one_thread():
        if getattr(spec, "kind", "offline") == "online":  # one agent run (online_spec.py)
            from .online_spec import run_online_task

            return run_online_task(spec, key)
        return _run_task(spec, key)


def _run_task(spec: Spec, key: tuple[int, int, int]) -> list[dict]:
    obs_dim, n, run = key
    world = spec.world()
    ss = task_seed(spec, n, run)
    ds, truth = spec.task_data(obs_dim, n, run)
    rewards = estimate_rewards(ds)
    seed = method_seed(spec, n, run)
    opt = optimal_value(world, truth=truth) if "value" in spec.metrics else None
    rows = []
    for label in spec.methods:
        method = parse_method(label)
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            probs, est = fit_dataset(ds, method, seed=seed)
        t1 = time.perf_counter()
        kl = kl_divergence(truth, probs) if "kl" in spec.metrics else None
        value = (
            policy_value(world, probs, truth=truth, rewards=rewards)
            if "value" in spec.metrics
            else None
        )
        t2 = time.perf_counter()
        rows.append(
            {
                "experiment": spec.name,
                "obs_kind": spec.obs_kind,
                "obs_dim": obs_dim,
                "n": n,
                "run": run,
                "method": method.label,
                "kl": kl,
                "value": value,
                "optimal_value": opt,
                "params": json.dumps(est.chosen_params(), sort_keys=True),
                "converged": getattr(est, "converged_", None),
                "n_iter": getattr(est, "n_iter_", None),
                "warnings": "; ".join(sorted({str(w.message) for w in caught})) or None,
                "data_seed": json.dumps(list(ss.entropy)),
                "method_seed": seed,
                "fit_seconds": t1 - t0,
                "eval_seconds": t2 - t1,
                "version": __version__,
                "spec_fingerprint": spec.fingerprint,
            }
        )
    return rows


@dataclass
class SweepReport:
    total: int
    skipped: int
    computed: int
    interrupted: bool = False


def _loky(spec, keys, jobs) -> Iterable:
    from joblib import Parallel, delayed

    par = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    return par(delayed(_keyed)(spec, k) for k in keys)


def _dask(spec, keys, jobs, scheduler) -> Iterable:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise OrlError(
            "--backend dask needs the dask extra: pip install 'orl[dask]' "
            "(or pip install 'dask[distributed]')"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise OrlError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None
        cluster = None
    else:
        cluster = LocalCluster(
            n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        futures = client.map(_keyed, [spec] * len(keys), keys, pure=False)
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _keyed(spec, key):
    return key, run_task(spec, key)


def check_options(jobs: int, backend: str) -> None:
    """The sweep options' one-line errors, for the CLI to raise before it draws anything."""
    if backend not in BACKENDS:
        raise OrlError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")
    if jobs < 1:
        raise OrlError(f"--jobs {jobs}: give at least 1")


def run_sweep(
    spec: Spec,
    store: ResultStore,
    *,
    run_id: str = "main",
    jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    on_start: Callable[[int, int], None] | None = None,
    on_task: Callable[[tuple], None] | None = None,
) -> SweepReport:
    """Run every task of ``spec`` not yet in ``store``; write each as it finishes.

    ``on_start(total, skipped)`` and ``on_task(key)`` feed a progress display. A
    KeyboardInterrupt stops dispatching and is re-raised after the finished tasks are stored.
    """
    check_options(jobs, backend)
    done = store.open(spec, run_id)  # each task file is read once, here
    keys = spec.tasks()
    todo = [k for k in keys if k not in done]
    report = SweepReport(total=len(keys), skipped=len(keys) - len(todo), computed=0)
    if on_start:
        on_start(report.total, report.skipped)
    if not todo:
        return report
    if jobs == 1 and backend == "loky":
        results = (_keyed(spec, k) for k in todo)
    elif backend == "loky":
        results = _loky(spec, todo, jobs)
    else:
        results = _dask(spec, todo, jobs, scheduler)
    try:
        for key, rows in results:
            for row in rows:
                row["run_id"] = run_id
            store.write_task(spec, run_id, key, rows)
            report.computed += 1
            if on_task:
                on_task(key)
    except KeyboardInterrupt:
        report.interrupted = True
        close = getattr(results, "close", None)
        if close:
            close()
        raise SweepInterrupted(report) from None
    return report


class SweepInterrupted(Exception):
    """Raised after Ctrl-C, once the finished tasks are safely stored."""

    def __init__(self, report: SweepReport):
        super().__init__("interrupted")
        self.report = report


def stable_columns(df):
    """The columns that must agree between runs of the same sweep (all but timings)."""
    from .store import TIMING_COLUMNS

    return df.drop(columns=list(TIMING_COLUMNS))


__all__ = ["run_sweep", "run_task", "SweepInterrupted", "stable_columns"]
