"""Transition estimators of the paper's section 4, all with one scikit-learn-style interface."""

from __future__ import annotations

import json

from ..labels import PAPER_ORDER
from .base import TransitionEstimator
from .batch import MethodFits
from .components import ComponentModel
from .crossval import ComponentCV, SimilarityCV
from .methods import Method, parse_method
from .similarity import Similarity
from .single import Pooled, SingleTask

__all__ = [
    "ComponentCV",
    "ComponentModel",
    "Method",
    "MethodFits",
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
    """Fit a method on a dataset; returns ((n_learnable, 4, 9) probabilities, estimator).
    Several methods on one dataset: ``MethodFits`` (it fits a reg path in one EM loop)."""
    probs, est, _ = MethodFits(dataset, [method], seed=seed).fit(method)
    return probs, est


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
