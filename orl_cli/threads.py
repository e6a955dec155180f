"""BLAS and OpenMP at one thread while orl computes.

orl's matrix products are small (a few hundred rows): with the libraries' default of one
thread per core, OpenBLAS and OpenMP threads spin against each other and a fit gets slower,
up to 15 times on a loaded 2-core machine (``benchmarks/bench.py``, column "ours dflt"). One
thread also makes the arithmetic, hence the results, the same whatever the machine's thread
settings and whichever process (loky or dask worker, or the caller's) runs a task.
scikit-learn's KMeans limits its BLAS the same way inside ``fit``.
"""

from __future__ import annotations

import functools

from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None


def one_thread():
    """A context manager limiting BLAS/OpenMP to one thread (cheap: the libraries are
    looked up once per process)."""
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1)


def single_threaded(func):
    """Decorator: run ``func`` under ``one_thread()``."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with one_thread():
            return func(*args, **kwargs)

    return wrapper
