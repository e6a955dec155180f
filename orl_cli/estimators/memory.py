"""Memory estimates of fits, checked before a fit allocates (``check_fit``).

Deliberately generous upper bounds, measured on the arrays the estimators allocate; the
limit and the message are ``utils/limits.py``'s ``check_memory``.
"""

from __future__ import annotations

from orl_cli.utils.limits import FIT_BYTES_PER_TRANSITION, FLOAT, check_memory

from .components import ComponentModel
from .crossval import M_GRID, N_FOLDS, REG_GRID, SIGMA_GRID, ComponentCV, SimilarityCV
from .similarity import Similarity


def fit_bytes(
    method, n_regions: int, n_tasks: int, obs_dim: int, n: int, levels: int = 3, path: int = 1
):
    """Peak bytes of fitting ``method`` (a parsed ``Method``) on n transitions; ``path``: the
    Comp(M) methods of its reg path, fitted in one EM loop (``estimators/batch.py``).

    n_regions observed regions of obs_dim features (integer levels 0..levels-1 when the
    observations are discrete), n_tasks tasks in all (regions plus pairs in no region). CV
    methods count their folds and grids (the label's, else DESIGN.md's).
    """
    cls, p = method.cls, method.params
    k = int(p.get("n_folds", N_FOLDS))
    folds = k + 1 if cls in (ComponentCV, SimilarityCV) else 1  # the folds and the refit
    table = 36 * FLOAT * n_tasks  # one (n_tasks, 4, 9) table
    total = FIT_BYTES_PER_TRANSITION * n + 4 * folds * table
    kernel = 3 * FLOAT * n_regions**2  # the (U, U) kernel of Sim and its cdist temporaries
    if cls is SimilarityCV:
        total += 2 * len(p.get("sigmas", SIGMA_GRID)) * k * table + kernel
    elif cls is Similarity:
        total += kernel
    elif cls is ComponentCV:
        ms, regs = p.get("n_components_grid", M_GRID), p.get("regs", REG_GRID)
        total += 2 * len(ms) * len(regs) * k * table  # every candidate's fold tables
        n_init = 10
        total += max(
            em_bytes(int(m), n_regions, obs_dim, k * len(regs) * n_init, levels) for m in ms
        )
    elif cls is ComponentModel:
        total += em_bytes(int(p["n_components"]), n_regions, obs_dim, 10 * path, levels)
    return total


def em_bytes(m: int, n_regions: int, obs_dim: int, problems: int, levels: int) -> int:
    """EM of M components over ``problems`` (folds x grid points x restarts) at once."""
    u, b = n_regions, problems
    total = 12 * FLOAT * b * m * u  # responsibilities, joint, gates and their temporaries
    if levels:  # Naive Bayes gating: one-hot levels and the alpha tables
        total += FLOAT * u * obs_dim * levels + 6 * FLOAT * b * m * obs_dim * levels
    k, d = m - 1, obs_dim + 1  # softmax gating: the reduced Newton system per problem
    total += 4 * FLOAT * b * (k * d) ** 2 + 2 * FLOAT * b * k * k * u + FLOAT * u * d * d
    return total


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
    )
    what = f"fitting {method.label} on {dataset.n} transitions"
    if path > 1:
        what += f" (with the {path - 1} other Comp(M) of its reg path, in one EM loop)"
    check_memory(need, what)
