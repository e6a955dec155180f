"""Known rewards stay known (DESIGN.md): a dataset's reward column is used only where asked
(``--rewards data``, spec key ``rewards``), and outcomes no transition entered keep the world's
reward, counted in a warning, never the mean of all rewards."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from helpers import ok, run

from orl_cli.datasets.dataset import Dataset, sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.planning.metrics import optimal_value
from orl_cli.planning.rewards import RewardsImputedWarning, estimate_rewards, rewards_for
from orl_cli.world.worlds import World

# S . . G in a row: +1 at G, -1 at the edge; the data never enter G
ROW = ("######", "#S..G#", "######")
RIGHT, LEFT, UP = 3, 2, 0


def goal_never_reached() -> Dataset:
    """Transitions of the first two cells only: right from S, and back left, and into the
    edge above S (reward -1); nothing enters G, so its reward is in no row."""
    w = World(ROW, gamma=0.9, fail_slippery=0.8, fail_normal=0.0)
    base = sample_dataset(w, 0, seed=0)
    s = np.array([7, 8, 7, 7])
    a = np.array([RIGHT, LEFT, RIGHT, UP])
    s2 = np.array([8, 7, 8, 1])
    r = np.array([0.0, 0.0, 0.0, -1.0])
    return Dataset(w, s, a, s2, base.observations, base.regions, r)


def test_a_reward_column_does_not_override_the_worlds_rewards(tmp_path):
    ds = goal_never_reached()
    d = save_dataset(ds, tmp_path / "d")
    best = optimal_value(ds.world)
    assert best == pytest.approx(0.9**2)  # two steps to enter G, reward +1
    info = json.loads(ok("eval", d, "--model", "true", "--json").stdout)
    assert info["rewards"] == "the world's"
    assert info["value"] == pytest.approx(best) and info["model_value"] == pytest.approx(best)
    ok("export", d, "--model", "true", "--to", "npz", "--out", d / "mdp.npz")
    mdp = np.load(d / "mdp.npz")
    assert json.loads(str(mdp["meta"]))["rewards"] == "the world's"
    # the export solved by value iteration gives the optimum again, not 0
    P, R, g = mdp["transitions"], mdp["rewards"], float(mdp["gamma"])
    V = np.zeros(P.shape[0])
    for _ in range(500):
        V = (R + g * P @ V).max(axis=1)
    assert V[int(mdp["start"])] == pytest.approx(best, abs=1e-9)


def test_rewards_from_data_where_asked_keep_the_worlds_where_unseen(tmp_path):
    ds = goal_never_reached()
    d = save_dataset(ds, tmp_path / "d")
    res = ok("eval", d, "--model", "true", "--rewards", "data", "--json")
    info = json.loads(res.stdout)
    assert info["rewards"] == "estimated from the data"
    assert info["value"] == pytest.approx(0.9**2)  # G keeps +1: the same plan
    assert "no transition entered; they keep the world's reward" in res.stderr
    with pytest.warns(RewardsImputedWarning, match=r"(\d+) of (\d+) outcomes"):
        est = estimate_rewards(ds)
    w = ds.world
    li = w.learnable_index
    # seen: the pair's own mean; the edge above S entered once with -1
    assert est[li[7], UP, 1] == -1.0  # outcome (-1, 0): up into the edge
    assert est[li[7], RIGHT, 5] == 0.0  # (0, +1): right, seen
    # G entered by no transition: the world's +1, where the old estimate gave the mean (-0.25)
    assert est[li[9], RIGHT, 5] == 1.0
    assert est[li[8], RIGHT, 5] == 0.0  # cell 9 entered by no row either: the world's 0


def test_rewards_data_without_a_reward_column_is_refused(tmp_path, default_world):
    ds = sample_dataset(default_world, 30, seed=1)
    with pytest.raises(OrlError, match="no reward column"):
        rewards_for(ds, "data")
    with pytest.raises(OrlError, match="give 'world'"):
        rewards_for(ds, "mean")
    assert rewards_for(ds, "world") is None
    d = save_dataset(ds, tmp_path / "d")
    res = run("compare", d, "-m", "Comp(1)", "--rewards", "data")
    assert res.exit_code == 2 and "no reward column" in res.stderr
    res = run("plan", d, "--rewards", "both", "--out", tmp_path / "p.parquet")
    assert res.exit_code == 2 and "rewards 'both'" in res.stderr
    assert not (tmp_path / "p.parquet").exists()


def test_the_spec_key_rewards(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'name = "s"\nobs_dims = [2]\nns = [20]\nruns = 1\nmethods = ["Comp(1)"]\n'
        'base_seed = 1\nrewards = "mean"\n'
    )
    res = run("run", spec, "--results", tmp_path / "r")
    assert res.exit_code == 2 and "'rewards'" in res.stderr and "give 'world'" in res.stderr
    assert not (tmp_path / "r").exists()


def test_paper_specs_plan_with_the_worlds_rewards_and_keep_their_fingerprints():
    from orl_cli.experiments.specs import load_spec

    spec = load_spec("paper-2d")
    assert spec.rewards == "world" and spec.fingerprint == "fbf14a99aaf7abb0"  # std 0.75


def test_no_warning_when_every_cell_was_entered(default_world):
    ds = sample_dataset(default_world, 20000, seed=2)
    li = default_world.learnable_index[ds.states]
    r = default_world.outcome_rewards[li, ds.actions, ds.outcomes]
    full = Dataset(ds.world, ds.states, ds.actions, ds.next_states, ds.observations, ds.regions, r)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RewardsImputedWarning)
        est = estimate_rewards(full)
    np.testing.assert_allclose(
        est[li, ds.actions, ds.outcomes], default_world.outcome_rewards[li, ds.actions, ds.outcomes]
    )
