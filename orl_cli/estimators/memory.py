"""Memory estimates of fits, checked before a fit allocates (``check_fit``).

Upper bounds on the arrays the estimators allocate, checked against what runs: for every
method on random 15x15, 100x100 and 200x200 worlds, ``benchmarks/memory_estimates.py`` keeps
estimate / measured peak RSS between 0.8 and 3 (table in docs/performance.md). ``fit_bytes``
is what a fit adds to a process that holds its dataset (what ``check_fit`` asks of the memory
available); ``fit_peak_bytes`` is the whole ``orl fit`` process (the interpreter, the world,
the dataset, the fit), what a sweep's worker needs. The limit and the message are
``utils/limits.py``'s ``check_memory``.
"""

from __future__ import annotations

from orl_cli.utils.limits import (
    FIT_BYTES_PER_TRANSITION,
    FLOAT,
    PROCESS_BYTES,
    check_memory,
    dataset_bytes,
    world_bytes,
)

from .base import N_CELLS
from .components import N_INIT, ComponentModel
from .crossval import M_GRID, N_FOLDS, REG_GRID, SIGMA_GRID, ComponentCV, SimilarityCV
from .kernel import TILE
from .similarity import Similarity

# the fitted table, the model's rows (state, action, next state, probability) and the
# Parquet file written from them, per task (measured ~2.2 kB at 100x100, rounded up)
MODEL_BYTES_PER_TASK = 4096
SCIPY_BYTES = 32 * 2**20  # scipy.spatial, imported by the kernel (measured 28 MB of RSS)


def fit_bytes(
    method,
    n_regions: int,
    n_tasks: int,
    obs_dim: int,
    n: int,
    levels: int = 3,
    path: int = 1,
    cells: int = N_CELLS,
):
    """Peak bytes that fitting ``method`` (a parsed ``Method``) on n transitions adds to a
    process holding its dataset; ``path``: the Comp(M) methods of its reg path, fitted in one
    EM loop (``estimators/batch.py``).

    n_regions observed regions of obs_dim features (integer levels 0..levels-1 when the
    observations are discrete), n_tasks tasks in all (regions plus pairs in no region). CV
    methods count their folds and grids (the label's, else DESIGN.md's). ``cells``: actions x
    outcomes of the world (a grid world's 4 x 9).
    """
    cls, p = method.cls, method.params
    u = n_regions
    table = cells * FLOAT * n_tasks  # one (n_tasks, n_actions, n_outcomes) table
    total = FIT_BYTES_PER_TRANSITION * n + MODEL_BYTES_PER_TASK * n_tasks
    if cls is SimilarityCV:
        k, s = int(p.get("n_folds", N_FOLDS)), len(p.get("sigmas", SIGMA_GRID))
        # the folds' counts, their columns side by side, one candidate's fold tables, every
        # sigma's full-data sums, then the refit; the kernel sums of every sigma and fold
        total += (3 * k + s + 1) * table + SCIPY_BYTES + kernel_bytes(u, s, k * cells)
    elif cls is Similarity:
        total += 2 * table + SCIPY_BYTES + kernel_bytes(u, 1, cells)
    elif cls is ComponentCV:
        k = int(p.get("n_folds", N_FOLDS))
        ms, regs = p.get("n_components_grid", M_GRID), p.get("regs", REG_GRID)
        n_init = int(p.get("n_init", N_INIT))
        # the folds' counts, their base tables and the candidate being scored, the region
        # tables of one M's every fold and reg; the EM of the largest M (one M at a time)
        total += 3 * k * table + k * len(regs) * table
        total += max(em_bytes(int(m), u, obs_dim, k * len(regs) * n_init, levels) for m in ms)
    elif cls is ComponentModel:
        n_init = int(p.get("n_init", N_INIT))
        total += 2 * table
        total += em_bytes(int(p["n_components"]), u, obs_dim, n_init * path, levels)
    return total


def kernel_bytes(n_regions: int, n_sigmas: int, columns: int) -> int:
    """``kernel.kernel_sums`` of ``columns`` count columns for ``n_sigmas`` widths: the (S, U,
    C) result and its tiles (never a (U, U) matrix)."""
    rows, width = TILE
    tiles = (1 + n_sigmas) * rows * width + n_sigmas * rows * columns
    return FLOAT * (n_sigmas * n_regions * columns + tiles)


def em_bytes(m: int, n_regions: int, obs_dim: int, problems: int, levels: int) -> int:
    """EM of M components over ``problems`` (folds x grid points x restarts) at once."""
    u, b = n_regions, problems
    total = 12 * FLOAT * b * m * u  # responsibilities, joint, gates and their temporaries
    if levels:  # Naive Bayes gating: one-hot levels and the alpha tables
        total += FLOAT * u * obs_dim * levels + 6 * FLOAT * b * m * obs_dim * levels
    k, d = m - 1, obs_dim + 1  # softmax gating: the reduced Newton system per problem
    total += 4 * FLOAT * b * (k * d) ** 2 + 2 * FLOAT * b * k * k * u + FLOAT * u * d * d
    return total


def fit_peak_bytes(
    method,
    n_states: int,
    n_regions: int,
    n_tasks: int,
    obs_dim: int,
    n: int,
    levels: int = 3,
    path: int = 1,
    cells: int = N_CELLS,
) -> int:
    """Peak bytes of a whole process that loads a dataset (a world of n_states) and fits
    ``method``: ``orl fit``, or one task of a sweep's worker (arguments as ``fit_bytes``)."""
    held = world_bytes(n_states) + dataset_bytes(n, n_regions, obs_dim)
    return (
        PROCESS_BYTES
        + held
        + fit_bytes(method, n_regions, n_tasks, obs_dim, n, levels, path, cells)
    )


def check_fit(dataset, method, path: int = 1) -> None:
    """Refuse a fit whose estimate exceeds the memory limit (before it allocates); ``path``
    as in ``fit_bytes``."""
    obs = dataset.observations
    discrete = obs.dtype.kind in "iu"
    levels = int(obs.max()) + 1 if discrete and obs.size else 0
    need = fit_bytes(
        method,
        dataset.regions.n_regions,
        dataset.regions.n_tasks,
        obs.shape[1],
        dataset.n,
        levels,
        path,
        dataset.world.n_actions * dataset.world.n_outcomes,
    )
    what = f"fitting {method.label} on {dataset.n} transitions"
    if path > 1:
        what += f" (with the {path - 1} other Comp(M) of its reg path, in one EM loop)"
    check_memory(need, what)
