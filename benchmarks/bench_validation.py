"""Cost of the estimators' input validation (issue 13: scikit-learn's wording, in numpy).

Times ``check_X`` + ``check_y`` (``orl_cli/estimators/validation.py``) against the checks they
replaced (``reference``, the former ``TransitionEstimator._validate_data``) on datasets of the
default world, interleaved, 7 rounds of best-of-3 x 50 calls; prints median (min, max) per
call. Run: ``.venv/bin/python benchmarks/bench_validation.py``.
"""

from __future__ import annotations

import timeit

import numpy as np

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import SingleTask
from orl_cli.estimators.validation import check_X, check_y
from orl_cli.world.files import load_world
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES


def reference(X, y):
    """The validation before issue 13 (same checks, orl's own wording)."""
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[1] != 2:
        raise ValueError("shape")
    if X.size and (not np.all(np.isfinite(X.astype(float))) or np.any(X % 1)):
        raise ValueError("integer ids")
    X = X.astype(np.int64)
    if X.size and ((X.min(axis=0) < 0).any() or X[:, 1].max() >= N_ACTIONS):
        raise ValueError("ids")
    y = np.asarray(y)
    if y.shape != (len(X),) or (y.size and (np.any(y % 1) or y.min() < 0 or y.max() >= N_OUTCOMES)):
        raise ValueError("y")
    return X, y.astype(np.int64)


def calls(ds) -> dict:
    est, X, y = SingleTask(ds.observations), ds.X, ds.y
    return {
        "before": lambda: reference(X, y),
        "now": lambda: (check_X(est, X, True), check_y(est, y, len(X))),
    }


def main():
    world = load_world()
    for n in (200, 20_000):
        runs = calls(sample_dataset(world, n, 0))
        times = {k: [] for k in runs}
        for _ in range(7):
            for k, f in runs.items():
                times[k].append(min(timeit.repeat(f, number=50, repeat=3)) / 50 * 1e6)
        cells = [
            f"{k} {np.median(v):.1f} us ({min(v):.1f}, {max(v):.1f})" for k, v in times.items()
        ]
        print(f"N = {n}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
