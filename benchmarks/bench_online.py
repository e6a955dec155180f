"""Time the online agent (``orl_cli/online.py``) against the targets of issue 12.

1. One refit + replan of Comp(CV) on 1000 transitions of the default world, warm-started: an
   optimistic Comp(CV) agent is run to step 1000 (its own, on-policy data) and saved just
   before its refit at step 1000; each repeat copies that state and times the refit (a warm
   one: the previous refit was at 900) with everything the loop does with it: the greedy
   plan, its exact value on the true model, the KL and the optimistic replan. The same, cold
   (10 restarts per fold and grid point), for comparison; and both on 1000 uniformly drawn
   transitions (the paper's data) warm-started from a fit on 900 of them. Target <= 100 ms.
2. Whole 5000-step runs of Comp(CV), refitting every 100 steps, with both strategies of the
   shipped online-2d experiment (and, once, with every refit cold). Target <= 10 s.

Everything runs in this one process with BLAS at one thread (orl's own setting): one core.
Timings are medians of ``time.perf_counter`` over repeats, with min and max; the two kinds
of refit are interleaved repeat by repeat, so drift of the machine's speed hits both alike.

    .venv/bin/python benchmarks/bench_online.py           # about a minute
    .venv/bin/python benchmarks/bench_online.py --quick   # fewer repeats
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench import git_state  # noqa: E402

from orl_cli.datasets.dataset import sample_dataset  # noqa: E402
from orl_cli.estimators import ComponentCV  # noqa: E402
from orl_cli.online.agent import AgentConfig, make_agent, run_agent  # noqa: E402
from orl_cli.planning.solve import plan, sparse_model  # noqa: E402
from orl_cli.utils.threads import one_thread  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402

TARGETS = {"refit_replan_ms": 100.0, "run_5000_s": 10.0}
RESULTS = HERE / "online_results.json"


def stats(xs) -> dict:
    return {"median": float(np.median(xs)), "min": float(min(xs)), "max": float(max(xs))}


def agent_refits(world, repeats: int) -> dict:
    """Warm and cold refit + replan of a Comp(CV) agent at step 1000, interleaved."""
    cfg = AgentConfig(method="Comp(CV)", strategy="optimistic", steps=1100)
    agent = make_agent(world, cfg, seed=0)
    agent.run(until=1000)  # stops just before the refit at step 1000 (refits 100 ... 900)
    saved = copy.deepcopy(agent)
    times = {"warm": [], "cold": []}
    for _ in range(repeats):
        for kind in ("warm", "cold"):
            a = copy.deepcopy(saved)
            t0 = time.perf_counter()
            est = a.refit(1000, cold=kind == "cold")  # fit, greedy plan, exact value, KL
            a.strategy.prepare(est, False)  # the optimistic replan
            times[kind].append((time.perf_counter() - t0) * 1e3)
    return {
        "transitions": 1000,
        "previous_refit": 900,
        "chosen": est.params,
        "warm_ms": stats(times["warm"]),
        "cold_ms": stats(times["cold"]),
        "warm_ms_all": times["warm"],
    }


def uniform_refits(world, repeats: int) -> dict:
    """The same on the paper's uniform data: Comp(CV) on 1000 transitions, warm from 900."""
    ds = sample_dataset(world, 1000, seed=0)
    X, y = ds.X, ds.y
    pairs = ds.pair_tasks()
    times = {"warm": [], "cold": []}
    for _ in range(repeats):
        for kind in ("warm", "cold"):
            est = ComponentCV(
                observations=ds.observations, random_state=0, n_tasks=ds.regions.n_tasks,
                warm_start=kind == "warm",
            )  # fmt: skip
            est.fit(X[:900], y[:900])
            t0 = time.perf_counter()
            est.fit(X, y)
            probs = est.predict_proba(pairs).reshape(world.n_learnable, 4, 9)
            plan(sparse_model(world, probs))
            times[kind].append((time.perf_counter() - t0) * 1e3)
    return {"warm_ms": stats(times["warm"]), "cold_ms": stats(times["cold"])}


def whole_runs(world, repeats: int) -> list[dict]:
    rows = []
    for strategy in ("optimistic", "posterior-sampling"):
        for warm in (True, False):
            cfg = AgentConfig(method="Comp(CV)", strategy=strategy, steps=5000, warm_start=warm)
            secs, last = [], None
            for _ in range(repeats if warm else 1):
                t0 = time.perf_counter()
                last = run_agent(world, cfg, seed=0)
                secs.append(time.perf_counter() - t0)
            s = last.summary()
            rows.append(
                {
                    "strategy": strategy,
                    "warm_start": warm,
                    "seconds": stats(secs),
                    "fit_seconds": s["fit_seconds"],
                    "plan_seconds": s["plan_seconds"],
                    "episodes": s["episodes"],
                    "refits": s["refits"],
                    "steps_to_5pct": s["steps_to_5pct"],
                    "final_value": s["final_value"],
                }
            )
            print(
                f"  5000 steps, Comp(CV), {strategy}, warm_start={warm}: "
                f"{np.median(secs):.2f} s (fit {s['fit_seconds']:.2f} s, plan "
                f"{s['plan_seconds']:.2f} s, {s['episodes']} episodes)",
                flush=True,
            )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--no-save", action="store_true", help=f"do not write {RESULTS.name}")
    args = ap.parse_args(argv)
    reps, run_reps = (5, 1) if args.quick else (15, 3)
    world = load_world()
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    with one_thread():
        print("refit + replan of Comp(CV) at 1000 transitions (agent's own data):", flush=True)
        agent = agent_refits(world, reps)
        for k in ("warm", "cold"):
            s = agent[f"{k}_ms"]
            print(f"  {k}: {s['median']:.1f} ms (min {s['min']:.1f}, max {s['max']:.1f})")
        uni = uniform_refits(world, reps)
        print("the same on 1000 uniform transitions (refit + plan):")
        for k in ("warm", "cold"):
            s = uni[f"{k}_ms"]
            print(f"  {k}: {s['median']:.1f} ms (min {s['min']:.1f}, max {s['max']:.1f})")
    print("whole runs:", flush=True)
    runs = whole_runs(world, run_reps)
    verdict = {
        "refit_replan_ms": agent["warm_ms"]["median"] <= TARGETS["refit_replan_ms"],
        "run_5000_s": all(
            r["seconds"]["median"] <= TARGETS["run_5000_s"] for r in runs if r["warm_start"]
        ),
    }
    for k, ok in verdict.items():
        print(f"{'PASS' if ok else 'MISS'} {k} <= {TARGETS[k]:g}")
    if args.no_save:
        return
    out = {
        "generated": datetime.now(UTC).isoformat(timespec="seconds"),
        "settings": {"repeats": reps, "run_repeats": run_reps, "threads": 1},
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": list(load0),
            "loadavg_end": list(os.getloadavg()),
            "wall_s": time.perf_counter() - t_start,
        },
        "git": git_state(),
        "targets": TARGETS,
        "verdict": verdict,
        "refit_agent_data": agent,
        "refit_uniform_data": uni,
        "runs_5000": runs,
    }
    tmp = RESULTS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    os.replace(tmp, RESULTS)
    print(f"wrote {RESULTS.relative_to(HERE.parent)}")


if __name__ == "__main__":
    main()
