"""`orl plan` and orl_cli.planning.policy: the greedy policy of a model, its exact values, the
policy file, the drawing, and the policy in `orl eval --json`."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import ok, run
from matplotlib.quiver import Quiver

from orl_cli.datasets.dataset import load_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import fit_dataset
from orl_cli.figures.policy import policy_figure
from orl_cli.planning.metrics import optimal_value, policy_value
from orl_cli.planning.policy import plan_policy, policy_value_on, read_policy, write_policy
from orl_cli.planning.solve import q_values, sparse_model
from orl_cli.world.terrains import ACTION_DELTAS, ACTIONS
from orl_cli.world.worlds import World


@pytest.fixture(scope="module")
def fitted(default_world):
    from orl_cli.datasets.dataset import sample_dataset

    ds = sample_dataset(default_world, 100, seed=4)
    return fit_dataset(ds, "Comp(2)", seed=0)[0]


def check_greedy_and_exact(world, probs, policy):
    """The values solve V = r_pi + gamma P_pi V, and no action beats the chosen one."""
    model = sparse_model(world, probs)
    Q = q_values(model, policy.values)
    rows = np.arange(world.n_learnable)
    np.testing.assert_allclose(Q[rows, policy.actions], policy.values, atol=1e-10)
    assert (Q.max(axis=1) <= policy.values + 1e-9).all()


@pytest.mark.parametrize("planner", ["policy-iteration", "value-iteration"])
def test_plan_on_the_true_model_is_optimal(default_world, planner):
    w = default_world
    policy = plan_policy(w, w.true_outcome_probs, planner, meta={"model": "true"})
    assert policy.start_value == pytest.approx(optimal_value(w), abs=1e-12)
    np.testing.assert_array_equal(policy.states, w.learnable_states)
    check_greedy_and_exact(w, w.true_outcome_probs, policy)
    assert policy.meta == {"planner": planner, "ties": "first", "model": "true"}


def test_plan_on_a_fitted_model_values_it_under_that_model(default_world, fitted):
    w = default_world
    policy = plan_policy(w, fitted)
    check_greedy_and_exact(w, fitted, policy)
    vi = plan_policy(w, fitted, "value-iteration")
    np.testing.assert_array_equal(vi.actions, policy.actions)
    np.testing.assert_allclose(vi.values, policy.values, atol=1e-10)
    # on the true world: the number orl eval reports
    true_value = policy_value_on(w, w.true_outcome_probs, policy)
    assert true_value == pytest.approx(policy_value(w, fitted), abs=1e-12)
    assert true_value <= optimal_value(w) + 1e-12


def test_unknown_planner_is_refused(default_world):
    with pytest.raises(OrlError, match="unknown planner 'dp': use one of policy-iteration"):
        plan_policy(default_world, default_world.true_outcome_probs, "dp")


def test_policy_file_round_trip(tmp_path, small_world):
    w = small_world
    policy = plan_policy(w, w.true_outcome_probs, meta={"model": "true"})
    path = write_policy(tmp_path / "p.parquet", w, policy)
    t = pq.read_table(path)
    assert t.column_names == ["state", "action", "value"]
    assert [str(x) for x in t.schema.types] == ["int64", "int64", "double"]
    meta = t.schema.metadata
    assert meta[b"orl.schema_version"] == b"1" and meta[b"orl.kind"] == b"policy"
    info = json.loads(meta[b"orl.policy"])
    assert info["world"] == w.fingerprint and info["start"] == w.start
    assert info["start_value"] == pytest.approx(policy.start_value)
    back = read_policy(path, w)
    np.testing.assert_array_equal(back.actions, policy.actions)
    np.testing.assert_array_equal(back.values, policy.values)
    assert back.meta["model"] == "true" and back.meta["planner"] == "policy-iteration"


def _rewrite(path, out, **columns):
    t = pq.read_table(path)
    for name, values in columns.items():
        i = t.column_names.index(name)
        t = t.set_column(i, name, values)
    pq.write_table(t, out)
    return out


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda n: {"action": pa.array(np.full(n, 4), pa.int64())}, "'action' must be 0..3"),
        (lambda n: {"state": pa.array(np.zeros(n, dtype=np.int64))}, "every learnable state once"),
        (lambda n: {"value": pa.array(np.full(n, np.nan))}, "'value' has NaN"),
        (lambda n: {"value": pa.array(np.zeros(n, dtype=np.int64))}, "a float column 'value'"),
    ],
)
def test_bad_policy_files_are_refused(tmp_path, small_world, change, message):
    w = small_world
    good = write_policy(tmp_path / "p.parquet", w, plan_policy(w, w.true_outcome_probs))
    bad = _rewrite(good, tmp_path / "bad.parquet", **change(w.n_learnable))
    with pytest.raises(OrlError, match=message):
        read_policy(bad, w)


@pytest.mark.parametrize(
    "raw, message",
    [(b"{oops", "metadata orl.policy is not valid JSON"), (b"[1]", "must be a JSON object")],
)
def test_bad_policy_metadata_is_refused(tmp_path, small_world, raw, message):
    w = small_world
    path = write_policy(tmp_path / "p.parquet", w, plan_policy(w, w.true_outcome_probs))
    t = pq.read_table(path)
    pq.write_table(t.replace_schema_metadata({b"orl.policy": raw}), path)
    with pytest.raises(OrlError, match=message):
        read_policy(path, w)


def test_policy_of_another_world_is_refused(tmp_path, small_world):
    other = World(small_world.layout, gamma=0.9)
    path = write_policy(tmp_path / "p.parquet", other, plan_policy(other, other.true_outcome_probs))
    with pytest.raises(OrlError, match="planned on another world"):
        read_policy(path, small_world)


def test_figure_draws_one_arrow_per_state_in_its_direction(small_world):
    w = small_world
    policy = plan_policy(w, w.true_outcome_probs)
    fig = policy_figure(w, policy)
    ax = fig.axes[0]
    (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]
    deltas = np.asarray(ACTION_DELTAS)[policy.actions]
    np.testing.assert_array_equal(quiver.U, deltas[:, 1])  # right is +x
    np.testing.assert_array_equal(quiver.V, -deltas[:, 0])  # up is +y on the screen
    rows, cols = np.divmod(policy.states, w.width)
    np.testing.assert_array_equal(quiver.get_offsets(), np.column_stack([cols, rows]))
    image = ax.images[-1].get_array()  # the values, over the terrains
    assert (
        image.mask.reshape(-1)[w.terminal].all() and not image.mask.reshape(-1)[~w.terminal].any()
    )
    assert [t.get_text() for t in ax.texts] == ["G", "S"]


def test_figure_of_a_terrain_world_labels_cells_without_a_policy(terrain_world):
    w = terrain_world
    fig = policy_figure(w, plan_policy(w, w.true_outcome_probs))
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.texts] == ["G", "%", "c", "c", "S"]
    (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]
    assert len(quiver.U) == w.n_learnable


# --- the CLI --------------------------------------------------------------------------------
def test_plan_help_has_an_example():
    res = ok("plan", "--help")
    assert "Example: orl plan" in res.stdout and "--png" in res.stdout


def test_plan_cli_writes_the_policy_and_the_figure(tmp_path, saved_dataset):
    ds, d = saved_dataset
    model = tmp_path / "m.parquet"
    ok("fit", d, "--method", "Comp(2)", "--seed", "1", "--out", model)
    out, png = tmp_path / "policy.parquet", tmp_path / "policy.png"
    res = ok("plan", d, "--model", model, "--out", out, "--png", png, "--json")
    info = json.loads(res.stdout)
    probs = fit_dataset(load_dataset(d), "Comp(2)", seed=1)[0]
    lib = plan_policy(ds.world, probs)
    back = read_policy(out, ds.world)
    np.testing.assert_array_equal(back.actions, lib.actions)
    np.testing.assert_allclose(back.values, lib.values, rtol=1e-12)
    assert back.meta["method"] == "Comp(2)" and back.meta["model"] == str(model)
    assert info["model_value"] == pytest.approx(lib.start_value, rel=1e-12)
    assert info["value"] == pytest.approx(policy_value(ds.world, probs), rel=1e-12)
    assert info["out"] == str(out) and info["png"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    again = tmp_path / "again.png"
    ok("plan", d, "--model", model, "--out", tmp_path / "p2.parquet", "--png", again)
    assert again.read_bytes() == png.read_bytes()  # no dates in the file


def test_plan_cli_summary_line(tmp_path, saved_dataset):
    _, d = saved_dataset
    res = ok("plan", d, "--out", tmp_path / "p.parquet")
    assert res.stdout.startswith("policy planned on model true: value from S 0.7975")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--png", "x.jpg"], "must end in .png or .pdf"),
        (["--png", "nodir/x.png"], "directory nodir does not exist"),
        (["--planner", "dp"], "unknown planner 'dp'"),
        (["--model", "missing.parquet"], "missing.parquet: file not found"),
    ],
)
def test_plan_cli_errors_write_nothing(tmp_path, saved_dataset, monkeypatch, args, message):
    _, d = saved_dataset
    monkeypatch.chdir(tmp_path)
    res = run("plan", d, "--out", "p.parquet", *args)
    assert res.exit_code == 2 and message in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "p.parquet").exists()


def test_eval_json_lists_the_planned_policy(tmp_path, saved_dataset):
    ds, d = saved_dataset
    info = json.loads(ok("eval", d, "--model", "true", "--json").stdout)
    policy = plan_policy(ds.world, ds.world.true_outcome_probs)
    pairs = zip(policy.states, policy.actions, strict=True)
    assert info["policy"] == {str(s): ACTIONS[a] for s, a in pairs}
    assert list(info["policy"]) == [str(s) for s in ds.world.learnable_states]
