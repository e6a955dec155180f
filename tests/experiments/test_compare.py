"""orl compare, orl eval against a dataset's own truth (or none), estimated rewards."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import ok, run

from orl_cli.datasets.dataset import Dataset, load_dataset, sample_dataset, save_dataset
from orl_cli.datasets.modelfile import write_model
from orl_cli.estimators import fit_dataset
from orl_cli.experiments.compare import compare, cv_loglik
from orl_cli.planning.metrics import evaluate_model, optimal_value
from orl_cli.planning.rewards import RewardsImputedWarning, estimate_rewards
from orl_cli.world.files import load_world
from orl_cli.world.worlds import World


@pytest.fixture
def windy(tmp_path, default_world):
    """Data from the default layout with other dynamics (fail 0.5 everywhere), saved with
    the default world's world.json and the other dynamics as truth.parquet."""
    other = World(default_world.layout, fail_slippery=0.5, fail_normal=0.5)
    ds = sample_dataset(other, 400, 5)
    mine = Dataset(
        default_world, ds.states, ds.actions, ds.next_states, ds.observations, ds.regions
    )
    d = save_dataset(mine, tmp_path / "windy")
    write_model(d / "truth.parquet", default_world, other.true_outcome_probs, "truth", {})
    return d, other


def test_eval_uses_the_datasets_truth(windy):
    d, other = windy
    ds = load_dataset(d)
    probs, _ = fit_dataset(ds, "Sim(CV)", seed=0)
    write_model(d / "m.parquet", ds.world, probs, "Sim(CV)", {})
    info = json.loads(ok("eval", d, "--model", d / "m.parquet", "--json").stdout)
    assert info["truth"].endswith("truth.parquet")
    want = evaluate_model(ds.world, probs, truth=other.true_outcome_probs)
    assert info["kl"] == pytest.approx(want["kl"]) and info["value"] == pytest.approx(want["value"])
    assert info["optimal_value"] == pytest.approx(optimal_value(other))
    world_info = json.loads(
        ok("eval", d, "--model", d / "m.parquet", "--truth", "world", "--json").stdout
    )
    assert world_info["kl"] != pytest.approx(info["kl"])  # the world's dynamics are not the data's


def test_eval_without_truth_reports_what_can_be_known(windy):
    d, _ = windy
    ok("fit", d, "-m", "Comp(1)", "--out", d / "c1.parquet")
    info = json.loads(
        ok("eval", d, "--model", d / "c1.parquet", "--truth", "none", "--json").stdout
    )
    assert "kl" not in info and "value" not in info and info["truth"] == "none"
    assert info["cv_loglik"] == pytest.approx(cv_loglik(load_dataset(d), "Comp(1)", 0))
    assert np.isfinite(info["model_value"])
    res = run("eval", d, "--model", "true", "--truth", "none")
    assert res.exit_code == 2 and "needs a truth" in res.stderr


def test_cv_loglik_prefers_the_better_model(default_world):
    ds = sample_dataset(default_world, 300, 2)
    assert cv_loglik(ds, "Comp(1)", 0) > cv_loglik(ds, "Single task", 0)
    assert cv_loglik(ds, "Sim(CV)", 0) == cv_loglik(ds, "Sim(CV)", 0)  # seeded folds


def test_compare_rows_and_cli(tmp_path, default_world):
    ds = sample_dataset(default_world, 200, 1)
    d = save_dataset(ds, tmp_path / "d")
    rows = compare(
        ds, ["Sim(fixed)", "Single task"], seed=0, truth=default_world.true_outcome_probs
    )
    assert [r["method"] for r in rows] == ["Sim(fixed)", "Single task"]
    assert rows[0]["kl"] < rows[1]["kl"] and rows[0]["params"] == {"sigma": 2.5}
    out = json.loads(ok("compare", d, "-m", "Sim(fixed)", "-m", "Single task", "--json").stdout)
    assert [r["kl"] for r in out["methods"]] == pytest.approx([r["kl"] for r in rows])
    text = ok("compare", d, "-m", "Comp(1)", "-m", "Sim(CV)", "-m", "Comp(2)").stdout
    assert "Comp(1)" in text and "CV log-lik" in text and "gating=" in text
    comp = json.loads(ok("compare", d, "-m", "Comp(2)", "--json").stdout)["methods"][0]
    assert comp["params"] == {"M": 2, "reg": 0.001, "gating": "softmax"}  # the gating used
    none = json.loads(ok("compare", d, "-m", "Comp(1)", "--truth", "none", "--json").stdout)
    assert "kl" not in none["methods"][0] and "cv_loglik" in none["methods"][0]
    twice = run("compare", d, "-m", "Comp(1)", "-m", "comp(1)")
    assert twice.exit_code == 2 and "named twice" in twice.stderr
    fit_twice = run("fit", d, "-m", "Comp(1)", "-m", "Sim(CV)", "--out", tmp_path / "m.parquet")
    assert fit_twice.exit_code == 2 and "orl compare" in fit_twice.stderr
    assert not (tmp_path / "m.parquet").exists()


def test_rewards_are_estimated_and_shared_by_region(default_world):
    ds = sample_dataset(default_world, 2000, 4)
    li = default_world.learnable_index[ds.states]
    true_r = default_world.outcome_rewards[li, ds.actions, ds.outcomes]
    with_r = Dataset(
        *(
            getattr(ds, k)
            for k in ("world", "states", "actions", "next_states", "observations", "regions")
        ),
        true_r,
    )
    with pytest.warns(RewardsImputedWarning, match="keep the world's reward"):
        est = estimate_rewards(with_r)  # a few corners of the edge ring are never entered
    assert est.shape == default_world.outcome_rewards.shape
    seen = np.zeros(est.shape, bool)
    seen[li, ds.actions, ds.outcomes] = True
    # the paper's rewards are deterministic per outcome: exact where a pair saw the outcome,
    # and where only another pair entered the same cell (shared by destination)
    np.testing.assert_allclose(est[seen], default_world.outcome_rewards[seen])
    entered = np.isin(default_world.outcome_next_state, ds.next_states)
    shared = ~seen & entered[:, None, :]
    assert shared.any()
    np.testing.assert_allclose(est[shared], default_world.outcome_rewards[shared])
    assert estimate_rewards(ds) is None


def test_bad_reward_column_is_refused(tmp_path, default_world):
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = save_dataset(sample_dataset(default_world, 20, 1), tmp_path / "d")
    t = pq.read_table(d / "transitions.parquet")
    bad = t.append_column("reward", pa.array([np.nan] + [0.0] * 19))
    pq.write_table(bad, d / "transitions.parquet")
    res = run("fit", d, "-m", "Comp(1)", "--out", tmp_path / "m.parquet")
    assert res.exit_code == 2 and "column 'reward'" in res.stderr
    good = t.append_column("reward", pa.array([1.0] * 20))
    pq.write_table(good, d / "transitions.parquet")
    assert load_dataset(d).rewards.tolist() == [1.0] * 20
    assert load_world().fingerprint == default_world.fingerprint


def test_spec_on_a_users_dataset(windy, tmp_path):
    """Runs are seeded bootstrap resamples of the user's transitions, judged against the
    dataset's own truth; the spec's fingerprint follows the files, not their path."""
    from orl_cli.experiments.specs import load_spec
    from orl_cli.experiments.sweep import run_task

    d, other = windy
    spec_file = tmp_path / "mine.toml"
    spec_file.write_text(
        f'name = "mine"\ndataset = "{d}"\nns = [100]\nruns = 2\n'
        'methods = ["Comp(1)", "Sim(CV)"]\nbase_seed = 3\n'
    )
    spec = load_spec(spec_file)
    assert spec.obs_dims == (2,)
    ds0, truth = spec.task_data(2, 100, 0)
    again, _ = spec.task_data(2, 100, 0)
    np.testing.assert_array_equal(ds0.states, again.states)
    assert ds0.n == 100 and not np.array_equal(ds0.states, spec.task_data(2, 100, 1)[0].states)
    np.testing.assert_array_equal(truth, other.true_outcome_probs)
    rows = run_task(spec, (2, 100, 0))
    probs, _ = fit_dataset(ds0, "Comp(1)", seed=rows[0]["method_seed"])
    want = evaluate_model(ds0.world, probs, truth=truth)
    assert rows[0]["kl"] == pytest.approx(want["kl"]) and rows[0]["value"] == pytest.approx(
        want["value"]
    )
    ok("run", spec_file, "--results", tmp_path / "store", "-q")
    report = ok("report", tmp_path / "store", "--no-paper", "--format", "md").stdout
    assert "mine" in report and "N = 100" in report
    bad = tmp_path / "bad.toml"
    bad.write_text(spec_file.read_text() + 'layout = "default"\n')
    res = run("run", bad, "--results", tmp_path / "s2")
    assert res.exit_code == 2 and "brings its own world" in res.stderr
    bad.write_text(spec_file.read_text().replace("ns = [100]", "ns = [100]\nobs_dims = [10]"))
    res = run("run", bad, "--results", tmp_path / "s2")
    assert res.exit_code == 2 and "obs_dims = [2]" in res.stderr
