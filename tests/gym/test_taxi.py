"""Any discrete MDP: Gymnasium's Taxi-v4 (500 states, 6 actions, no grid of orl's) imported as
a tabular world whose outcome classes come from its decoded state; its true model is the
environment's P exactly, orl's optimal value is value iteration on P, and the whole pipeline
(data, fit, eval, compare, plan, export) runs on it."""

from __future__ import annotations

import json

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from helpers import ok, run  # noqa: E402
from mdp_tables import gym_table, orl_table, value_iteration  # noqa: E402

from orl_cli.datasets.dataset import load_dataset  # noqa: E402
from orl_cli.gym.importer import world_from_gym  # noqa: E402
from orl_cli.planning.metrics import optimal_value  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402
from orl_cli.world.mdp import TabularWorld  # noqa: E402


@pytest.fixture(scope="module")
def taxi():
    return gym.make("Taxi-v4").unwrapped, world_from_gym("Taxi-v4")


def test_the_world_is_the_environments_P(taxi):
    env, w = taxi
    assert isinstance(w, TabularWorld)
    assert (w.n_states, w.n_actions, w.n_learnable) == (500, 6, 400)
    assert w.action_names == ("south", "north", "east", "west", "pickup", "dropoff")
    assert "stay, passenger in" in w.outcome_names and len(w.outcome_names) == 7
    for li, s in enumerate(w.learnable_states):
        for a in range(6):
            theirs, mine = gym_table(env.P, int(s), a), orl_table(w, li, a)
            assert mine.keys() == theirs.keys(), (s, a)
            for s2, (prob, pr, done) in theirs.items():
                assert mine[s2][:2] == pytest.approx([prob, pr], abs=1e-12), (s, a, s2)
                assert mine[s2][2] == done, (s, a, s2)


def test_values_are_value_iteration_on_P(taxi):
    env, w = taxi
    assert w.start == int(np.flatnonzero(env.initial_state_distrib)[0])
    assert optimal_value(w) == pytest.approx(value_iteration(env.P, w.gamma, w.start), abs=1e-8)
    other = world_from_gym("Taxi-v4", start=123, gamma=0.9)
    assert optimal_value(other) == pytest.approx(value_iteration(env.P, 0.9, 123), abs=1e-8)


def test_the_pipeline_runs_on_taxi(tmp_path):
    world = tmp_path / "taxi.json"
    ok("gym", "import", "Taxi-v4", "--out", world)
    w = load_world(world)
    assert w.fingerprint == world_from_gym("Taxi-v4").fingerprint
    d = tmp_path / "d"
    ok("data", "--world", world, "-n", "2500", "--seed", "1", "--out", d)
    ds = load_dataset(d)
    assert ds.n == 2500 and set(np.unique(ds.actions)) == set(range(6))
    ok("fit", d, "-m", "Comp(2)", "--out", d / "m.parquet")
    ev = json.loads(ok("eval", d, "--model", d / "m.parquet", "--json").stdout)
    rows = json.loads(ok("compare", d, "-m", "Comp(2)", "-m", "Single task", "--json").stdout)
    comp, single = rows["methods"]
    assert ev["kl"] == pytest.approx(comp["kl"], rel=1e-9) and comp["kl"] < single["kl"]
    assert ev["optimal_value"] == pytest.approx(optimal_value(w))
    assert set(ev["policy"].values()) <= set(w.action_names)
    info = json.loads(ok("plan", d, "--model", "true", "--out", d / "p.parquet", "--json").stdout)
    assert info["value"] == pytest.approx(optimal_value(w))
    ok("export", d, "--model", "true", "--to", "npz", "--out", d / "x.npz")
    mdp = np.load(d / "x.npz")
    assert mdp["transitions"].shape == (401, 6, 401)
    shown = json.loads(ok("world", "show", world, "--json").stdout)
    assert shown["kind"] == "mdp" and shown["n_states"] == 500


def test_bad_taxi_requests_are_one_line_errors(tmp_path):
    for args, says in (
        (("--out", tmp_path / "t.toml"), "write a .json world"),
        (("--out", tmp_path / "t.json", "--start", "0"), "not a start state"),
    ):
        res = run("gym", "import", "Taxi-v4", *args)
        assert res.exit_code == 2 and says in res.stderr and "Traceback" not in res.output
    res = run("gym", "import", "FrozenLake-v1", "--start", "3", "--out", tmp_path / "f.toml")
    assert res.exit_code == 2 and "--start" in res.stderr
    assert not list(tmp_path.iterdir())
