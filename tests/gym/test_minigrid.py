"""MiniGrid's static layouts as tabular worlds: states (cell, direction), MiniGrid's three
moving actions, an optional slip; the true model is MiniGrid's own step (checked here by
stepping a fresh environment, independently of the importer), values are value iteration on
it, a hand-derived value for the deterministic Empty-5x5, and the pipeline runs on it."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("minigrid")
gym = pytest.importorskip("gymnasium")

from helpers import ok, run  # noqa: E402

from orl_cli.datasets.dataset import load_dataset  # noqa: E402
from orl_cli.gym.importer import world_from_gym  # noqa: E402
from orl_cli.planning.metrics import optimal_value  # noqa: E402
from orl_cli.world.files import load_world  # noqa: E402

LAVA = "MiniGrid-LavaCrossingS9N1-v0"


def test_empty_5x5_value_by_hand():
    w = world_from_gym("MiniGrid-Empty-5x5-v0", gamma=0.9)
    # 3x3 inside the walls, the goal's cell ends: 8 cells x 4 directions to act in
    assert (w.n_states, w.n_actions, w.n_learnable) == (100, 3, 32)
    assert w.action_names == ("left", "right", "forward")
    # start (1, 1) facing east, goal (3, 3): forward, forward, right, forward, forward
    assert optimal_value(w) == pytest.approx(0.9**4, abs=1e-12)
    start = (1 * 5 + 1) * 4  # (x=1, y=1), facing east
    assert w.start == start
    li = {int(s): i for i, s in enumerate(w.learnable_states)}
    assert w.obs_class[li[start + 3]] == 1  # facing north: a wall ahead
    assert w.obs_class[li[start]] == 0  # facing east: free


def independent_values(env_id, slip, gamma, tol=1e-13):
    """Value iteration on a table built by stepping MiniGrid itself from every cell and
    direction (no orl code): the start's optimal value."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    start = (tuple(int(v) for v in env.agent_pos), int(env.agent_dir))
    table, todo = {}, [start]
    while todo:
        s = todo.pop()
        if s in table:
            continue
        table[s] = []
        for a in range(3):
            env.agent_pos, env.agent_dir, env.step_count = s[0], s[1], 0
            _, r, term, _, _ = env.step(a)
            s2 = (tuple(int(v) for v in env.agent_pos), int(env.agent_dir))
            table[s].append((s2, float(r > 0), term))
            if not term:
                todo.append(s2)
    V = dict.fromkeys(table, 0.0)
    while True:
        new = {}
        for s, outs in table.items():

            def q(a, outs=outs, V=V):
                exp = 0.0
                for b, (s2, r, term) in enumerate(outs):
                    p = (1 - slip) * (a == b) + slip / 3
                    exp += p * (r + (0.0 if term else gamma * V[s2]))
                return exp

            new[s] = max(q(a) for a in range(3))
        if max(abs(new[s] - V[s]) for s in V) < tol:
            return new[start], len(table)
        V = new


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_values_are_value_iteration_on_minigrid(slip):
    w = world_from_gym(LAVA, gamma=0.95, slip=slip)
    value, n_states = independent_values(LAVA, slip, 0.95)
    assert w.n_learnable == n_states
    assert optimal_value(w) == pytest.approx(value, abs=1e-9)
    assert (w.true_outcome_probs.sum(axis=2) == pytest.approx(1.0)) and w.n_outcomes == 4


def test_the_pipeline_runs_on_slippery_minigrid(tmp_path):
    world = tmp_path / "lava.json"
    ok("gym", "import", LAVA, "--slip", "0.2", "--out", world)
    w = load_world(world)
    assert w.fingerprint == world_from_gym(LAVA, slip=0.2).fingerprint
    d = tmp_path / "d"
    ok("data", "--world", world, "-n", "600", "--seed", "2", "--out", d)
    assert set(np.unique(load_dataset(d).actions)) == {0, 1, 2}
    rows = json.loads(ok("compare", d, "-m", "Comp(2)", "-m", "Single task", "--json").stdout)
    comp, single = rows["methods"]
    # two observation classes decide forward's outcome: pooling beats one model per state
    assert comp["kl"] < single["kl"]
    assert comp["optimal_value"] == pytest.approx(optimal_value(w))


def test_bad_minigrid_requests_are_one_line_errors(tmp_path):
    for args, says in (
        (("MiniGrid-DoorKey-5x5-v0",), "static layouts"),
        ((LAVA, "--slip", "1.5"), "--slip 1.5"),
        (("FrozenLake-v1", "--slip", "0.1"), "--slip is for MiniGrid"),
        (("MiniGrid-Nope-v0",), "cannot make"),
    ):
        res = run("gym", "import", *args, "--out", tmp_path / "w.json")
        assert res.exit_code == 2 and says in res.stderr, res.output
        assert "Traceback" not in res.output
    assert not list(tmp_path.iterdir())
