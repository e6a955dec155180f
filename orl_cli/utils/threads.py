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
import sys
import threading

import numpy  # noqa: F401  (numpy's BLAS is loaded before the libraries are looked up)
from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None
_with_scipy = False  # whether SciPy's BLAS was loaded when the libraries were looked up
_lock = threading.Lock()


def one_thread():
    """A context manager limiting BLAS/OpenMP to one thread, restoring the previous setting
    on exit (cheap: the libraries are looked up once per process, and again once SciPy's
    BLAS has been loaded).

    The setting belongs to the libraries, not to a thread: fits running at the same time in
    several threads of one process can undo each other's limit on exit (a matter of speed,
    not of the numbers). Run parallel fits in processes, as ``orl run`` does (loky workers,
    dask workers with one thread each).
    """
    global _controller, _with_scipy
    with _lock:
        # SciPy is not imported for it (~0.2 s at start-up that Comp and Sim do not need);
        # once something has loaded it, its BLAS is looked up too
        scipy_now = "scipy.linalg" in sys.modules
        if _controller is None or (scipy_now and not _with_scipy):
            _controller, _with_scipy = ThreadpoolController(), scipy_now
    return _controller.limit(limits=1)


def single_threaded(func):
    """Decorator: run ``func`` under ``one_thread()``."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with one_thread():
            return func(*args, **kwargs)

    return wrapper
