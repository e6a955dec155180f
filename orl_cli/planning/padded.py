"""The padded rows of a small world's model: what ``solve.py`` plans with below 1000 states.

Row ``l * A + a`` of a model has K slots (in a grid world the 9 displacements); slot k leads
to learnable state ``next[row, k]`` (-1 where the episode ends) with probability
``probs[row, k]`` (0 where the episode ends, and in unused slots). Where the slots lead is the
same for every model of a world (``Layout``, kept per world by ``solve.world_slots``); only the
probabilities are a model's own (``Padded``). From them, with no SciPy COO-to-CSR conversion
and no fancy row indexing of a CSR matrix (the overhead that made up most of a small world's
plan):

- ``action_major_csr``: the action-major CSR of the Bellman sweeps, its structure taken from
  the layout (one gather of the probabilities per model);
- ``solve_banded``: the exact values of a policy, I - gamma P_pi assembled in LAPACK's banded
  layout (one ``bincount``) and solved by gbsv. A grid world's learnable states are row-major,
  so one step moves at most about a grid row in index: the band of the paper's 15x15 world is
  14 on either side of its 168 states (0.08 ms a solve, against 0.38 ms by SuperLU).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

# the widest band (kl + ku) solved as banded, wider ones by SuperLU: a 33x33 grid (32 + 32) is
# the largest small world; Taxi's 80 + 80 would take gbsv 20 ms against SuperLU's 0.6 ms
BAND_MAX = 64


@dataclass(frozen=True)
class Layout:
    """Where the slots of a model's rows lead: ``next`` (n_states * A, K), the learnable
    index of each slot's next state, -1 where the episode ends or the slot is unused."""

    next: np.ndarray
    n_actions: int

    @property
    def n_states(self) -> int:
        return len(self.next) // self.n_actions

    @cached_property
    def action_major(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The CSR structure of the action-major rows (``a * n_states + l``) over every slot
        that does not end the episode: (flat, indices, indptr, row), ``flat`` the position
        of each entry in the flattened slots (state-major), ``row`` its action-major row."""
        n_rows, K = self.next.shape
        order = np.arange(n_rows).reshape(-1, self.n_actions).T.ravel()
        nxt = self.next[order]
        keep = nxt >= 0
        flat = (order[:, None] * K + np.arange(K))[keep]
        row = np.broadcast_to(np.arange(n_rows)[:, None], nxt.shape)[keep]
        indptr = np.zeros(n_rows + 1, dtype=np.int32)
        np.cumsum(keep.sum(axis=1), out=indptr[1:])
        return flat, nxt[keep].astype(np.int32), indptr, row

    @cached_property
    def band(self) -> tuple[int, int, np.ndarray] | None:
        """(kl, ku, at): the band of I - gamma P for any probabilities on these slots, and
        where each slot's entry goes in gbsv's (2 kl + ku + 1, n_states) layout (entry (i, j)
        in row kl + ku + i - j of column j; the kl rows above are the LU's fill), as a flat
        index (a slot that ends the episode: the diagonal, with probability 0); None where
        kl + ku > BAND_MAX."""
        n = self.n_states
        here = np.repeat(np.arange(n), self.n_actions)[:, None]
        col = np.where(self.next >= 0, self.next, here)
        off = here - col  # > 0 below the diagonal
        kl, ku = int(off.max()), int(-off.min())
        if kl + ku > BAND_MAX:
            return None
        return kl, ku, (kl + ku + off) * n + col


@dataclass(frozen=True)
class Padded:
    """A model's padded rows: the slots of ``layout`` and their probabilities ``probs``
    (n_states * A, K), C-contiguous, 0 where the slot's ``next`` is -1."""

    layout: Layout
    probs: np.ndarray

    @property
    def next(self) -> np.ndarray:
        return self.layout.next

    def state_major_csr(self) -> sp.csr_matrix:
        """The (n_states * A, n_states) CSR matrix, built as ``sparse_model`` builds a large
        world's (entries of one next state summed, columns sorted)."""
        import scipy.sparse as sp

        nxt, n = self.layout.next, self.layout.n_states
        keep = (nxt >= 0) & (self.probs > 0)
        rows = np.broadcast_to(np.arange(len(nxt))[:, None], nxt.shape)
        return sp.csr_matrix((self.probs[keep], (rows[keep], nxt[keep])), shape=(len(nxt), n))


def padded_of(P: sp.csr_matrix, n_actions: int) -> Padded:
    """The padded rows of a CSR matrix (as many slots as its fullest row), for a model built
    by hand from ``P``; its layout is its own."""
    P = P.tocsr()
    counts = np.diff(P.indptr)
    row = np.repeat(np.arange(P.shape[0]), counts)
    slot = np.arange(len(row)) - np.repeat(P.indptr[:-1], counts)
    width = max(int(counts.max(initial=0)), 1)
    nxt, probs = np.full((P.shape[0], width), -1), np.zeros((P.shape[0], width))
    nxt[row, slot], probs[row, slot] = P.indices, P.data
    return Padded(Layout(nxt, n_actions), probs)


def action_major_csr(pad: Padded) -> sp.csr_matrix:
    """The rows of ``pad`` action-major, as CSR: the entries of each row in slot order and
    those of probability 0 left out (as ``sparse_model``'s CSR leaves them). Where a row's
    slots lead to distinct states in ascending order (``solve.world_slots`` sorts them), this
    is ``P[order]`` entry for entry."""
    import scipy.sparse as sp

    flat, indices, indptr, row = pad.layout.action_major
    data = pad.probs.ravel().take(flat)
    keep = data > 0
    if keep.all():
        indices, indptr = indices.copy(), indptr.copy()  # the model's own: nothing shared
    else:
        data, indices = data[keep], indices[keep]
        counts = np.bincount(row[keep], minlength=len(indptr) - 1)
        indptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int32)
    shape = (len(indptr) - 1, pad.layout.n_states)
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def solve_banded(pad: Padded, rows: np.ndarray, b: np.ndarray, gamma: float) -> np.ndarray | None:
    """Solve (I - gamma P_pi) V = b, P_pi the padded rows ``rows``, by banded LU with partial
    pivoting (LAPACK gbsv); None where the layout's band is wider than BAND_MAX or gbsv
    finds the matrix singular (the caller then takes SuperLU). ``b`` is overwritten."""
    if pad.layout.band is None:
        return None
    from scipy.linalg.lapack import dgbsv

    kl, ku, at = pad.layout.band
    n = pad.layout.n_states
    ab = np.bincount(at[rows].ravel(), pad.probs[rows].ravel() * -gamma, (2 * kl + ku + 1) * n)
    ab = ab.reshape(2 * kl + ku + 1, n)
    ab[kl + ku] += 1.0  # the identity
    _, _, V, info = dgbsv(kl, ku, ab, b, overwrite_ab=1, overwrite_b=1)
    if info != 0:
        return None
    V += 0.0  # -0.0 (a state that earns nothing) to 0.0, as SuperLU gives it
    return V
