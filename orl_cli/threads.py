"""BLAS and OpenMP at one thread while orl computes.

orl's matrix products are small (a few hundred rows): with the libraries' default of one
thread per core, OpenBLAS and OpenMP threads spin against each other and a fit gets slower,
up to 15 times on a loaded 2-core machine (``benchmarks/bench.py``, column "ours dflt"). One
thread also makes the arithmetic, hence the results, the same whatever the machine's thread
settings and whichever process (loky or dask worker, or the caller's) runs a task.
scikit-learn's KMeans limits its BLAS the same way inside ``fit``.
"""

from __future__ import annotations

import contextlib
import functools
import threading

from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None
_lock = threading.Lock()
_depth = 0  # how many callers, in any thread, are inside one_thread()
_limit = None  # the active threadpoolctl limit, restored when the last caller leaves


@contextlib.contextmanager
def one_thread():
    """Limit BLAS/OpenMP to one thread while inside (cheap: the libraries are looked up once
    per process). The limit is process-wide, so it is counted: it starts with the first
    caller in and ends with the last one out, whichever threads they run in."""
    global _controller, _depth, _limit
    with _lock:
        if _controller is None:
            _controller = ThreadpoolController()
        if _depth == 0:
            _limit = _controller.limit(limits=1)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _limit.restore_original_limits()
                _limit = None


def single_threaded(func):
    """Decorator: run ``func`` under ``one_thread()``."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with one_thread():
            return func(*args, **kwargs)

    return wrapper
