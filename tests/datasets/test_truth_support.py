"""Transitions that a known truth gives probability 0 (data with its actions in another order,
a truth that is not the data's) are counted and warned about with their fraction, never scored
silently (issue: a Minari FrozenLake in Gymnasium's action order scored KL 1.89, not 0.28)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers import ok

from orl_cli.datasets.dataset import Dataset, sample_dataset, save_dataset
from orl_cli.datasets.truth import ImpossibleTransitionsWarning, check_support

SWAP = np.array([1, 0, 2, 3])  # up <-> down


def swapped(ds) -> Dataset:
    return Dataset(
        ds.world, ds.states, SWAP[ds.actions], ds.next_states, ds.observations, ds.regions
    )


def test_a_dataset_in_another_action_order_is_counted(default_world):
    ds = sample_dataset(default_world, 400, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_support(ds, default_world.true_outcome_probs) == 0
    bad = swapped(ds)
    moved = (bad.actions != ds.actions) & (ds.outcomes != 4)  # an up/down move, not a stay
    with pytest.warns(ImpossibleTransitionsWarning) as caught:
        n = check_support(bad, default_world.true_outcome_probs)
    assert n == int(moved.sum()) > 0
    assert f"{n} of 400 transitions ({n / 400:.1%})" in str(caught[0].message)
    assert check_support(bad, None) == 0  # no truth, nothing to say


def test_eval_and_compare_say_so(tmp_path, default_world):
    d = save_dataset(swapped(sample_dataset(default_world, 200, seed=3)), tmp_path / "d")
    res = ok("eval", d)
    assert "impossible under the truth (world)" in res.stderr and "actions" in res.stderr
    res = ok("compare", d, "-m", "Comp(1)")
    assert "impossible under the truth (world)" in res.stderr
