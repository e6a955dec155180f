"""A reg path in one EM loop (Figure 3(a)'s sweep): each fit is the one it gets alone."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from orl_cli.datasets.dataset import sample_dataset
from orl_cli.estimators import ComponentModel, MethodFits, fit_dataset, parse_method
from orl_cli.estimators.methods import Method

REGS = [1e-4, 1e-2, 1.0, 100.0]


@pytest.fixture(scope="module")
def data(default_world):
    return sample_dataset(default_world, 150, 3)


def _model(ds, **kw):
    return ComponentModel(
        observations=ds.observations, random_state=5, n_tasks=ds.regions.n_tasks, **kw
    )


def test_fit_path_equals_separate_fits(data):
    path = list(_model(data, n_components=3).fit_path(data.X, data.y, REGS))
    assert [p.reg for p in path] == REGS
    for reg, est in zip(REGS, path, strict=True):
        alone = _model(data, n_components=3, reg=reg).fit(data.X, data.y)
        np.testing.assert_allclose(est.table_, alone.table_, rtol=0, atol=1e-12)
        assert est.n_iter_ == alone.n_iter_ and est.converged_ == alone.converged_
        assert est.lower_bound_ == pytest.approx(alone.lower_bound_, rel=1e-12)
        assert est.chosen_params() == alone.chosen_params()
    # the regs differ, so the fits do: a path that gave every reg one fit would fail above
    assert np.abs(path[0].table_ - path[-1].table_).max() > 1e-3


def test_method_fits_groups_only_comp_methods_differing_in_reg(data):
    labels = ["Comp(M=2, reg=0.01)", "Comp(3)", "Sim(fixed)", "Comp(M=2, reg=1)", "Comp(2)"]
    fits = MethodFits(data, labels, seed=4)
    assert sorted(fits._groups) == sorted(parse_method(x).label for x in labels if "2" in x)
    shares = []
    for label in labels:  # any order of asking gives each method its own fit
        probs, est, seconds = fits.fit(label)
        alone, _ = fit_dataset(data, label, seed=4)
        np.testing.assert_allclose(probs, alone, rtol=0, atol=1e-12)
        if label in fits._groups:
            shares.append(seconds)
    assert len(set(shares)) == 1  # the loop's time, shared evenly


def test_a_path_members_warning_comes_with_that_member(data):
    short = {"n_components": 3, "max_iter": 2}
    methods = [
        Method("a", ComponentModel, dict(short, reg=1e-3)),
        Method("b", ComponentModel, dict(short, reg=1.0)),
    ]
    fits = MethodFits(data, methods, seed=0)
    for m in methods:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            fits.fit(m)
        assert [w.category.__name__ for w in caught] == ["ConvergenceWarning"]


def test_the_memory_guard_prices_a_path_as_one_em_loop(data, monkeypatch):
    """A path of G regs holds G x 10 EM problems at once: priced so, refused in one line."""
    from orl_cli.errors import OrlError
    from orl_cli.estimators.memory import fit_bytes

    labels = [f"Comp(M=3, reg={r})" for r in (0.001, 0.01, 0.1, 1, 10, 100)]
    one = parse_method(labels[0])
    u, t, d = data.regions.n_regions, data.regions.n_tasks, data.observations.shape[1]
    alone, in_path = fit_bytes(one, u, t, d, data.n), fit_bytes(one, u, t, d, data.n, path=6)
    assert in_path > alone
    monkeypatch.setenv("ORL_MEMORY_LIMIT", str(int((alone + in_path) / 2)))
    fit_dataset(data, labels[0])  # alone it fits under the limit
    with pytest.raises(OrlError, match="with the 5 other Comp\\(M\\) of its reg path"):
        MethodFits(data, labels, seed=0).fit(labels[0])


def test_another_threads_warnings_stay_out_of_a_path_members_record(data):
    import threading

    from orl_cli.utils.caught import recorded_warnings

    stop = threading.Event()

    def noisy():
        while not stop.is_set():
            warnings.warn("not a fit's warning", RuntimeWarning, stacklevel=1)
            stop.wait(0.001)

    labels = ["Comp(M=2, reg=0.01)", "Comp(M=2, reg=1)"]
    fits, t = MethodFits(data, labels, seed=0), threading.Thread(target=noisy)
    with warnings.catch_warnings():
        warnings.showwarning = lambda *a, **k: None  # where the noisy thread's go instead
        t.start()
        try:
            for label in labels:
                with recorded_warnings() as caught:
                    fits.fit(label)
                assert [str(w.message) for w in caught] == []
        finally:
            stop.set()
            t.join()
