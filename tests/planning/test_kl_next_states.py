"""One KL for one model (DESIGN.md): a divergence between next-state distributions, the same
from `orl eval` of a saved model, `orl compare`, a sweep's row and the library, on worlds where
several displacements lead to one cell (a bounce into a wall and "stay")."""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from helpers import ok

from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.estimators import fit_dataset, parse_method
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_task
from orl_cli.planning.metrics import evaluate_model, kl_divergence
from orl_cli.world.files import load_world
from orl_cli.world.terrains import N_ACTIONS


def kl_by_hand(world, p_true, p_hat) -> float:
    """Mean KL over pairs, each distribution summed by next state first (dicts, no numpy)."""
    total = 0.0
    for i in range(world.n_learnable):
        for a in range(N_ACTIONS):
            true, hat = defaultdict(float), defaultdict(float)
            for o, s2 in enumerate(world.outcome_next_state[i]):
                true[int(s2)] += p_true[i, a, o]
                hat[int(s2)] += p_hat[i, a, o]
            total += sum(p * np.log(p / hat[s]) for s, p in true.items() if p > 0)
    return total / (world.n_learnable * N_ACTIONS)


def raw_fit(ds, label, seed=0):
    """The estimator's own 9-outcome predictions, before any merging."""
    est = parse_method(label).make(ds.observations, n_tasks=ds.regions.n_tasks, seed=seed)
    est.fit(ds.X, ds.y)
    return est.predict_proba(ds.pair_tasks()).reshape(ds.world.n_learnable, N_ACTIONS, 9)


def test_the_worlds_have_outcomes_that_share_a_cell(terrain_world, default_world):
    assert not terrain_world.outcomes_distinct
    assert default_world.outcomes_distinct  # the paper's world: its numbers cannot move


def test_kl_is_over_next_states(terrain_world):
    ds = sample_dataset(terrain_world, 300, seed=3)
    raw = raw_fit(ds, "Comp(2)")
    truth = terrain_world.true_outcome_probs
    expected = kl_by_hand(terrain_world, truth, raw)
    assert kl_divergence(truth, raw, terrain_world) == pytest.approx(expected, rel=1e-12)
    # outcome by outcome it is another (larger) number: the defect this replaces
    assert kl_divergence(truth, raw) > expected * 1.05


def test_merged_model_is_a_distribution_over_next_states(terrain_world):
    ds = sample_dataset(terrain_world, 300, seed=3)
    raw = raw_fit(ds, "Sim(fixed)")
    merged = terrain_world.merge_outcomes(raw)
    np.testing.assert_allclose(merged.sum(axis=2), 1.0)
    canon = terrain_world.canonical_outcomes
    off = canon != np.arange(9)  # displacements that stand for another's cell hold nothing
    assert off.any() and (merged.transpose(0, 2, 1)[off] == 0).all()
    probs, _ = fit_dataset(ds, "Sim(fixed)", seed=0)  # what every command plans and scores
    np.testing.assert_allclose(probs, merged, rtol=0, atol=1e-15)


def test_eval_compare_and_the_library_give_one_kl(tmp_path, terrain_world):
    ds = sample_dataset(terrain_world, 300, seed=5)
    d = save_dataset(ds, tmp_path / "d")
    ok("fit", d, "-m", "Comp(2)", "--seed", "0", "--out", d / "m.parquet")
    evaluated = json.loads(ok("eval", d, "--model", d / "m.parquet", "--json").stdout)["kl"]
    compared = json.loads(ok("compare", d, "-m", "Comp(2)", "--seed", "0", "--json").stdout)
    expected = kl_by_hand(terrain_world, terrain_world.true_outcome_probs, raw_fit(ds, "Comp(2)"))
    assert evaluated == pytest.approx(expected, rel=1e-9)
    assert compared["methods"][0]["kl"] == pytest.approx(expected, rel=1e-9)


def test_a_sweep_row_has_the_same_kl(tmp_path):
    spec_file = tmp_path / "t3.toml"
    spec_file.write_text(
        'name = "t3"\nworld = "terrains-3.toml"\nobs_dims = [2]\nns = [200]\nruns = 1\n'
        'methods = ["Comp(2)", "Single task"]\nbase_seed = 7\n'
    )
    spec = load_spec(spec_file)
    world = spec.world()
    assert not world.outcomes_distinct
    rows = {r["method"]: r for r in run_task(spec, (2, 200, 0))}
    ds, truth = spec.task_data(2, 200, 0)
    from orl_cli.experiments.offline import method_seed

    for label in ("Comp(2)", "Single task"):
        raw = raw_fit(ds, label, seed=method_seed(spec, 200, 0))
        assert rows[label]["kl"] == pytest.approx(kl_by_hand(world, truth, raw), rel=1e-9)
        probs, _ = fit_dataset(ds, label, seed=method_seed(spec, 200, 0))
        assert rows[label]["kl"] == pytest.approx(evaluate_model(world, probs)["kl"], rel=1e-12)


def test_frozenlake_kl_is_over_next_states():
    from orl_cli.utils.resources import data_path

    world = load_world(data_path("worlds", "frozenlake-8x8.toml"))
    assert not world.outcomes_distinct  # moves into the grid's edge stay put
    ds = sample_dataset(world, 400, seed=1)
    raw = raw_fit(ds, "Single task")
    truth = world.true_outcome_probs
    assert kl_divergence(truth, raw, world) == pytest.approx(
        kl_by_hand(world, truth, raw), rel=1e-12
    )
