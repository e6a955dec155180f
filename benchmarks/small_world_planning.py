"""Small worlds' planning: the padded path against the sparse one (issue 21, item 3).

Below ``PADDED_MAX_STATES`` learnable states, ``orl_cli/planning/solve.py`` plans on a model's
padded rows (``padded.py``: the action-major CSR built straight from the slots, exact
evaluation by banded LU); with ``PADDED_MAX_STATES = 0`` it takes the sparse path every world
above it takes (SciPy's COO-to-CSR, fancy row indexing, SuperLU). On the default world (168
states) and seeded random worlds of 22x22, 30x30 and 33x33 (399, 783 and 960 states), this
times, per estimated model, what a sweep task does for each method: ``sparse_model`` of the
estimate, policy iteration on it, and the exact evaluation of its policy on the true model
(built once per world, as the sweep's cache keeps it); then one exact evaluation alone and
the optimum (policy iteration on the true model). The two paths alternate, the order
swapping every round; CPU time of this process at one BLAS thread, median (min-max) over the
rounds of the mean per model. Both paths' policies are compared (equal) and their values
(max abs difference).

    .venv/bin/python benchmarks/small_world_planning.py [--rounds 7] [--models 10] [--no-save]

Results go to ``benchmarks/results.json`` (key ``small_world_planning``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from em_engines import cpu_name  # noqa: E402
from results_file import save_entry  # noqa: E402

from orl_cli.planning import solve  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402
from orl_cli.world.layouts import random_layout  # noqa: E402
from orl_cli.world.worlds import World  # noqa: E402

SIZES = (15, 22, 30, 33)  # 15: the paper's default world
PATHS = {"padded": solve.PADDED_MAX_STATES, "sparse": 0}


def world_of(size: int) -> World:
    return load_world() if size == 15 else World(random_layout(size, 0))


def estimates(world: World, k: int) -> list[np.ndarray]:
    """Models like a method's estimate: the truth blended with a Dirichlet draw (every
    outcome of every pair gets some probability, as the smoothed estimates do)."""
    truth = world.true_outcome_probs
    rng = np.random.default_rng(0)
    return [0.7 * truth + 0.3 * rng.dirichlet(np.full(truth.shape[-1], 0.3), truth.shape[:-1])
            for _ in range(k)]  # fmt: skip


def run_path(world: World, models: list[np.ndarray]) -> dict:
    """One round on the current path: CPU seconds per model of plan + exact evaluation, of
    one exact evaluation, of the optimum; and the policies and values."""
    true = solve.sparse_model(world, world.true_outcome_probs)
    solve.evaluate_policy(true, np.zeros(true.n_states, dtype=int))  # the truth's caches
    policies, values = [], []
    t0 = time.process_time()
    for p in models:
        _, policy = solve.policy_iteration(solve.sparse_model(world, p))
        values.append(solve.evaluate_policy(true, policy)[true.start])
        policies.append(policy)
    t1 = time.process_time()
    for policy in policies:
        solve.evaluate_policy(true, policy)
    t2 = time.process_time()
    solve.policy_iteration(solve.sparse_model(world, world.true_outcome_probs))
    t3 = time.process_time()
    k = len(models)
    return {
        "plan_eval": (t1 - t0) / k,
        "eval": (t2 - t1) / k,
        "optimum": t3 - t2,
        "policies": policies,
        "values": np.array(values),
    }


def spread(xs) -> dict:
    return {"median": float(np.median(xs)), "min": float(min(xs)), "max": float(max(xs))}


def ms(s: dict) -> str:
    return f"{s['median'] * 1e3:.2f} ({s['min'] * 1e3:.2f}-{s['max'] * 1e3:.2f}) ms"


def measure(size: int, rounds: int, k: int) -> dict:
    world = world_of(size)
    models = estimates(world, k)
    times = {path: {"plan_eval": [], "eval": [], "optimum": []} for path in PATHS}
    last = {}
    try:
        for r in range(rounds):
            for path in PATHS if r % 2 == 0 else reversed(PATHS):
                solve.PADDED_MAX_STATES = PATHS[path]
                last[path] = run_path(world, models)
                for key in times[path]:
                    times[path][key].append(last[path][key])
    finally:
        solve.PADDED_MAX_STATES = PATHS["padded"]
    row = {"size": size, "n_states": world.n_learnable, "models": k, "rounds": rounds}
    for path, t in times.items():
        row[path] = {key: spread(v) for key, v in t.items()}
    a, b = last["padded"], last["sparse"]
    pairs = zip(a["policies"], b["policies"], strict=True)
    row["policies_equal"] = sum(np.array_equal(x, y) for x, y in pairs)
    row["max_abs_value_diff"] = float(np.abs(a["values"] - b["values"]).max())
    row["speedup_plan_eval"] = (
        row["sparse"]["plan_eval"]["median"] / row["padded"]["plan_eval"]["median"]
    )
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--models", type=int, default=10)
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args(argv)
    entry = {"cpu": cpu_name(), "load_start": os.getloadavg()[0], "rows": []}
    print(f"{entry['cpu']}; load {entry['load_start']:.2f}; CPU per model, median (min-max)")
    with threadpool_limits(limits=1):
        for size in SIZES:
            row = measure(size, args.rounds, args.models)
            entry["rows"].append(row)
            p, s = row["padded"], row["sparse"]
            print(
                f"{size}x{size} ({row['n_states']} states): plan + exact evaluation padded "
                f"{ms(p['plan_eval'])}, sparse {ms(s['plan_eval'])} "
                f"({row['speedup_plan_eval']:.2f}x); one evaluation {ms(p['eval'])} against "
                f"{ms(s['eval'])}; optimum {ms(p['optimum'])} against {ms(s['optimum'])}; "
                f"policies equal {row['policies_equal']}/{row['models']}, values within "
                f"{row['max_abs_value_diff']:.1e}"
            )
    if not args.no_save:
        save_entry("small_world_planning", entry)
    return 0


if __name__ == "__main__":
    sys.exit(main())
