"""How often pruning Comp(M) restarts early (keep the best K by objective at iteration k) loses
the final best restart, on Comp(CV)'s fold problems (20 datasets). docs/performance.md.

    .venv/bin/python benchmarks/cv_shortcuts/restart_pruning.py paper-2d 200
"""

import sys

import numpy as np

from orl_cli.estimators.base import task_counts
from orl_cli.estimators.components import em_fit
from orl_cli.estimators.crossval import fold_indices
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec

name = sys.argv[1]
n = int(sys.argv[2])
spec = load_spec(name)
stats = {}
for r in range(20):
    ds = spec.task_data(spec.obs_dims[0], n, r)[0]
    seed = method_seed(spec, n, r)
    X = ds.X
    y = ds.y
    U = len(ds.observations)
    folds = fold_indices(len(X), 5, seed)
    counts = np.stack(
        [task_counts(X[tr, 0], X[tr, 1], y[tr], ds.regions.n_tasks) for tr, _ in folds]
    )
    for M in (2, 3):
        res = em_fit(
            counts[:, :U].reshape(5, U, 36),
            ds.observations,
            M,
            [1.0, 0.1, 0.001],
            seed=seed,
            record=True,
        )
        H = np.array(res.history).reshape(-1, 5, 3, 10)
        T = H.shape[0]
        final = H[-1]
        for k in (2, 4, 6, 10):
            hk = H[min(k, T) - 1]
            order = np.argsort(-hk, axis=-1)
            for K in (1, 2, 3, 5):
                kept = np.take_along_axis(final, order[..., :K], -1).max(-1)
                loss = final.max(-1) - kept
                stats.setdefault((M, k, K), []).extend((loss / (n * 0.8)).ravel().tolist())
for key, v in sorted(stats.items()):
    v = np.array(v)
    print(
        key,
        "P(loss>1e-4/trans)",
        round((v > 1e-4).mean(), 3),
        "P(>1e-2)",
        round((v > 1e-2).mean(), 3),
        "max",
        v.max().round(4),
    )
