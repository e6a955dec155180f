"""A dataset's true model: the model file given, the dataset's own ``truth.parquet``, or the
dynamics of its world (``truth="none"``: no true model is known)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .modelfile import read_model

TRUTH_FILE = "truth.parquet"


def resolve_truth(directory: str | Path, world, truth: str | Path | None):
    """(truth probabilities or None, a description of where they came from)."""
    if truth is not None and str(truth) == "none":
        return None, "none"
    if truth is not None and str(truth) != "world":
        return read_model(Path(truth), world)[0], str(truth)
    own = Path(directory) / TRUTH_FILE
    if truth is None and own.exists():
        return read_model(own, world)[0], str(own)
    if truth is None and getattr(world, "meta", {}).get("truth", "given") != "given":
        return None, "none"  # a CSV log's world without a truth: its tables are the data's
    return world.true_outcome_probs, "world"


class ImpossibleTransitionsWarning(UserWarning):
    """Transitions of a dataset that its truth gives probability 0."""


def check_support(dataset, truth, where: str = "the truth") -> int:
    """Warn (``ImpossibleTransitionsWarning``) with the number and fraction of the dataset's
    transitions that ``truth`` gives probability 0: data whose actions are in another order
    than the world's (Gymnasium's FrozenLake: left, down, right, up; orl: up, down, left,
    right), or a truth that is not the data's. Returns the number; nothing for no truth."""
    if truth is None or dataset.n == 0:
        return 0
    li = dataset.world.learnable_index[dataset.states]
    p = np.asarray(truth)[li, dataset.actions, dataset.outcomes]
    bad = int(np.count_nonzero(p <= 0))
    if bad:
        warnings.warn(
            f"{bad} of {dataset.n} transitions ({bad / dataset.n:.1%}) are impossible under "
            f"{where}: are the actions in the world's order (up, down, left, right)? KL and "
            "values against this truth mean little",
            ImpossibleTransitionsWarning,
            stacklevel=2,
        )
    return bad
