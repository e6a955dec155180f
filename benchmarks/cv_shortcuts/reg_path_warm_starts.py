"""Comp(CV) with warm starts along the reg path inside each fold (every restart continued),
against today's, on the same datasets: CPU per fit, KL, how often the choice changes.
Not in orl: docs/performance.md.

    .venv/bin/python benchmarks/cv_shortcuts/reg_path_warm_starts.py 25   # runs per N
"""

import dataclasses
import sys
import time

import numpy as np
import pandas as pd
from joblib import Parallel, delayed

import orl_cli.estimators.crossval as CV
from orl_cli.estimators import fit_dataset, parse_method
from orl_cli.estimators.components import EMInit, em_fit
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec
from orl_cli.planning.metrics import kl_divergence
from orl_cli.utils.threads import one_thread


class EMResultLike:
    pass


def path_em(counts, obs, m, regs, init=None, **opt):
    # regs simplest first (as the candidates): the first fitted cold, each next one from
    # every restart's solution of the one before
    n_init = opt["n_init"]
    cap = {}
    import orl_cli.estimators.components as C

    orig = C._best_restart

    def grab(st, log_gate, post, shape, history, theta):
        cap["st"] = st
        cap["theta"] = theta
        return orig(st, log_gate, post, shape, history, theta)

    C._best_restart = grab
    try:
        results = []
        F = counts.shape[0]
        prev = None
        for _g, r in enumerate(regs):
            if prev is None or m == 1:
                res = em_fit(counts, obs, m, [r], **opt)
            else:
                # every restart's solution as a start: the restarts on the grid axis
                st, th = prev
                beta = st.beta.reshape(F, n_init, *st.beta.shape[1:])
                theta = [t.reshape(F, n_init, *t.shape[1:]) for t in th]
                res = em_fit(counts, obs, m, [r] * n_init, init=EMInit(beta, theta), **opt)
                # pick best over the n_init "grid points" per fold
                best = res.lower_bound.argmax(axis=1)

                def sel(a, best=best):
                    return a[np.arange(F), best][:, None]

                res = dataclasses.replace(
                    res,
                    beta=sel(res.beta),
                    log_gate=sel(res.log_gate),
                    posterior=sel(res.posterior),
                    lower_bound=sel(res.lower_bound),
                    converged=sel(res.converged),
                    n_iter=sel(res.n_iter),
                    theta=[sel(t) for t in res.theta],
                )
            prev = (cap["st"], cap["theta"]) if (prev is None) else (cap["st"], cap["theta"])
            results.append(res)

        # stack grid points
        def cat(name):
            return np.concatenate([getattr(x, name) for x in results], axis=1)

        out = dataclasses.replace(
            results[0],
            beta=cat("beta"),
            log_gate=cat("log_gate"),
            posterior=cat("posterior"),
            lower_bound=cat("lower_bound"),
            converged=cat("converged"),
            n_iter=cat("n_iter"),
            theta=[
                np.concatenate([x.theta[i] for x in results], axis=1)
                for i in range(len(results[0].theta))
            ],
        )
        return out
    finally:
        C._best_restart = orig


def job(name, n, r):
    spec = load_spec(name)
    ds, truth = spec.task_data(spec.obs_dims[0], n, r)
    s = method_seed(spec, n, r)
    out = []
    with one_thread():
        for mode in ("batched", "path"):
            CV.em_fit = em_fit if mode == "batched" else path_em
            t = time.process_time()
            p, e = fit_dataset(ds, parse_method("Comp(CV)"), seed=s)
            dt = time.process_time() - t
            out.append((name, n, r, mode, kl_divergence(truth, p), dt, str(e.chosen_params())))
    return out


runs = int(sys.argv[1])
res = Parallel(n_jobs=2)(
    delayed(job)(nm, n, r)
    for nm in ("paper-2d", "paper-10d")
    for n in (50, 100, 150, 200)
    for r in range(runs)
)

d = pd.DataFrame(
    [x for o in res for x in o], columns=["spec", "n", "run", "mode", "kl", "cpu", "params"]
)
pd.set_option("display.width", 200)
print(
    d.pivot_table(index=["spec", "n"], columns="mode", values=["kl", "cpu"], aggfunc="mean").round(
        4
    )
)
b = d[d["mode"] == "batched"].set_index(["spec", "n", "run"])
p = d[d["mode"] == "path"].set_index(["spec", "n", "run"])
print("params changed", (b.params != p.params).mean(), "mean |dKL|", (b.kl - p.kl).abs().mean())
