"""Kernel-weighted sums of eq. 2 without a (U, U) matrix: tiles of the kernel, every width at once.

For the U observed regions, Sim(sigma) needs ``sum_v k(u, v) c_v`` for every region u, with
k(u, v) = exp(-||phi(u) - phi(v)||^2 / sigma^2) (eq. 3) and c_v a row of columns of counts
(the 36 cells of one fit, or those of every cross-validation fold side by side). The kernel
is built one tile of ``TILE`` (rows, columns) at a time: a tile of squared distances, computed
once, becomes the tile of the kernel of every sigma, and one product multiplies them all with
the matching rows of the counts. A tile is small enough to stay in the CPU's cache between
those steps (1.5 times as fast, on a 200x200 world, as blocks of whole rows, which go through
memory at every step). Peak memory is (1 + S) tiles plus the result, linear in U; each entry
is the one the whole (U, U) kernel gives up to rounding (~1e-16 relative), so tiling is exact.

The kernel is not truncated: on the paper's observations (two classes 3 sqrt(2) apart, std
0.75) 0.03% of the pairs of a 100x100 world have a kernel value below 1e-12 at sigma = 1.5
(1.4% in 10-D) and none at sigma = 10 (all above 0.26): a sparse kernel of the pairs that
matter would hold nearly all of them (a 3000-region sample of random_layout(100, 0)).
"""

from __future__ import annotations

import numpy as np

TILE = (64, 4096)  # (regions u, regions v) of one tile: 2 MB of float64


def used_columns(columns: np.ndarray) -> np.ndarray:
    """Indices of the columns that are non-zero in some row (the others sum to 0)."""
    return np.flatnonzero(np.asarray(columns).any(axis=0))


def kernel_sums(obs, sigmas, columns, tile: tuple[int, int] | None = None) -> np.ndarray:
    """(S, U, C) array: ``K_s @ columns`` for each of the S kernel widths ``sigmas``.

    Parameters
    ----------
    obs : (U, K) observations phi(u).
    sigmas : the S kernel widths of eq. 3 (positive).
    columns : (U, C) values to weight, e.g. the used cells of every fold side by side.
    tile : (rows, columns) of the kernel computed at once (default ``TILE``).
    """
    # here, not at import: scipy.spatial costs ~0.1-0.2 s of start-up that Comp fits do not need
    from scipy.spatial.distance import cdist

    obs = np.asarray(obs, dtype=float)
    cols = np.ascontiguousarray(columns, dtype=float)
    U, C, S = len(cols), cols.shape[1], len(sigmas)
    rows, width = TILE if tile is None else tile
    scale = [-1.0 / float(s) ** 2 for s in sigmas]
    out = np.zeros((S, U, C))
    buffers = {}  # per tile shape (2 or 4 shapes): reused, as fresh pages cost a page fault each
    for lo in range(0, U, rows):
        hi = min(lo + rows, U)
        for v0 in range(0, U, width):
            v1 = min(v0 + width, U)
            shape = (hi - lo, v1 - v0)
            if shape not in buffers:
                buffers[shape] = (
                    np.empty(shape),
                    np.empty((S, *shape)),
                    np.empty((S * shape[0], C)),
                )
            d, k, part = buffers[shape]
            cdist(obs[lo:hi], obs[v0:v1], "sqeuclidean", out=d)
            for s in range(S):
                np.multiply(d, scale[s], out=k[s])
                np.exp(k[s], out=k[s])
            np.matmul(k.reshape(S * shape[0], shape[1]), cols[v0:v1], out=part)
            out[:, lo:hi] += part.reshape(S, shape[0], C)
    return out
