"""The estimators size their tables by ``n_actions`` and ``n_outcomes`` (any discrete MDP);
the defaults are a grid world's 4 and 9, so grid results are those of before."""

from __future__ import annotations

import numpy as np
import pytest

from orl_cli.errors import OrlError
from orl_cli.estimators import parse_method

A, K = 6, 3
LABELS = ["Single task", "Comp(1)", "Comp(2)", "Comp(CV)", "Sim(fixed)", "Sim(CV)"]


def data(seed=0, n=600, regions=12):
    """Two kinds of region with opposite outcome laws over 6 actions and 3 outcomes."""
    rng = np.random.default_rng(seed)
    kind = np.arange(regions) % 2
    obs = np.column_stack([kind * 3.0, kind * 3.0]) + rng.normal(0, 0.3, (regions, 2))
    laws = np.array([[0.8, 0.15, 0.05], [0.05, 0.15, 0.8]])
    task = rng.integers(0, regions, n)
    action = rng.integers(0, A, n)
    y = np.array([rng.choice(K, p=laws[kind[t]]) for t in task])
    return obs, np.column_stack([task, action]), y, laws[kind]


@pytest.mark.parametrize("label", LABELS)
def test_fit_and_predict_with_six_actions_and_three_outcomes(label):
    obs, X, y, truth = data()
    est = parse_method(label).make(obs, n_tasks=len(obs), seed=0, n_actions=A, n_outcomes=K)
    est.fit(X, y)
    assert est.classes_.tolist() == [0, 1, 2]
    assert est.transition_table().shape == (len(obs), A, K)
    pairs = np.column_stack([np.repeat(np.arange(len(obs)), A), np.tile(np.arange(A), len(obs))])
    p = est.predict_proba(pairs)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    # each region's estimate leans to its own law's likely outcome
    law = truth[np.repeat(np.arange(len(obs)), A)]
    assert (p.argmax(axis=1) == law.argmax(axis=1)).mean() > 0.9 or label == "Comp(1)"


def test_sharing_helps_with_other_sizes_too():
    obs, X, y, truth = data(seed=1, n=240)
    pairs = np.column_stack([np.repeat(np.arange(len(obs)), A), np.tile(np.arange(A), len(obs))])
    law = truth[np.repeat(np.arange(len(obs)), A)]

    def kl(label):
        est = parse_method(label).make(obs, n_tasks=len(obs), seed=0, n_actions=A, n_outcomes=K)
        p = est.fit(X, y).predict_proba(pairs)
        return float(np.mean(np.sum(law * np.log(law / p), axis=1)))

    single = kl("Single task")
    assert kl("Comp(2)") < 0.7 * single and kl("Sim(CV)") < single


def test_ids_beyond_the_sizes_are_refused():
    obs, X, y, _ = data()
    est = parse_method("Comp(1)").make(obs, n_tasks=len(obs), n_actions=A, n_outcomes=K)
    with pytest.raises(OrlError, match=r"'action' must be in 0\.\.5"):
        est.fit(np.column_stack([X[:, 0], X[:, 1] + 1]), y)
    with pytest.raises(OrlError, match=r"outcome indices 0\.\.2"):
        est.fit(X, y + 1)
    with pytest.raises(OrlError, match="n_actions"):
        parse_method("Comp(1)").make(obs, n_actions=0).fit(X, y)
