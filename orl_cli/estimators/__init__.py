"""Transition estimators of the paper's section 4, all with one scikit-learn-style interface."""

from __future__ import annotations

import json

import numpy as np

from ..errors import OrlError
from ..labels import PAPER_ORDER
from ..limits import check_fit
from ..worlds import N_ACTIONS, N_OUTCOMES
from .base import TransitionEstimator
from .components import ComponentModel
from .crossval import ComponentCV, SimilarityCV
from .methods import Method, parse_method
from .similarity import Similarity
from .single import Pooled, SingleTask

__all__ = [
    "ComponentCV",
    "ComponentModel",
    "Method",
    "PAPER_ORDER",
    "Pooled",
    "Similarity",
    "SimilarityCV",
    "SingleTask",
    "TransitionEstimator",
    "fit_dataset",
    "fit_line",
    "fit_summary",
    "parse_method",
]


def fit_dataset(dataset, method: str | Method, seed=None):
    """Fit a method on a dataset; returns ((n_learnable, 4, 9) probabilities, estimator)."""
    m = parse_method(method) if isinstance(method, str) else method
    n_obs, n_regions = len(dataset.observations), dataset.regions.n_regions
    if n_obs != n_regions:
        raise OrlError(
            f"the dataset has {n_regions} regions but {n_obs} observation rows: "
            "give exactly one observation vector per region"
        )
    check_fit(dataset, m)  # before anything is allocated
    est = m.make(dataset.observations, n_tasks=dataset.regions.n_tasks, seed=seed)
    est.fit(dataset.X, dataset.y)
    probs = est.predict_proba(dataset.pair_tasks())
    if not np.isfinite(probs).all():  # never written to a model file or a result
        raise OrlError(
            f"{m.label} gave NaN or infinite probabilities on this dataset: report it as a "
            "bug, or use another method"
        )
    return probs.reshape(dataset.world.n_learnable, N_ACTIONS, N_OUTCOMES), est


def fit_summary(est) -> dict:
    """JSON-ready EM status of a fitted estimator: ``converged``, ``n_iter`` and
    ``lower_bound`` (the penalised log-likelihood EM climbs); None for the closed-form ones."""
    keys = {"converged": ("converged_", bool), "n_iter": ("n_iter_", int)}
    keys["lower_bound"] = ("lower_bound_", float)
    return {
        k: (None if getattr(est, attr, None) is None else cast(getattr(est, attr)))
        for k, (attr, cast) in keys.items()
    }


def fit_line(info: dict) -> str:
    """``orl fit``'s summary line of its JSON summary ``info``: method, parameters as JSON,
    data, time, EM status where there is EM, and the model file."""
    em = ""
    if info["n_iter"] is not None:
        state = "converged" if info["converged"] else "did not converge"
        em = f", EM {state} in {info['n_iter']} iterations (lower bound {info['lower_bound']:.4f})"
    return (
        f"{info['method']} {json.dumps(info['params'])} fitted on {info['n']} transitions in "
        f"{info['fit_seconds']:.3f} s{em} -> {info['out']}"
    )
