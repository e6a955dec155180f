"""One dask cluster for a whole invocation: every spec of ``orl run`` shares it.

A local ``LocalCluster`` takes seconds to start and stop; an ``orl run`` of several specs
starts one (or connects one ``Client`` to an external ``--scheduler``) the first time a spec
has work, grows it if a later spec has more tasks than it has workers (never beyond
``--jobs``), and closes it once, at the end, also after an error or Ctrl-C. A fully resumed
store never starts it. Results come back to the calling process, which writes the store: the
workers never touch it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator

from orl_cli.errors import OrlError
from orl_cli.utils.limits import workers_for
from orl_cli.utils.signals import signals_deferred


def _refused_at_once(address: str) -> None:
    """A tcp:// scheduler that refuses the connection is an error now: dask's Client would
    retry it for its whole timeout (10 s) before saying the same."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:  # beyond 0..65535
        raise OrlError(
            f"--scheduler {address}: the port is not one of 0..65535: give the scheduler's "
            "address, e.g. tcp://host:8786"
        ) from None
    if parts.scheme != "tcp" or not parts.hostname or port is None:
        return  # other protocols, or no port: dask's own connect decides
    try:
        socket.create_connection((parts.hostname, port), timeout=5).close()
    except ConnectionRefusedError as exc:
        raise OrlError(f"cannot reach the dask scheduler at {address}: {exc}") from None
    except OSError:
        return  # a timeout or no route: dask's connect, with its own timeout, reports it


class DaskCluster:
    """A lazily started dask client (local cluster or external scheduler), a context manager.

    Parameters
    ----------
    jobs : int
        Most workers of the local cluster (ignored with ``scheduler``: its workers decide).
    scheduler : str, optional
        An external scheduler's address (``tcp://HOST:PORT``); None starts a local cluster
        on 127.0.0.1.

    Examples
    --------
    >>> with DaskCluster(jobs=2) as cluster:  # doctest: +SKIP
    ...     for key, rows in cluster.map(_keyed, spec, keys):
    ...         ...
    """

    def __init__(self, jobs: int, scheduler: str | None = None):
        self.jobs = jobs
        self.scheduler = scheduler
        self.cluster = None  # the LocalCluster, once started (None with a scheduler)
        self.client = None
        self.workers = 0  # the local cluster's size asked for so far

    def __enter__(self) -> DaskCluster:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def started(self) -> bool:
        return self.client is not None

    def connect(self, n_todo: int):
        """The client, started now if this is the first work; a local cluster grows to
        ``workers_for(jobs, n_todo)`` workers if it has fewer."""
        if self.client is None:
            self._start(n_todo)
        elif self.cluster is not None and workers_for(self.jobs, n_todo) > self.workers:
            self.workers = workers_for(self.jobs, n_todo)
            self.cluster.scale(self.workers)  # the new workers get local_cluster's options
        return self.client

    def _start(self, n_todo: int) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise OrlError(
                "--backend dask needs the dask extra: pip install 'orl[dask]' "
                "(or pip install 'dask[distributed]')"
            ) from None
        if self.scheduler:
            import logging

            # losing the scheduler is orl's one-line error (_result), not dask's log lines
            logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
            _refused_at_once(self.scheduler)
            try:
                self.client = Client(self.scheduler, timeout="10s")
                return
            except (OSError, TimeoutError, ValueError) as exc:
                raise OrlError(
                    f"cannot reach the dask scheduler at {self.scheduler}: {exc}"
                ) from None
        self.workers = workers_for(self.jobs, n_todo)
        try:
            # a cluster closed half-started prints tracebacks (a nanny failing, a worker
            # process finding its pipe closed): Ctrl-C or SIGTERM now stops it once it is up
            with signals_deferred():
                self.cluster = local_cluster(LocalCluster, self.workers)
                self.client = Client(self.cluster)
        except BaseException:
            if self.cluster is None:  # failed, or a second signal: no reference to close it
                close_leftover_clusters()
            raise  # with a reference, close() closes it (the caller's 'with')

    def map(self, fn: Callable, spec, keys: Iterable) -> Iterator:
        """``fn(spec, key)`` of every key, yielded as each finishes. All keys are taken
        before any is submitted (each was claimed on the way); closing the generator early
        (Ctrl-C, a task's error) cancels what is still queued, and leaves the cluster up."""
        keys = list(keys)
        if not keys:
            return
        client = self.connect(len(keys))  # says how to install dask if it is missing
        from dask.distributed import as_completed

        futures = client.map(fn, [spec] * len(keys), keys, pure=False)
        try:
            for fut in as_completed(futures):
                yield _result(fut)
        finally:
            queued = [f for f in futures if not f.done()]
            if queued:
                with contextlib.suppress(Exception):  # a cluster already gone runs nothing
                    client.cancel(queued)

    def close(self) -> None:
        """Close the client, then the local cluster (if any was started); idempotent."""
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        with contextlib.suppress(Exception):  # already lost: nothing left to close
            if client is not None:
                client.close()
        with contextlib.suppress(Exception):
            if cluster is not None:
                cluster.close()


def close_leftover_clusters() -> None:
    """Close, quietly, any local cluster dask still knows of (one interrupted as it started),
    and take dask's own exit hook away: at exit it would close such a cluster again and print
    some 30 lines of traceback after orl's one-line 'interrupted:' message (issue 22)."""
    import atexit

    from distributed.deploy import spec

    for c in list(getattr(spec.SpecCluster, "_instances", ())):
        with contextlib.suppress(BaseException):
            c.close(timeout=2)
    atexit.unregister(spec.close_clusters)


def _result(fut):
    """A finished task's result, or its own exception; losing it to the cluster (scheduler
    gone, workers that kept dying under it) is a one-line error that says how to resume."""
    from concurrent.futures import CancelledError

    from distributed import KilledWorker
    from distributed.comm import CommClosedError

    try:
        return fut.result()
    except (CancelledError, KilledWorker, CommClosedError) as exc:
        reason = (str(exc).strip().splitlines() or [""])[0]
        raise OrlError(
            f"the dask cluster lost a task ({type(exc).__name__}: {reason}): check the "
            "scheduler and its workers, then run the same command again to resume (the "
            "finished tasks are stored)"
        ) from None


@contextlib.contextmanager
def cluster_for(backend: str, jobs: int, scheduler: str | None = None):
    """A ``DaskCluster`` for the dask backend (closed on leaving), None for loky."""
    if backend != "dask":
        yield None
        return
    with DaskCluster(jobs, scheduler) as cluster:
        yield cluster


def local_cluster(LocalCluster, workers: int):
    """A local dask cluster on 127.0.0.1 with no dashboard (no HTTP port opened), quiet:
    its workers ignore SIGINT, also while they start (``daskquiet``), so Ctrl-C reaches this
    process alone and prints one line."""
    import copy
    import logging

    import dask

    logging.getLogger("distributed").setLevel(logging.ERROR)  # no shutdown chatter
    with no_http():
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.CRITICAL,  # a task's error still reaches us as an exception
            preload=["orl_cli.experiments.daskquiet"],
            preload_nanny=["orl_cli.experiments.daskquiet"],
            # the workers' config as of now, also for the ones scale() adds later (a nanny
            # gives its worker dask's config of the moment, merged with this)
            config={"distributed": copy.deepcopy(dask.config.get("distributed"))},
        )


def no_http():
    """dask's config for the local cluster's scheduler and workers: they always listen for
    HTTP (the scheduler on port 8787 by default); serve nothing there, and only on 127.0.0.1
    like the scheduler and the workers themselves."""
    import dask

    routes = {"distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}
    return dask.config.set(routes)
