"""orl figures on an online store: the performance profile beside the learning curves, its
numbers from the store's own rows."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ok, store_of_spec

from orl_cli.report.online import online_tables
from orl_cli.report.online_aggregate import normalised_value, online_profile, profile_taus
from orl_cli.store.results import ResultStore
from orl_cli.store.taskfiles import ONLINE_FILES

SPEC = """
kind = "online"
name = "tiny"
random_size = 7
layout_seed = 1
obs_dims = [2]
runs = 3
methods = ["Single task", "Comp(1)"]
strategies = ["optimistic", "posterior-sampling"]
steps = 200
refit_every = 50
checkpoint_every = 50
base_seed = 2
"""


@pytest.fixture(scope="module")
def online_store(tmp_path_factory):
    return store_of_spec(tmp_path_factory.mktemp("online"), SPEC, "s")


def test_figures_write_the_profile_beside_the_curves(online_store, tmp_path):
    res = ok("figures", online_store, "--out", tmp_path)
    online = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("tiny_"))
    assert online == [
        "tiny_learning.png",
        "tiny_profile.png",
        "tiny_regret.png",
        "tiny_shortfall.png",
    ]
    assert (tmp_path / "tiny_profile.png").stat().st_size > 5000
    assert "tiny_profile.png" in res.stdout


def test_profile_scores_are_the_stored_values_at_the_last_reported_step(online_store):
    (t,) = online_tables(ResultStore(online_store))
    taus = [-0.5, 0.0, 0.5, 0.95, 1.0]
    p = online_profile(t, taus=taus, reps=200)
    df = ResultStore(online_store).read(kind=ONLINE_FILES)
    last = df[df["step"] == 200]  # report steps 50, 100, 200: the last one is the budget
    assert p.step == 200 and p.rows == t.methods
    opt = float(last["optimal_value"].iloc[0])
    assert p.optimal == opt > 0
    for row in p.rows:
        method, _, strategy = row.partition(", ")
        g = last[(last["method"] == method) & (last["strategy"] == strategy)].sort_values("run")
        v = g["value"].to_numpy()
        score = np.where(v >= opt - 1e-9, 1.0, v / opt)  # V / V* when V* > 0
        np.testing.assert_allclose(p.scores[row], score)
        by_hand = [np.mean(score > tau) for tau in taus]
        np.testing.assert_allclose(p.profile[row], by_hand)
        assert (p.low[row] <= p.profile[row]).all() and (p.profile[row] <= p.high[row]).all()
    # the same table, the same seeds: the same band
    again = online_profile(t, taus=taus, reps=200)
    for row in p.rows:
        np.testing.assert_array_equal(again.low[row], p.low[row])


def test_normalised_value_by_hand():
    # 5 % of |V*| below the optimum is 0.95, whatever the sign of V*; a value above the
    # optimum by rounding only is the optimum
    np.testing.assert_allclose(
        normalised_value([0.76, 0.8, 0.8 + 1e-12, 0.0], 0.8), [0.95, 1, 1, 0]
    )
    np.testing.assert_allclose(normalised_value([-0.525, -0.5], -0.5), [0.95, 1.0])


def test_profile_taus_start_below_every_score_and_end_at_1():
    taus = profile_taus(np.array([0.97, 1.0, 0.99, 0.97]))
    # below 0.9 whatever the scores, so that the 5 % and 1 % marks show; then each score
    np.testing.assert_allclose(taus, [0.895, 0.97, 0.99, 1.0])
    assert profile_taus(np.array([-0.2, 0.5]))[0] == pytest.approx(-0.2 - 0.05 * 1.2)
