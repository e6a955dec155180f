"""How many of a fold problem's 10 restarts are still distinct (beta within 0.02 under label
permutation) after k iterations: the most restart deduplication could save. docs/performance.md.

    .venv/bin/python benchmarks/cv_shortcuts/restart_merging.py
"""

import itertools

import numpy as np

import orl_cli.estimators.components as C
from orl_cli.estimators.base import task_counts
from orl_cli.estimators.crossval import fold_indices
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec

cap = {}
orig = C._best_restart


def grab(st, *a, **k):
    cap["beta"] = st.beta.copy()
    cap["obj"] = st.obj.copy()
    cap["n_iter"] = st.n_iter.copy()
    return orig(st, *a, **k)


C._best_restart = grab
spec = load_spec("paper-2d")
n = 200
for k in (5, 10, 20, 100):
    res_u = []
    lost = []
    for r in range(10):
        ds = spec.task_data(2, n, r)[0]
        seed = method_seed(spec, n, r)
        X = ds.X
        y = ds.y
        U = len(ds.observations)
        folds = fold_indices(len(X), 5, seed)
        counts = np.stack(
            [task_counts(X[tr, 0], X[tr, 1], y[tr], ds.regions.n_tasks) for tr, _ in folds]
        )[:, :U].reshape(5, U, 36)
        M = 3
        C.em_fit(counts, ds.observations, M, [1.0, 0.1, 0.001], seed=seed, max_iter=k)
        b = cap["beta"].reshape(5, 3, 10, M, 36)
        perms = list(itertools.permutations(range(M)))
        for f in range(5):
            for g in range(3):
                bb = b[f, g]
                # greedy clustering
                reps = []
                for i in range(10):
                    if not any(
                        min(np.abs(bb[i][list(p)] - bb[j]).max() for p in perms) < 2e-2
                        for j in reps
                    ):
                        reps.append(i)
                res_u.append(len(reps))
    print("iter", k, "mean unique restarts", np.mean(res_u), np.bincount(res_u))
