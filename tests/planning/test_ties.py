"""The tie rule of planned policies: ``first`` (the lowest action index, the default of every
stored result) and a seeded ``random`` tie-break, in the library, the CLI, specs and reports."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from helpers import ok, run

from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import fit_dataset
from orl_cli.experiments.keys import shipped_specs
from orl_cli.experiments.offline import tie_seed
from orl_cli.experiments.specs import load_spec, load_specs
from orl_cli.experiments.sweep import run_task
from orl_cli.planning.metrics import model_value, planned, policy_value
from orl_cli.planning.policy import plan_policy
from orl_cli.planning.solve import (
    TIE_TOL,
    greedy_policy,
    policy_iteration,
    q_values,
    sparse_model,
    tie_priority,
    value_iteration,
)
from orl_cli.report.tables import report

# Q rows: state 0 ties actions 1, 2, 3 (3 within TIE_TOL); state 1 has one best action (0);
# state 2 ties all four; state 3 ties 0 and 3, action 1 is just outside the tolerance
Q = np.array(
    [
        [0.0, 1.0, 1.0, 1.0 - TIE_TOL / 2],
        [2.0, 1.0, 1.0, 1.0],
        [0.5, 0.5, 0.5, 0.5],
        [3.0, 3.0 - 2 * TIE_TOL, 0.0, 3.0],
    ]
)
TIED = [{1, 2, 3}, {0}, {0, 1, 2, 3}, {0, 3}]


@pytest.fixture(scope="module")
def single_task(default_world):
    """The Single task model of 30 transitions: most states tie all four actions exactly."""
    ds = sample_dataset(default_world, 30, seed=1)
    probs, _ = fit_dataset(ds, "Single task", seed=0)
    return probs, sparse_model(default_world, probs)


def test_first_rule_takes_the_lowest_tied_index():
    assert greedy_policy(Q).tolist() == [1, 0, 0, 0]
    assert greedy_policy(Q, tie_priority(4, "first", 5)).tolist() == [1, 0, 0, 0]


def test_random_rule_picks_uniformly_among_the_tied_actions_only():
    picks = np.array([greedy_policy(Q, tie_priority(4, "random", s)) for s in range(1200)])
    for state, tied in enumerate(TIED):
        counts = np.bincount(picks[:, state], minlength=4)
        assert set(np.flatnonzero(counts)) == tied  # every tied action, and none other
        share = counts[sorted(tied)] / len(picks)
        assert np.all(np.abs(share - 1 / len(tied)) < 0.06), (state, share)


def test_same_seed_same_policy_and_a_generator_is_a_seed(single_task):
    _, model = single_task
    a = policy_iteration(model, ties="random", rng=7)[1]
    assert np.array_equal(a, policy_iteration(model, ties="random", rng=7)[1])
    gen = policy_iteration(model, ties="random", rng=np.random.default_rng(7))[1]
    assert np.array_equal(a, gen)
    others = {policy_iteration(model, ties="random", rng=s)[1].tobytes() for s in range(8)}
    assert len(others) == 8  # 139 states tie all four actions: the seed decides them
    assert not np.array_equal(a, policy_iteration(model)[1])


def test_random_ties_choose_among_the_models_tied_actions(single_task):
    _, model = single_task
    V_first, first = policy_iteration(model)
    Q = q_values(model, V_first)
    best = Q >= Q.max(axis=1, keepdims=True) - TIE_TOL
    assert (best.sum(axis=1) == 4).sum() > 100  # many exact ties
    for seed in range(5):
        V, policy = policy_iteration(model, ties="random", rng=seed)
        Qr = q_values(model, V)
        chosen = Qr[np.arange(model.n_states), policy]
        assert np.all(chosen >= Qr.max(axis=1) - TIE_TOL)  # optimal for the model
        untied = best.sum(axis=1) == 1
        assert np.array_equal(policy[untied], first[untied])  # no tie, no choice


@pytest.mark.parametrize("seed", range(6))
def test_policy_iteration_terminates_at_a_fixed_point_of_the_rule(single_task, seed):
    """With many exact ties PI stops (well before max_iter) at the greedy policy of its own
    values under the same tie rule, whatever the start, and value iteration agrees."""
    _, model = single_task
    priority = tie_priority(model.n_states, "random", seed)
    V, policy = policy_iteration(model, max_iter=30, ties="random", rng=seed)
    assert np.array_equal(greedy_policy(q_values(model, V), priority), policy)
    ups = np.zeros(model.n_states, dtype=int)
    assert np.array_equal(
        policy_iteration(model, max_iter=30, start=ups, ties="random", rng=seed)[1], policy
    )
    assert np.array_equal(value_iteration(model, ties="random", rng=seed)[1], policy)


def test_bad_tie_rules_are_one_line_errors(single_task):
    _, model = single_task
    with pytest.raises(OrlError, match="unknown tie rule 'sideways': use first"):
        policy_iteration(model, ties="sideways")
    with pytest.raises(OrlError, match="ties='random' needs a seed"):
        value_iteration(model, ties="random")


def test_metrics_default_is_first_and_seeds_only_random(default_world, single_task):
    probs, _ = single_task
    plain = policy_value(default_world, probs)
    assert policy_value(default_world, probs, ties="first", tie_seed=9) == plain
    values = {
        round(policy_value(default_world, probs, ties="random", tie_seed=s), 12) for s in range(6)
    }
    assert len(values) > 1
    a = planned(default_world, probs, ties="random", tie_seed=3)[2]
    b = policy_iteration(sparse_model(default_world, probs), ties="random", rng=3)[1]
    assert np.array_equal(a, b)
    assert model_value(default_world, probs, ties="random") == model_value(
        default_world, probs, ties="random", tie_seed=0
    )


def test_policy_records_its_tie_rule(default_world, single_task):
    probs, _ = single_task
    assert plan_policy(default_world, probs).meta["ties"] == "first"
    p = plan_policy(default_world, probs, ties="random", tie_seed=4)
    assert p.meta["ties"] == "random" and p.meta["tie_seed"] == 4
    model = sparse_model(default_world, probs)
    assert np.array_equal(p.actions, policy_iteration(model, ties="random", rng=4)[1])


# --- the CLI ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def few_data(tmp_path_factory, default_world):
    """A 30-transition dataset and its Single task model file."""
    d = tmp_path_factory.mktemp("ties")
    save_dataset(sample_dataset(default_world, 30, seed=1), d / "ds")
    ok("fit", d / "ds", "-m", "Single task", "--out", d / "single.parquet")
    return d / "ds", d / "single.parquet"


def _plan(tmp_path, few_data, name, *extra):
    ds, model = few_data
    out = tmp_path / f"{name}.parquet"
    info = json.loads(ok("plan", ds, "--model", model, "--out", out, "--json", *extra).stdout)
    return info, pq.read_table(out).column("action").to_pylist()


def test_cli_plan_random_ties_are_seeded(tmp_path, few_data):
    info0, first = _plan(tmp_path, few_data, "first")
    assert info0["ties"] == "first" and "tie_seed" not in info0
    info, a = _plan(tmp_path, few_data, "a", "--ties", "random")
    assert info["ties"] == "random" and info["tie_seed"] == 0
    assert a == _plan(tmp_path, few_data, "a0", "--ties", "random", "--tie-seed", "0")[1]
    assert a != _plan(tmp_path, few_data, "b", "--ties", "random", "--tie-seed", "1")[1]
    assert a != first


def test_cli_eval_and_compare_take_the_tie_rule(few_data):
    ds, model = few_data
    base = json.loads(ok("eval", ds, "--model", model, "--json").stdout)
    assert base["ties"] == "first"
    values = set()
    for s in range(4):
        rnd = ok("eval", ds, "--model", model, "--json", "--ties", "random", "--tie-seed", s)
        info = json.loads(rnd.stdout)
        assert info["ties"] == "random" and info["tie_seed"] == s
        assert info["kl"] == base["kl"] and info["optimal_value"] == base["optimal_value"]
        values.add(info["value"])
    assert len(values) > 1
    text = ok("eval", ds, "--model", model, "--ties", "random", "--tie-seed", "2").stdout
    assert "ties: random (seed 2)" in text
    cmp = ok("compare", ds, "-m", "Single task", "--json", "--ties", "random", "--tie-seed", 2)
    row = json.loads(cmp.stdout)["methods"][0]
    assert (
        row["value"]
        == json.loads(
            ok("eval", ds, "--model", model, "--json", "--ties", "random", "--tie-seed", 2).stdout
        )["value"]
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--ties", "sideways"], "error: --ties: unknown tie rule 'sideways': use first"),
        (["--tie-seed", "3"], "error: --tie-seed seeds --ties random: add --ties random"),
        (["--ties", "random", "--tie-seed", "-1"], "error: --tie-seed -1: a seed must be"),
    ],
)
@pytest.mark.parametrize("command", ["eval", "plan", "compare"])
def test_cli_bad_tie_options_are_one_line_errors(tmp_path, few_data, command, args, message):
    ds, model = few_data
    extra = {
        "eval": ["--model", model],
        "plan": ["--model", model, "--out", tmp_path / "p.parquet"],
        "compare": ["-m", "Single task"],
    }[command]
    res = run(command, ds, *extra, *args)
    assert res.exit_code == 2 and res.stderr.startswith(message), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "p.parquet").exists()


# --- specs, sweeps, stores and reports -------------------------------------------------------
SPEC = """
name = "tiny"
obs_dims = [2]
ns = [30]
runs = 2
methods = ["Comp(1)", "Single task"]
base_seed = 5
"""


def test_spec_key_and_fingerprints(tmp_path):
    plain, first, rnd, bad = (tmp_path / f"{n}.toml" for n in ("p", "f", "r", "b"))
    plain.write_text(SPEC)
    first.write_text(SPEC + 'ties = "first"\n')
    rnd.write_text(SPEC + 'ties = "random"\n')
    bad.write_text(SPEC + 'ties = "up"\n')
    p, f, r = load_spec(plain), load_spec(first), load_spec(rnd)
    assert p.ties == f.ties == "first" and r.ties == "random"
    assert p.fingerprint == f.fingerprint != r.fingerprint
    assert p.with_ties("random").fingerprint == r.fingerprint
    assert p.with_ties(None) is p
    with pytest.raises(OrlError, match=r"b\.toml: 'ties': unknown tie rule 'up'"):
        load_spec(bad)


def test_shipped_specs_keep_their_fingerprints():
    """No shipped spec sets the key, and the default leaves the fingerprint as it was."""
    offline = [s for p in shipped_specs() for s in load_specs(p) if not hasattr(s, "kind")]
    assert {"paper-2d", "paper-10d", "fig3a", "fig3b"} <= {s.name for s in offline}
    for spec in offline:
        assert spec.ties == "first"
        assert spec.with_ties("first").fingerprint == spec.fingerprint
        assert spec.with_ties("random").fingerprint != spec.fingerprint


def test_tie_seed_is_per_run_and_independent_of_method_order(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(SPEC + 'ties = "random"\n')
    spec = load_spec(path)
    assert spec.tie_seed(30, 0) == tie_seed(spec, 30, 0) != tie_seed(spec, 30, 1)
    assert load_spec(path).with_ties("first").tie_seed(30, 0) is None
    rows = {r["method"]: r for r in run_task(spec, (2, 30, 0))}
    back = dataclasses.replace(spec, methods=tuple(reversed(spec.methods)))
    for r in run_task(back, (2, 30, 0)):
        assert r["value"] == rows[r["method"]]["value"]
    # the first rule's numbers are the default's, the random rule changes Single task only
    first = {r["method"]: r for r in run_task(spec.with_ties("first"), (2, 30, 0))}
    assert first["Comp(1)"]["value"] == rows["Comp(1)"]["value"]
    assert all(first[m]["kl"] == rows[m]["kl"] for m in rows)


def test_cli_run_ties_override_needs_its_own_store(tmp_path):
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC)
    store = tmp_path / "store"
    ok("run", spec, "--results", store, "-q", "--ties", "random")
    manifest = json.loads((store / "manifest.json").read_text())
    entry = manifest["experiments"]["tiny/main"]
    assert entry["spec"]["ties"] == "random"
    assert entry["fingerprint"] == load_spec(spec).with_ties("random").fingerprint
    res = run("run", spec, "--results", store, "-q")  # the spec's own rule: first
    assert res.exit_code == 2 and "fingerprint" in res.stderr
    bad = run("run", spec, "--results", tmp_path / "other", "-q", "--ties", "up")
    assert bad.exit_code == 2 and bad.stderr.startswith("error: --ties: unknown tie rule 'up'")
    assert not (tmp_path / "other").exists()
    tables = report(store, paper=False)
    value = next(t for t in tables if t.metric == "value")
    kl = next(t for t in tables if t.metric == "kl")
    assert "ties: random" in value.description and value.label.endswith("-ties-random")
    assert "ties" not in kl.description and "ties" not in kl.label
    md = ok("report", store, "--no-paper", "--format", "md").stdout
    assert "2-D observations, ties: random)" in md


def test_random_ties_give_the_same_store_with_one_or_two_workers(tmp_path):
    from orl_cli.experiments.sweep import run_sweep
    from orl_cli.store.results import ResultStore

    path = tmp_path / "r.toml"
    path.write_text(SPEC + 'ties = "random"\n')
    spec = load_spec(path)
    run_sweep(spec, ResultStore(tmp_path / "j1"), jobs=1)
    run_sweep(spec, ResultStore(tmp_path / "j2"), jobs=2)
    keep = ["n", "run", "method", "kl", "value", "optimal_value"]
    a, b = (ResultStore(tmp_path / d).read()[keep] for d in ("j1", "j2"))
    a, b = (x.sort_values(["n", "run", "method"], ignore_index=True) for x in (a, b))
    assert a.equals(b) and len(a) == 4


def test_value_against_n_figure_names_random_ties(tmp_path, monkeypatch, default_world):
    from orl_cli.experiments.sweep import run_sweep
    from orl_cli.figures import store as store_figures
    from orl_cli.store.results import ResultStore

    path = tmp_path / "r.toml"
    path.write_text(SPEC.replace("ns = [30]", "ns = [30, 40]") + 'ties = "random"\n')
    store = ResultStore(tmp_path / "s")
    run_sweep(load_spec(path), store)
    titles = []
    real = store_figures.versus_n_figure
    monkeypatch.setattr(
        store_figures, "versus_n_figure", lambda g, m, t: titles.append(t) or real(g, m, t)
    )
    store_figures.store_figures(store, tmp_path, "png", [], default_world)
    assert titles == ["tiny: KL, 2-D", "tiny: value, 2-D, ties: random"]
