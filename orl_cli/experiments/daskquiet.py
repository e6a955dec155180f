"""A dask preload (``LocalCluster(preload=..., preload_nanny=...)``) for orl's local cluster.

The cluster's workers share the terminal's process group, so Ctrl-C reaches them as well as
orl; left alone, each prints a KeyboardInterrupt traceback while orl prints its own one-line
message. They ignore SIGINT instead (orl closes the cluster when it stops), and log only
critical errors: a worker that loses the scheduler while orl shuts the cluster down is no news
(a task's own error still reaches orl, as the task's exception).

A worker process only reaches its preload after seconds of imports: a Ctrl-C in that time (the
cluster still starting) killed it with a traceback, and its nanny's failure printed another
(issue 22). So each nanny, in orl's process, first blocks SIGINT in the thread it runs in
(dask's event loop thread, never Python's main thread, which keeps handling Ctrl-C): the
threads that spawn the worker processes are started from it, and a process starts with the
signal mask of the thread that spawned it, so the worker holds a Ctrl-C pending, unseen, until
its preload ignores it.
"""

from __future__ import annotations

import logging
import signal
import threading


def dask_setup(server) -> None:  # the hook dask calls in each nanny and each worker
    if _is_nanny(server):  # in orl's process
        on_thread = threading.current_thread() is not threading.main_thread()  # not orl's
        if on_thread and hasattr(signal, "pthread_sigmask"):  # POSIX only (not Windows)
            from multiprocessing import resource_tracker

            # launching multiprocessing's tracker unblocks SIGINT in the launching thread (it
            # blocks it around the spawn, then unblocks it, whatever the mask was): launch it
            # now, before the spawn of the worker does
            resource_tracker.ensure_running()
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a worker process
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def _is_nanny(server) -> bool:
    """By its class's name: dask itself is imported in ``cluster.py`` alone."""
    return any(c.__name__ == "Nanny" for c in type(server).__mro__)
