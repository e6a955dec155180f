"""The compiled EM loop of Comp(M) with softmax gating (issue 21): one C function
(``_emloop.c``, built by ``pip install`` as the extension ``orl_cli.estimators._emloop``) runs
every problem of an ``em_fit`` (folds x grid points x restarts), each to its own convergence,
over small per-problem arrays that stay in cache. This module is its Python face: it lays the
arrays out as the C code reads them.

It is the procedure of ``components.py`` and ``gating.py`` problem by problem, step for step:
the E-step; the beta M-step (smoothed counts); the gating's M-step, one Newton step on Q from
the current alpha, else 1/2, 1/4, 1/8 of it, else the Boehning bound step, else none (only a
step that raises Q); a SQUAREM extrapolation every third iteration, kept only where it raises
the objective; stop when the objective gains less than ``tol`` per transition, or at
``max_iter``. The NumPy loop stays the reference (``ORL_EM=numpy`` or
``em_fit(..., engine="numpy")`` forces it); ``tests/estimators/test_em_compiled.py`` holds the
two to the same choices and iteration counts and to 1e-10 on tables.

The exponentials are a branch-free polynomial (Cody-Waite reduction, degree-12 Taylor, the
power of two built in the exponent bits) that the compiler vectorises on AVX2 as on AVX-512:
NumPy's float64 ``exp`` is scalar libm on machines without AVX-512 (about 5.6 ns per element
on the Zen 3 of the issue, the polynomial about 1.5 ns). Its relative error is below 1e-15;
it underflows to exactly 0 where libm does (below -745.13).

Why C and not numba (which ran this loop before): numba compiled it in 30-35 s of CPU on a
cold cache, in every fresh clone and whenever the module changed, and loading its cache cost
each process about 1 s; gcc builds the extension in about 2 s at install and it loads in
milliseconds (docs/performance.md, "The compiled EM loop"). Where the extension could not be
built (no C compiler at install), ``available()`` is False and em_fit runs the NumPy loop.
"""

from __future__ import annotations

import sys

import numpy as np

try:
    import orl_cli.estimators._emloop as _emloop
except ImportError:  # built by pip install; absent where no compiler was found
    _emloop = None


def available() -> bool:
    """Whether the compiled loop was built (``pip install`` compiles ``_emloop.c``)."""
    return _emloop is not None


def vexp(x: np.ndarray, out: np.ndarray) -> None:
    """out[:] = exp(x) with the loop's own exponential (x, out: float64, C-contiguous)."""
    _emloop.vexp(_c(x), out)


def _c(a, dtype=np.float64):
    """a as a C-contiguous, writeable array of dtype: the layout the C code reads."""
    return np.require(a, dtype, ["C_CONTIGUOUS", "WRITEABLE"])


def run(cT, w_fold, X, fold, regs, steps, tol_abs, lam, n_actions, M, n_cells, max_iter, *,
        R0=None, beta0=None, alpha0=None, record=False):  # fmt: skip
    """The arrays of every problem after EM (``_emloop.c``'s fit_problems): (beta, alpha, R, obj,
    converged, n_iter, hist). cT (F, U, n_cells) counts of the regions with data in some
    fold, X (U, d) their design (intercept first)."""
    F, U, _ = cT.shape
    cells = np.flatnonzero(cT.any(axis=(0, 1))).astype(np.int64)
    ct = _c(np.swapaxes(cT[..., cells], -1, -2))  # (F, C, U): a region's counts contiguous
    X = _c(X)
    d = X.shape[1]
    ti, tj = np.triu_indices(d)
    XXT = np.ascontiguousarray((X[:, ti] * X[:, tj]).T)
    B = len(fold)
    warm = R0 is None
    if warm:
        R0 = np.zeros((1, M, U))
    else:
        beta0, alpha0 = np.zeros((1, M, n_cells)), np.zeros((1, M, d))
    out = (
        np.empty((B, M, n_cells)),
        np.empty((B, M, d)),
        np.empty((B, M, U)),
        np.empty(B),
        np.zeros(B, dtype=np.bool_),
        np.zeros(B, dtype=np.int64),
        np.empty((max_iter if record else 1, B)),
    )
    shapes = (B, F, U, len(cells), M, n_cells, d, len(ti), len(R0), n_actions, max_iter)
    _emloop.fit_problems(
        ct, cells, _c(w_fold), np.ascontiguousarray(X.T), XXT, _c(ti, np.int64),
        _c(tj, np.int64), _c(fold, np.int64), _c(regs), _c(steps), _c(tol_abs), _c(R0),
        _c(beta0), _c(alpha0), *out, *map(int, shapes), int(warm), int(record), float(lam),
    )  # fmt: skip
    return out


if __name__ == "__main__":  # make install's check
    if available():
        print(f"em_compiled: the compiled EM loop is built ({_emloop.isa()} code runs here)")
        sys.exit(0)
    print(
        "em_compiled: the compiled EM loop was NOT built (no C compiler when pip installed orl?):"
        " em_fit runs its NumPy loop, 2-3x slower; install gcc and run make install again",
        file=sys.stderr,
    )
    sys.exit(1)
