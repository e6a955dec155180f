"""Comp(CV) at tol 1e-5 (the default), 1e-4 and 3e-4 per transition: CPU per fit, KL, how often
the choice changes (paper-2d, paper-10d, 50 runs x 4 N). Not in orl: docs/performance.md.

    .venv/bin/python benchmarks/cv_shortcuts/looser_tol.py
"""

import dataclasses
import json
import time

import pandas as pd
from joblib import Parallel, delayed

from orl_cli.estimators import fit_dataset, parse_method
from orl_cli.experiments.offline import method_seed
from orl_cli.experiments.specs import load_spec
from orl_cli.planning.metrics import kl_divergence
from orl_cli.utils.threads import one_thread


def job(name, n, r, tols):
    spec = load_spec(name)
    ds, truth = spec.task_data(spec.obs_dims[0], n, r)
    s = method_seed(spec, n, r)
    out = []
    with one_thread():
        for tol in tols:
            m = parse_method("Comp(CV)")
            m = dataclasses.replace(m, params=dict(m.params, tol=tol))
            t = time.process_time()
            p, e = fit_dataset(ds, m, seed=s)
            dt = time.process_time() - t
            out.append(
                (
                    name,
                    n,
                    r,
                    tol,
                    kl_divergence(truth, p),
                    dt,
                    json.dumps(e.chosen_params()) if False else str(e.chosen_params()),
                )
            )
    return out


tols = [1e-5, 1e-4, 3e-4]
res = Parallel(n_jobs=2)(
    delayed(job)(name, n, r, tols)
    for name in ("paper-2d", "paper-10d")
    for n in (50, 100, 150, 200)
    for r in range(50)
)

d = pd.DataFrame(
    [x for o in res for x in o], columns=["spec", "n", "run", "tol", "kl", "cpu", "params"]
)
pd.set_option("display.width", 200)
print(
    d.pivot_table(index=["spec", "n"], columns="tol", values=["kl", "cpu"], aggfunc="mean").round(4)
)
base = d[d.tol == 1e-5].set_index(["spec", "n", "run"])
for t in tols[1:]:
    o = d[d.tol == t].set_index(["spec", "n", "run"])
    print(
        t,
        "max |dKL|",
        (o.kl - base.kl).abs().max(),
        "params changed",
        (o.params != base.params).mean(),
    )
