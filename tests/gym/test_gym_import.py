"""Worlds imported from Gymnasium reproduce the environment's own P exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import ok, run
from mdp_tables import gym_table, orl_table, value_iteration

gym = pytest.importorskip("gymnasium")

from orl_cli.datasets.dataset import load_dataset  # noqa: E402
from orl_cli.gym.importer import collect, frozen_lake_map, world_from_gym  # noqa: E402
from orl_cli.planning.metrics import optimal_value  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402

ENVS = [
    ("FrozenLake-v1", {"map_name": "8x8"}),
    ("FrozenLake-v1", {"map_name": "4x4"}),
    ("FrozenLake-v1", {"map_name": "4x4", "is_slippery": False}),
    ("FrozenLake-v1", {"map_name": "8x8", "success_rate": 0.6, "reward_schedule": (2, -1, 0)}),
    ("CliffWalking-v1", {}),
    ("CliffWalking-v1", {"is_slippery": True}),
    # maps of any size: Gymnasium's seeded random maps, and rows given as --desc
    ("FrozenLake-v1", frozen_lake_map("5x5", map_seed=3)),
    ("FrozenLake-v1", {**frozen_lake_map("7x7", map_seed=1), "is_slippery": False}),
    ("FrozenLake-v1", frozen_lake_map(desc="SFH,FFF,HFG")),
]


@pytest.mark.parametrize(("env_id", "kwargs"), ENVS)
def test_imported_world_is_the_environments_P(env_id, kwargs):
    env = gym.make(env_id, **kwargs).unwrapped
    world = world_from_gym(env_id, **kwargs)
    actions = json.loads(world.source)["actions"]
    P = env.P
    assert world.n_states == len(P)
    reachable = set()
    for li, s in enumerate(world.learnable_states):
        for a in range(4):
            mine, theirs = orl_table(world, li, a), gym_table(P, int(s), actions[a])
            assert mine.keys() == theirs.keys(), (s, a)
            for s2, (p, pr, done) in theirs.items():
                assert mine[s2][0] == pytest.approx(p, abs=1e-15), (s, a, s2)
                assert mine[s2][1] == pytest.approx(pr, abs=1e-12), (s, a, s2)
                assert mine[s2][2] == done, (s, a, s2)
                reachable.add(s2)
    for s in set(range(world.n_states)) - set(world.learnable_states.tolist()):
        ends = all(d for a in range(4) for _, s2, _, d in P[s][a] if s2 == s)
        assert world.terminal[s] or s not in reachable, s  # terminal, or never entered
        assert not world.terminal[s] or ends or s not in reachable or env_id.startswith("Cliff")
    start = int(np.argmax(env.initial_state_distrib))
    assert world.start == start
    assert optimal_value(world) == pytest.approx(value_iteration(P, world.gamma, start), abs=1e-9)


def test_collected_data_follows_the_environment():
    world = world_from_gym("FrozenLake-v1", map_name="4x4")
    s, a, s2, r = collect(world, 6000, seed=3)
    o = world.outcome_of(s, s2)
    assert (o >= 0).all()
    li = world.learnable_index[s]
    counts = np.zeros_like(world.true_outcome_probs)
    np.add.at(counts, (li, a, o), 1.0)
    freq = counts.sum(axis=0) / counts.sum(axis=(0, 2))[:, None]
    expected = world.true_outcome_probs.mean(axis=0)
    np.testing.assert_allclose(freq, expected, atol=0.03)
    np.testing.assert_array_equal(r, world.outcome_rewards[li, a, o])
    again = collect(world, 6000, seed=3)
    np.testing.assert_array_equal(again[2], s2)


def test_cli_gym_import_and_data_from_gym(tmp_path):
    f = tmp_path / "fl8.toml"
    ok("gym", "import", "FrozenLake-v1", "--map-name", "8x8", "--out", f)
    w = load_world(f)
    assert w.fingerprint == world_from_gym("FrozenLake-v1", map_name="8x8").fingerprint
    shown = json.loads(ok("world", "show", f, "--json").stdout)
    assert shown["optimal_value"] == pytest.approx(optimal_value(w))
    ok(
        "data",
        "--from-gym",
        "FrozenLake-v1",
        "--map-name",
        "8x8",
        "-n",
        "300",
        "--out",
        tmp_path / "d",
    )
    ds = load_dataset(tmp_path / "d")
    assert ds.n == 300 and ds.world.fingerprint == w.fingerprint
    assert ds.rewards is not None and set(np.unique(ds.rewards)) <= {0.0, 1.0}
    ok("fit", tmp_path / "d", "-m", "Sim(CV)", "--out", tmp_path / "m.parquet")
    bad = run("gym", "import", "Taxi-v3", "--out", tmp_path / "t.toml")
    assert bad.exit_code == 2 and "not an environment orl can import" in bad.stderr
    assert not (tmp_path / "t.toml").exists()


def test_cli_gym_import_maps_of_any_size(tmp_path):
    out = tmp_path / "fl5.toml"
    ok("gym", "import", "FrozenLake-v1", "--map-name", "5x5", "--map-seed", "3", "--out", out)
    world = load_world(out)
    env = gym.make("FrozenLake-v1", **frozen_lake_map("5x5", map_seed=3)).unwrapped
    assert world.height == world.width == 5
    start = int(np.argmax(env.initial_state_distrib))
    assert optimal_value(world) == pytest.approx(
        value_iteration(env.P, world.gamma, start), abs=1e-9
    )
    ok("gym", "import", "FrozenLake-v1", "--desc", "SFF,FHF,FFG", "--out", tmp_path / "d.toml")
    assert load_world(tmp_path / "d.toml").layout == ("SFF", "FHF", "FFG")
    for args, says in (
        (("--map-name", "5x6"), "give NxN"),
        (("--desc", "SFF,FH"), "rows of equal length"),
        (("--desc", "FFF,FHF,FFG"), "one S"),
        (("--map-name", "4x4", "--desc", "SFFG"), "not both"),
    ):
        res = run("gym", "import", "FrozenLake-v1", *args, "--out", tmp_path / "x.toml")
        assert res.exit_code == 2 and says in res.stderr and "Traceback" not in res.output
        assert not (tmp_path / "x.toml").exists()
    res = run("gym", "import", "CliffWalking-v0", "--out", tmp_path / "x.toml")
    assert res.exit_code == 2 and "CliffWalking-v1" in res.stderr


def test_episodic_collection_from_the_environment(tmp_path):
    """--from-gym --collect random-walk / epsilon-greedy: episodes from the environment's own
    reset, each next state the following step's state until an end; with epsilon 0 on the
    deterministic lake every action is the optimal policy's, and the goal is reached."""
    from orl_cli.planning.solve import plan, sparse_model

    world = world_from_gym("FrozenLake-v1", is_slippery=False)
    s, a, s2, r = collect(world, 400, seed=5, policy="random-walk")
    ended = world.learnable_index[s2[:-1]] < 0  # entered a hole or the goal
    assert (s[1:][ended] == world.start).all()  # a new episode starts at S
    assert (s[1:][~ended] == s2[:-1][~ended]).all() and ended.any()
    assert set(np.unique(a)) == {0, 1, 2, 3} and s[0] == world.start
    s, a, s2, r = collect(world, 60, seed=5, policy="epsilon-greedy", epsilon=0.0)
    expert = plan(sparse_model(world, world.true_outcome_probs))
    assert (a == expert[world.learnable_index[s]]).all()
    assert r.sum() == 10  # six steps to the goal: ten episodes in 60 steps, each paid 1
    taxi = world_from_gym("Taxi-v4")
    _, a, _, _ = collect(taxi, 300, seed=1, policy="random-walk")
    assert set(np.unique(a)) == set(range(6))
    d = tmp_path / "d"
    ok("data", "--from-gym", "Taxi-v4", "--collect", "random-walk", "-n", "300", "--out", d)
    assert load_dataset(d).n == 300
