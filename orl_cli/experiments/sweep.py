"""Running experiment sweeps: one task = one dataset, every method fitted and evaluated.

Tasks run on joblib (loky) locally or on a dask.distributed cluster (one for all the sweeps of
an invocation: ``cluster.py``); results come back to the
calling process, which writes each finished task atomically into the store as it arrives, so
an interrupted sweep keeps everything finished and a rerun skips it. A task's numbers depend
only on its seeds, never on the backend, the number of workers or the order of completion.
A spec grown by methods (``store/growth.py``) computes only the rows its stored tasks lack.

Several sweeps of one spec may run at once on one store (other processes, other machines on a
shared filesystem): each claims a task before it dispatches it (``ResultStore.claim``), skips
the tasks others hold, then waits for those and computes any whose holder died; every task is
computed once. SIGTERM is handled like Ctrl-C: finished tasks stay stored, the workers are
stopped, and the report says which signal ended the sweep.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from orl_cli.errors import OrlError, Terminated
from orl_cli.estimators import MethodFits, parse_method
from orl_cli.planning.metrics import kl_divergence, optimal_value, policy_value
from orl_cli.planning.rewards import rewards_for
from orl_cli.store.growth import needed
from orl_cli.store.results import ResultStore
from orl_cli.utils.caught import recorded_warnings
from orl_cli.utils.limits import check_jobs, workers_for
from orl_cli.utils.signals import sigterm_raises
from orl_cli.utils.threads import one_thread
from orl_cli.version import __version__

from .cluster import DaskCluster
from .limits import check_spec
from .offline import Spec, method_seed, task_seed

BACKENDS = ("loky", "dask")
# dask's address forms: PROTOCOL://HOST:PORT (tcp, tls, ws, wss, ucx) or a bare HOST:PORT
SCHEDULER = re.compile(r"((tcp|tls|wss?|ucx)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}")


def run_task(spec: Spec, key: tuple[int, int, int], methods=None) -> list[dict]:
    """Draw the task's dataset, fit and evaluate every method (or only ``methods``, those a
    grown spec adds); one row per method. A method's row is the same whichever others run:
    the dataset and the method seed come from the task key alone.

    BLAS runs single-threaded in every task, whatever the backend (``orl_cli/threads.py``).
    """
    with one_thread():
        if getattr(spec, "kind", "offline") == "online":  # one agent run (``online.py``)
            from .online import run_online_task

            return run_online_task(spec, key)
        return _run_task(spec, key, spec.methods if methods is None else methods)


def _run_task(spec: Spec, key: tuple[int, int, int], methods) -> list[dict]:
    obs_dim, n, run = key
    world = spec.world()
    ss = task_seed(spec, n, run)
    ds, truth = spec.task_data(obs_dim, n, run)
    rewards = rewards_for(ds, spec.rewards)
    seed = method_seed(spec, n, run)
    opt = optimal_value(world, truth=truth) if "value" in spec.metrics else None
    ties = {"ties": spec.ties, "tie_seed": spec.tie_seed(n, run)}
    # a reg path is fitted over the spec's whole list (estimators/batch.py), so the rows a
    # grown task adds are those of a run of the grown spec in one go, to the bit
    fits = MethodFits(ds, [parse_method(label) for label in spec.methods], seed=seed)
    rows, fingerprint = [], spec.fingerprint
    for label in methods:
        method = parse_method(label)
        with recorded_warnings() as caught:
            probs, est, fit_seconds = fits.fit(method)
        t1 = time.perf_counter()
        kl = kl_divergence(truth, probs, world) if "kl" in spec.metrics else None
        value = (
            policy_value(world, probs, truth=truth, rewards=rewards, **ties)
            if "value" in spec.metrics
            else None
        )
        t2 = time.perf_counter()
        _check_not_nan(spec, key, method.label, kl=kl, value=value)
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
                "fit_seconds": fit_seconds,
                "eval_seconds": t2 - t1,
                "version": __version__,
                "spec_fingerprint": fingerprint,
            }
        )
    return rows


def _check_not_nan(spec: Spec, key, label: str, **metrics) -> None:
    """A NaN is never stored as a result: it is an error naming the task and the method."""
    bad = [name for name, v in metrics.items() if v is not None and math.isnan(v)]
    if bad:
        d, n, r = key
        raise OrlError(
            f"{spec.name} task d{d}-n{n}-r{r}: {label} gave {bad[0]} = nan (nothing stored "
            "for this task): report it as a bug, or leave the method out of the spec"
        )


@dataclass
class SweepReport:
    total: int
    skipped: int
    computed: int
    interrupted: bool = False
    by_others: int = 0  # tasks another orl run on the store computed meanwhile
    grown: int = 0  # of the computed tasks, those stored before and given new methods
    rows: int = 0  # rows computed: one per (task, method)
    signal: int | None = None  # what ended an interrupted sweep: SIGINT or SIGTERM


def _loky(spec, keys, jobs) -> Iterable:
    from joblib import delayed

    return loky_parallel(jobs)(delayed(_keyed)(spec, k) for k in keys)


def loky_parallel(jobs: int):
    """joblib's ``Parallel`` on ``jobs`` loky workers that exit with this process
    (``die_with_parent``), giving results as they finish."""
    from joblib import Parallel

    return Parallel(
        n_jobs=jobs,
        backend="loky",
        return_as="generator_unordered",
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    )


PARENT_POLL_SECONDS = 0.1
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int) -> None:
    """A worker initializer: exit as soon as ``parent``, the orl process that started the
    worker, is gone (also if it died while the worker was still starting).

    A SIGKILLed orl runs no clean-up; its loky workers would otherwise wait for work for
    minutes, holding the pool's semaphores and memory-mapping folders (which loky's resource
    tracker removes once the last worker is gone). On Linux the kernel sends the worker SIGKILL
    the moment the thread of ``parent`` that started it ends (``prctl(PR_SET_PDEATHSIG)``;
    loky starts workers from the main thread or its executor's manager thread, which outlive
    them), even while the worker is in a long call that holds the GIL. Elsewhere, and for a
    parent that died before the request, a daemon thread polls the parent id.
    """
    _parent_death_signal(signal.SIGKILL)

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="orl-parent-watch", daemon=True).start()


def _parent_death_signal(signum: int) -> bool:
    """Ask the kernel (Linux) to send ``signum`` to this process when its parent thread ends;
    False where it cannot (another system, a libc without prctl)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    # the arguments after the option are unsigned longs (glibc reads them with va_arg)
    args = (ctypes.c_ulong(int(signum)), *(ctypes.c_ulong(0) for _ in range(3)))
    return prctl(PR_SET_PDEATHSIG, *args) == 0


def _stop_loky_workers() -> None:
    """Kill the reusable loky pool, so no worker outlives an interrupted sweep (SIGTERM
    reaches only this process; Ctrl-C reaches the workers too, through the terminal)."""
    from joblib.externals.loky import get_reusable_executor

    with contextlib.suppress(Exception):  # already broken or never started
        get_reusable_executor().shutdown(wait=True, kill_workers=True)


def stop_workers() -> None:
    """Stop the warm loky workers once no sweep is left to run (if any were started)."""
    module = sys.modules.get("joblib.externals.loky.reusable_executor")
    executor = getattr(module, "_executor", None)
    if executor is not None:
        with contextlib.suppress(Exception):
            executor.shutdown(wait=True)


def _keyed(spec, item):
    """A work item (key, the methods it needs or None for all) -> (key, its new rows)."""
    key, methods = item
    return key, run_task(spec, key, methods)


def check_options(jobs: int, backend: str, scheduler: str | None = None) -> None:
    """The sweep options' one-line errors, for the CLI to raise before it draws anything."""
    if backend not in BACKENDS:
        raise OrlError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")
    check_jobs(jobs)
    if scheduler is not None and backend != "dask":
        raise OrlError(f"--scheduler needs --backend dask (the {backend} backend runs locally)")
    if scheduler is not None and not SCHEDULER.fullmatch(scheduler):
        raise OrlError(
            f"--scheduler {scheduler!r} is not a dask scheduler address: give "
            "tcp://HOST:PORT (or tls://HOST:PORT for a scheduler with TLS)"
        )


def check_sweeps(specs, jobs: int, backend: str, scheduler: str | None = None) -> None:
    """Everything of ``orl run`` that can be refused before a store is touched: the options,
    then each spec's task count and memory (``limits.check_spec``)."""
    check_options(jobs, backend, scheduler)
    for spec in specs:
        check_spec(spec, jobs)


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
    cluster: DaskCluster | None = None,
) -> SweepReport:
    """Run every task of ``spec`` not yet in ``store``; write each as it finishes.

    ``on_start(total, skipped)`` and ``on_task(key)`` feed a progress display (``on_task``
    also for a task another process stored meanwhile). A KeyboardInterrupt or SIGTERM stops
    dispatching, stops the workers and raises ``SweepInterrupted`` once the finished tasks
    are stored. ``cluster``: the dask backend's cluster, shared with other sweeps of the
    caller (who closes it); None starts one for this sweep alone, if it has work.
    """
    check_options(jobs, backend, scheduler)
    check_spec(spec, jobs)
    with sigterm_raises(), contextlib.ExitStack() as stack:
        if backend != "dask":
            cluster = None
        elif cluster is None:
            cluster = stack.enter_context(DaskCluster(jobs, scheduler))
        stored = store.open(spec, run_id)  # each task file is read once, here
        keys = spec.tasks()
        todo = [k for k in keys if needed(spec, stored.get(k)) != ()]
        report = SweepReport(total=len(keys), skipped=len(keys) - len(todo), computed=0)
        if on_start:
            on_start(report.total, report.skipped)
        claims: set = set()  # claimed, not yet written: released whatever happens
        ours = (__version__, spec.fingerprint)  # what every task's rows must carry
        results = iter(())
        try:
            while todo:
                others: list = []
                mine = _claimed(store, spec, run_id, todo, claims, others, report, on_task)
                results = _results(spec, mine, len(todo), jobs, cluster)
                for key, rows in results:
                    _check_computed_alike(spec, ours, key, rows)
                    for row in rows:
                        row["run_id"] = run_id
                    store.write_task(spec, run_id, key, rows)
                    _unclaim(store, spec, run_id, claims, key)
                    report.computed += 1
                    report.rows += len(rows)
                    report.grown += int(key in stored)
                    if on_task:
                        on_task(key)
                todo = _wait_for_others(store, spec, run_id, others, report, on_task)
        except KeyboardInterrupt as exc:
            report.interrupted = True
            report.signal = signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT
            with contextlib.suppress(Exception):  # joblib's generator removes its temp folder
                results.close()
            if backend == "loky" and jobs > 1:
                _stop_loky_workers()
            raise SweepInterrupted(report) from None
        finally:
            with contextlib.suppress(Exception):  # after an error: cancel what is queued
                getattr(results, "close", lambda: None)()
            for key in list(claims):
                _unclaim(store, spec, run_id, claims, key)
    return report


def _check_computed_alike(spec, ours: tuple[str, str], key, rows: list[dict]) -> None:
    """A task computed elsewhere (a dask worker on another machine) with another orl version
    or other world or data files at the spec's paths is refused before it is stored: it
    would mix results the store keeps apart by fingerprint."""
    theirs = {(r["version"], r["spec_fingerprint"]) for r in rows}
    if theirs - {ours}:
        version, print_ = sorted(theirs - {ours})[0]
        raise OrlError(
            f"{spec.name} task {key}: a worker computed it with orl {version} and spec "
            f"fingerprint {print_}, this process has orl {ours[0]} and {ours[1]}: install the "
            "same orl on every worker and give them the spec's world and data files at the "
            "same paths (nothing stored for this task)"
        )


def _unclaim(store, spec, run_id, claims: set, key) -> None:
    claims.discard(key)
    store.release(spec, run_id, key)


def _results(spec, keys: Iterator, n: int, jobs: int, cluster) -> Iterable:
    """(key, rows) of each work item (key, methods) of ``keys`` (a lazy iterator: loky and
    the single-process path claim a task only when they dispatch it), in the order they
    finish; on ``cluster`` (dask) if there is one."""
    if cluster is not None:
        return cluster.map(_keyed, spec, keys)
    jobs = workers_for(jobs, n)
    if jobs == 1:
        return (_keyed(spec, k) for k in keys)
    return _loky(spec, keys, jobs)


def _claimed(store, spec, run_id, keys, claims: set, others: list, report, on_task) -> Iterator:
    """The work items (key, the methods it needs) this process claims (keys added to
    ``claims``), each with its dead writers' temporary files removed; keys another process
    holds go to ``others``; a key stored meanwhile counts as theirs. What a task needs is
    read under its claim, so no row is computed twice. Consumed lazily, maybe by a
    dispatching thread."""
    for key in keys:
        if not store.claim(spec, run_id, key):
            others.append(key)
            continue
        claims.add(key)
        methods = needed(spec, store.methods_in(spec, run_id, key))
        if methods == ():  # stored since open() looked
            _unclaim(store, spec, run_id, claims, key)
            report.by_others += 1
            if on_task:
                on_task(key)
            continue
        store.remove_temps(spec, run_id, key)
        yield key, methods


def _wait_for_others(store, spec, run_id, keys, report, on_task) -> list:
    """Wait for each task another process held; the ones it left undone (it died or was
    stopped) come back, to be claimed and computed here."""
    left = []
    for key in keys:
        store.claim(spec, run_id, key, block=True)
        try:
            if needed(spec, store.methods_in(spec, run_id, key)) == ():
                report.by_others += 1
                if on_task:
                    on_task(key)
            else:
                left.append(key)
        finally:
            store.release(spec, run_id, key)
    return left


class SweepInterrupted(Exception):
    """Raised after Ctrl-C, once the finished tasks are safely stored."""

    def __init__(self, report: SweepReport):
        super().__init__("interrupted")
        self.report = report


def stable_columns(df):
    """The columns that must agree between runs of the same sweep (all but timings)."""
    from orl_cli.store.taskfiles import TIMING_COLUMNS

    return df.drop(columns=list(TIMING_COLUMNS))


__all__ = [
    "check_sweeps",
    "run_sweep",
    "run_task",
    "SweepInterrupted",
    "Terminated",
    "stable_columns",
]
