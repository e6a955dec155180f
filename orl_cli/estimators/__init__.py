"""Transition estimators of the paper's section 4, all with one scikit-learn-style interface."""

from __future__ import annotations

from orl_cli.labels import PAPER_ORDER

from .base import TransitionEstimator
from .batch import MethodFits, fit_dataset, fit_summary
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
    "fit_summary",
    "parse_method",
]
