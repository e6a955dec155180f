"""Several methods on one dataset, judged against its truth where one is known.

A dataset's truth is, in this order: the model file given (``--truth``), the dataset's own
``truth.parquet`` (the model-file schema), or the dynamics of its world (datasets made by
``orl data``). ``truth="none"`` says that no true model is known (a hand-made dataset from a
simulator orl cannot describe): then KL and the policy's true value are undefined and only
what can be known is reported: the held-out log-likelihood by K-fold cross-validation over
transitions, and the value of each planned policy under its own model.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.planning.metrics import evaluate_model, model_value
from orl_cli.planning.rewards import rewards_for
from orl_cli.utils.caught import recorded_warnings

CV_FOLDS = 5


def cv_loglik(dataset, method, seed=None, folds: int = CV_FOLDS) -> float:
    """Mean held-out log-likelihood per transition of a method, ``folds``-fold CV over
    transitions shuffled with ``seed`` (the method's own predictive distribution)."""
    from orl_cli.estimators import parse_method  # here: eval imports this module for a truth only

    m = parse_method(method) if isinstance(method, str) else method
    n = dataset.n
    if n < folds:
        raise OrlError(f"cross-validation needs at least {folds} transitions, the dataset has {n}")
    order = np.random.default_rng(seed).permutation(n)
    X, y, total = dataset.X, dataset.y, 0.0
    for test in np.array_split(order, folds):
        train = np.setdiff1d(order, test)
        est = m.make(dataset.observations, dataset.regions.n_tasks, seed=seed, world=dataset.world)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est.fit(X[train], y[train])
        total += _held_out_loglik(dataset, est, test) * len(test)
    return total / n


def _held_out_loglik(dataset, est, test) -> float:
    """Mean log-likelihood of the test transitions under the fitted ``est``, of their next
    states: outcomes that lead to the same cell from a transition's state count together
    (the world's ``canonical_outcomes``), as in every KL."""
    X, y, world = dataset.X[test], dataset.y[test], dataset.world
    if world.outcomes_distinct:
        return est.score(X, y)
    same = world.canonical_outcomes[world.learnable_index[dataset.states[test]]] == y[:, None]
    p = (est.predict_proba(X) * same).sum(axis=1)
    return float(np.mean(np.log(p))) if len(y) else 0.0


def compare(
    dataset,
    methods,
    seed=0,
    truth=None,
    planner="policy-iteration",
    folds=CV_FOLDS,
    ties="first",
    tie_seed=None,
    rewards="world",
):
    """One row (dict) per method: chosen parameters, fit time, CV log-likelihood, value under
    its own model and, against ``truth`` (None: unknown), KL, true value and optimal value.

    ``ties``/``tie_seed``: how near-ties of every plan are broken (``metrics.planned``); one
    seed for all methods, so that equally tied states are broken alike whatever the order.
    ``rewards``: plan with the world's ('world') or with those estimated from the data ('data',
    ``planning.rewards``)."""
    from orl_cli.estimators import MethodFits, parse_method

    labels = [parse_method(m).label for m in methods]
    if len(set(labels)) != len(labels):
        raise OrlError("a method is named twice: give each once")
    rewards = rewards_for(dataset, rewards)
    fits = MethodFits(dataset, labels, seed=seed)
    rows = []
    for label in labels:
        with recorded_warnings() as caught:
            probs, est, seconds = fits.fit(label)
        row = {
            "method": label,
            "params": est.chosen_params(),
            "fit_seconds": seconds,
            "cv_loglik": cv_loglik(dataset, label, seed, folds),
            "model_value": model_value(dataset.world, probs, planner, rewards, ties, tie_seed),
            "converged": _plain(getattr(est, "converged_", None)),
            "n_iter": _plain(getattr(est, "n_iter_", None)),
            "warnings": sorted({str(w.message) for w in caught}),
        }
        if truth is not None:
            row.update(
                evaluate_model(dataset.world, probs, planner, truth, rewards, ties, tie_seed)
            )
        rows.append(row)
    return rows


def _plain(v):
    return json.loads(json.dumps(v, default=lambda x: x.item() if hasattr(x, "item") else str(x)))
