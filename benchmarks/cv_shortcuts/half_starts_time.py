"""Comp(CV) CPU time per fit: DESIGN's 10 restarts per fold against "half starts" (each half
of the folds started from a 10-restart fit on the other half's held-out parts), interleaved,
on paper-2d and paper-10d datasets (4 N x 3 runs). Not in orl: docs/performance.md.

    .venv/bin/python benchmarks/cv_shortcuts/half_starts_time.py
"""

import time

import numpy as np

import orl_cli.estimators.crossval as CV
from orl_cli.estimators import fit_dataset, parse_method
from orl_cli.estimators.base import N_CELLS, single_task_rows
from orl_cli.estimators.components import EMInit, em_fit, em_options
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec
from orl_cli.utils.threads import one_thread

orig_tables = CV.ComponentCV._tables


def half_starts(self, folds, obs, m, regs):
    F = len(folds)
    parts = folds.sum(axis=0) / (F - 1) - folds
    half = np.arange(F) >= F // 2
    other = np.stack([parts[half].sum(axis=0), parts[~half].sum(axis=0)])
    seeds = em_fit(other, obs, m, regs, **em_options(self)).solution
    pick = half.astype(int)
    return EMInit(seeds.beta[pick], [t[pick] for t in seeds.theta])


def half_tables(self, counts, obs, candidates):
    U = len(obs)
    F, shape = counts.shape[0], counts.shape[1:]
    base = np.empty((F, *shape))
    for f in range(F):
        single_task_rows(base[f], counts[f], U, self.smoothing)
    solutions = {}
    folds = counts[:, :U].reshape(F, U, N_CELLS)
    for m in sorted({c["M"] for c in candidates}):
        regs = [c["reg"] for c in candidates if c["M"] == m]
        init = half_starts(self, folds, obs, m, regs) if m > 1 else None
        res = em_fit(folds, obs, m, regs, init=init, **em_options(self))
        solutions[m] = res.solution
        region = res.region_tables(self.predictive).reshape(F, len(regs), U, *shape[1:])
        for g in range(len(regs)):
            t = base.copy()
            t[:, :U] = region[:, g]
            yield t
    self.cv_solutions_ = solutions


m = parse_method("Comp(CV)")
for name in ("paper-2d", "paper-10d"):
    spec = load_spec(name)
    dss = [
        (spec.task_data(spec.obs_dims[0], n, r)[0], method_seed(spec, n, r))
        for n in spec.ns
        for r in range(3)
    ]
    T = {"old": [], "half": []}
    with one_thread():
        for _rep in range(3):
            for k, f in (("old", orig_tables), ("half", half_tables)):
                CV.ComponentCV._tables = f
                t = time.process_time()
                for ds, s in dss:
                    fit_dataset(ds, m, seed=s)
                T[k].append((time.process_time() - t) / len(dss))
    for k, v in T.items():
        print(
            name,
            k,
            f"median cpu ms {1e3 * np.median(v):.1f} ({1e3 * min(v):.1f}-{1e3 * max(v):.1f})",
        )
