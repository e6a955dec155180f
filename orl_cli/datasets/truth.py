"""A dataset's true model: the model file given, the dataset's own ``truth.parquet``, or the
dynamics of its world (``truth="none"``: no true model is known)."""

from __future__ import annotations

from pathlib import Path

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
    return world.true_outcome_probs, "world"
