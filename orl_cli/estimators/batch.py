"""Fitting several methods on one dataset, as a sweep task and ``orl compare`` do.

Comp(M) methods that differ only in ``reg`` (Figure 3(a)'s sweep) are fitted in one EM loop
(``ComponentModel.fit_path``): every reg and restart is one problem on a shared axis, which
costs about what two or three separate fits cost (``benchmarks/bench.py``). Each method's
fit is the one it gets alone, to rounding (about 1e-13: the batched products sum in
another order).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.caught import recorded_warnings

from .components import ComponentModel
from .memory import check_fit
from .methods import Method, parse_method


def _path_key(m: Method):
    """Methods with one key share an EM loop: Comp(M) with the same settings but reg."""
    if m.cls is not ComponentModel:
        return None
    return tuple(sorted((k, repr(v)) for k, v in m.params.items() if k != "reg"))


def reg_paths(methods) -> dict[str, list[Method]]:
    """label -> the methods of its reg path (two or more Comp(M) differing only in reg, in
    the given order), for every method on one; the others are fitted alone."""
    groups: dict = {}
    for m in methods:
        m = parse_method(m) if isinstance(m, str) else m
        if (key := _path_key(m)) is not None:
            groups.setdefault(key, {})[m.label] = m
    return {label: list(g.values()) for g in groups.values() if len(g) > 1 for label in g}


def check_dataset(dataset, m: Method, path: int = 1) -> None:
    """What ``fit_dataset`` refuses before it allocates anything (``path``: the methods of
    its reg path, whose EM problems are held at once)."""
    n_obs, n_regions = len(dataset.observations), dataset.regions.n_regions
    if n_obs != n_regions:
        raise OrlError(
            f"the dataset has {n_regions} regions but {n_obs} observation rows: "
            "give exactly one observation vector per region"
        )
    check_fit(dataset, m, path)


def probabilities(dataset, m: Method, est) -> np.ndarray:
    """(n_learnable, 4, 9) predictions of a fitted ``est``; never NaN or infinite."""
    probs = est.predict_proba(dataset.pair_tasks())
    if not np.isfinite(probs).all():  # never written to a model file or a result
        raise OrlError(
            f"{m.label} gave NaN or infinite probabilities on this dataset: report it as a "
            "bug, or use another method"
        )
    # a model is a distribution over next states: outcomes the data cannot tell apart, one
    return dataset.world.merge_outcomes(
        probs.reshape(dataset.world.n_learnable, dataset.world.n_actions, dataset.world.n_outcomes)
    )


class MethodFits:
    """Fits of ``methods`` on ``dataset`` with one seed, asked for one method at a time
    (``fit``). The methods of a reg path are fitted together when the first of them is
    asked for; each gets an even share of the loop's time, and its warnings, recorded as it
    was fitted, come again when it is asked for."""

    def __init__(self, dataset, methods, seed=None):
        self.dataset, self.seed = dataset, seed
        self._groups = reg_paths(methods)
        self._made: dict = {}  # label -> (estimator, seconds, warnings) of path members

    def fit(self, method) -> tuple[np.ndarray, object, float]:
        """(probabilities, fitted estimator, fit seconds) of one method."""
        m = parse_method(method) if isinstance(method, str) else method
        check_dataset(self.dataset, m, len(self._groups.get(m.label, ())) or 1)
        if m.label in self._groups:
            if m.label not in self._made:
                self._fit_path(self._groups[m.label])
            est, seconds, caught = self._made.pop(m.label)
            for w in caught:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        else:
            t0 = time.perf_counter()
            est = self._make(m)
            est.fit(self.dataset.X, self.dataset.y)
            seconds = time.perf_counter() - t0
        return probabilities(self.dataset, m, est), est, seconds

    def _make(self, m: Method):
        ds = self.dataset
        return m.make(ds.observations, n_tasks=ds.regions.n_tasks, seed=self.seed, world=ds.world)

    def _fit_path(self, group: list[Method]) -> None:
        t0 = time.perf_counter()
        path = self._make(group[0]).fit_path(
            self.dataset.X,
            self.dataset.y,
            [m.params.get("reg", ComponentModel().reg) for m in group],
        )
        fitted = []
        for m in group:
            with recorded_warnings() as caught:  # this thread's, as the sweep records them
                fitted.append((m.label, next(path), list(caught)))
        share = (time.perf_counter() - t0) / len(group)
        for label, est, caught in fitted:
            self._made[label] = (est, share, caught)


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
