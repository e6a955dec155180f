"""Terrain worlds: the world TOML, moves, bounces, teleports, observations, and the paper's
world kept bit-identical."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from helpers import ok, run

from orl_cli.datasets.dataset import load_dataset, sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import fit_dataset
from orl_cli.planning import solve
from orl_cli.planning.metrics import optimal_value
from orl_cli.planning.solve import policy_iteration, sparse_model
from orl_cli.utils.resources import data_path
from orl_cli.world.files import load_world, world_from_dict
from orl_cli.world.observations import GaussianClasses
from orl_cli.world.terrains import STAY, outcome_index

T3 = data_path("worlds", "terrains-3.toml")
UP, DOWN, LEFT, RIGHT = range(4)


def _h(*arrays) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a).tobytes())
    return m.hexdigest()[:16]


def test_the_papers_world_is_bit_identical_to_before_terrains(default_world):
    """Hashes taken before terrain worlds existed (commit 9f4f93c)."""
    w = default_world
    assert _h(w.true_outcome_probs) == "790d013a1d9c4fcf"
    assert _h(w.outcome_next_state) == "4090694a679c941e"
    assert w.fingerprint == "1185bfdffbbe5f36"
    # the observation std before the calibration changed the default (observations.py)
    before = GaussianClasses(std=0.5)
    ds = sample_dataset(w, 500, 7, obs_dim=10, classes=before)
    assert _h(ds.observations, ds.states, ds.actions, ds.next_states, ds.outcomes) == (
        "dd3409be37b150f3"
    )
    ds = sample_dataset(w, 500, 7, obs_dim=3, obs_kind="discrete")
    assert _h(ds.observations, ds.states, ds.next_states) == "4cc85b9eced5eeea"
    m = sparse_model(w, w.true_outcome_probs)
    assert _h(m.P.data, m.P.indices, m.P.indptr, m.r) == "ae4a4d9db4a94a62"
    # the sparse path's exact solve (SuperLU) as before; the small worlds' banded LU since
    # issue 21 (planning/padded.py) ends 2 ulp away
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(solve, "PADDED_MAX_STATES", 0)
        sparse = sparse_model(w, w.true_outcome_probs)
        assert float(policy_iteration(sparse)[0][sparse.start]) == 0.7975431066293079
    assert optimal_value(w) == 0.7975431066293077


def _toml(tmp_path, body: str, layout: str, name="w.toml"):
    f = tmp_path / name
    f.write_text(f'layout = """\n{layout}\n"""\n{body}')
    return f


BASE = """
[terrains.grass]
char = "."
moves = { forward = 0.8, stay = 0.2 }
[terrains.start]
char = "S"
like = "grass"
start = true
[terrains.goal]
char = "G"
terminal = true
reward = 1.0
"""


def test_relative_moves_rotate_with_the_action(tmp_path):
    body = (
        BASE + '[terrains.ice]\nchar = "~"\nmoves = { forward = 0.4, left = 0.35, right = 0.25 }\n'
    )
    w = load_world(_toml(tmp_path, body, ".....\n.~~..\nS...G"))
    ice = w.learnable_index[1 * 5 + 2]
    p = w.true_outcome_probs[ice]
    assert p[UP, outcome_index(-1, 0)] == 0.4
    assert p[UP, outcome_index(0, -1)] == 0.35 and p[UP, outcome_index(0, 1)] == 0.25
    assert p[RIGHT, outcome_index(0, 1)] == 0.4
    assert p[RIGHT, outcome_index(-1, 0)] == 0.35 and p[RIGHT, outcome_index(1, 0)] == 0.25
    assert p[DOWN, outcome_index(0, 1)] == 0.35 and p[LEFT, outcome_index(1, 0)] == 0.35
    np.testing.assert_allclose(w.true_outcome_probs.sum(axis=2), 1.0)


def test_grid_border_and_walls_bounce(tmp_path):
    body = BASE + '[terrains.wall]\nchar = "%"\nblocking = true\n'
    w = load_world(_toml(tmp_path, body, "..%\nS.G"))  # no edge ring: the border bounces
    s = w.learnable_index[w.start]  # bottom-left corner
    p = w.true_outcome_probs[s]
    assert p[LEFT, STAY] == 1.0 and p[DOWN, STAY] == 1.0  # into the border: stay
    assert p[UP, outcome_index(-1, 0)] == 0.8 and p[UP, STAY] == pytest.approx(0.2)
    mid_top = w.learnable_index[1]
    assert w.true_outcome_probs[mid_top, RIGHT, STAY] == 1.0  # into the wall
    assert w.learnable_index[2] == -1  # nobody stands on a wall
    # a blocked displacement leads back to the state and is observed as "stay"
    assert w.outcome_next_state[mid_top, outcome_index(0, 1)] == 1
    assert w.outcome_of(np.array([1]), np.array([1]))[0] == STAY
    assert w.outcome_rewards[mid_top, RIGHT, STAY] == 0.0


def test_teleport_sends_to_its_cell_with_its_reward(tmp_path):
    """CliffWalking's cliff: entering it costs -100 and puts the agent back on S."""
    body = """
[terrains.floor]
char = "."
actions = { up = { n = 1.0 }, down = { s = 1.0 }, left = { w = 1.0 }, right = { e = 1.0 } }
reward = -1.0
[terrains.start]
char = "S"
like = "floor"
start = true
[terrains.cliff]
char = "C"
reward = -100.0
teleport = "S"
[terrains.goal]
char = "G"
terminal = true
reward = -1.0
"""
    w = load_world(_toml(tmp_path, body, "....\n....\nSCCG"))
    above = w.learnable_index[1 * 4 + 2]  # above the second cliff cell
    # down and down-left both enter the cliff: one observable outcome stands for both
    o = w.outcome_of(np.array([6]), np.array([w.start]))[0]
    assert o in (outcome_index(1, 0), outcome_index(1, -1))
    assert w.true_outcome_probs[above, DOWN, o] == 1.0
    assert w.outcome_next_state[above, o] == w.start
    assert w.outcome_rewards[above, DOWN, o] == -100.0
    assert not w.outcome_terminal[above, o]
    # from above the first cliff cell the start is a diagonal neighbour: that is the outcome
    first = w.learnable_index[1 * 4 + 1]
    diag = outcome_index(1, -1)
    assert w.true_outcome_probs[first, DOWN, diag] == 1.0
    assert w.outcome_rewards[first, DOWN, diag] == -100.0
    assert w.outcome_rewards[first, LEFT, outcome_index(0, -1)] == -1.0
    # the optimal path walks around the cliff: 3 steps of -1 then the goal's -1
    assert optimal_value(w) == pytest.approx(-(1 + 0.99 + 0.99**2 + 0.99**3 + 0.99**4))


def test_merged_outcomes_average_their_rewards(tmp_path):
    body = """
[terrains.floor]
char = "."
moves = { forward = 0.5, left = 0.5 }
[terrains.start]
char = "S"
like = "floor"
start = true
[terrains.trap]
char = "C"
reward = -10.0
teleport = "S"
[terrains.goal]
char = "G"
terminal = true
reward = 1.0
"""
    w = load_world(_toml(tmp_path, body, ".C.\nS.G"))
    here = w.learnable_index[1 * 3 + 1]  # bottom middle; up -> trap -> S, left -> S
    left = outcome_index(0, -1)
    assert w.true_outcome_probs[here, UP, left] == 1.0
    assert w.outcome_rewards[here, UP, left] == pytest.approx(0.5 * -10.0 + 0.5 * 0.0)


def test_terrains_3_world_and_its_observations():
    w = load_world(T3)
    assert w.is_terrain_world and w.name == "terrains-3"
    counts = w.terrain_counts()
    assert counts["ice"] == 18 and counts["mud"] == 24 and counts["wall"] == 12
    assert 0.7 < optimal_value(w) < 0.8
    ds = sample_dataset(w, 0, 3, obs_dim=2)
    cls = ds.regions.region_class(w)
    names = [w.terrain_set[i].name for i in w.terrain_of[w.learnable_states]]
    for c, mean in ((0, (1, 1)), (1, (4, 1)), (2, (1, 4))):
        assert {n for n, k in zip(names, cls, strict=True) if k == c} <= {
            "grass",
            "start",
            "ice",
            "mud",
        }
        np.testing.assert_allclose(ds.observations[cls == c].mean(axis=0), mean, atol=0.3)
    assert set(cls[[n == "ice" for n in names]]) == {1}
    assert set(cls[[n == "start" for n in names]]) == {0}  # like grass: grass's class


def test_terrain_world_round_trips_through_world_json_and_datasets(tmp_path):
    w = load_world(T3)
    again = world_from_dict(json.loads(json.dumps(w.to_dict())))
    assert again.fingerprint == w.fingerprint
    np.testing.assert_array_equal(again.true_outcome_probs, w.true_outcome_probs)
    ds = sample_dataset(w, 300, 1, obs_dim=2)
    back = load_dataset(save_dataset(ds, tmp_path / "d"))
    assert back.world.fingerprint == w.fingerprint
    np.testing.assert_array_equal(back.outcomes, ds.outcomes)
    probs, _ = fit_dataset(back, "Comp(3)", seed=0)
    assert probs.shape == (w.n_learnable, 4, 9)


BAD = {
    "unknown key": (
        '[terrains.grass]\nchar = "."\nmoves = {forward = 1.0}\nspeed = 2\n',
        "unknown key",
    ),
    "sum": ('[terrains.grass]\nchar = "."\nmoves = {forward = 0.5}\n', "sum to 0.5, not 1"),
    "both forms": (
        '[terrains.grass]\nchar = "."\nmoves = {forward = 1.0}\nactions = {}\n',
        "exactly one of them",
    ),
    "bad move": ('[terrains.grass]\nchar = "."\nmoves = {sideways = 1.0}\n', "unknown move"),
    "negative": (
        '[terrains.grass]\nchar = "."\nmoves = {forward = 1.5, stay = -0.5}\n',
        "not a probability",
    ),
    "char twice": (
        '[terrains.grass]\nchar = "S"\nmoves = {forward = 1.0}\n',
        "names two terrains",
    ),
    "like cycle": ('[terrains.grass]\nchar = "."\nlike = "grass"\n', "'like' makes a cycle"),
    "teleport nowhere": ('[terrains.hole]\nchar = "H"\nteleport = "Z"\n', "teleports to 'Z'"),
    "terminal moves": (
        '[terrains.hole]\nchar = "H"\nterminal = true\nmoves = {stay = 1.0}\n',
        "has no moves",
    ),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_terrain_files_name_the_problem(tmp_path, name):
    extra, pattern = BAD[name]
    rest = BASE.replace('[terrains.grass]\nchar = "."\nmoves = { forward = 0.8, stay = 0.2 }\n', "")
    start = rest.replace('like = "grass"\n', "moves = { forward = 1.0 }\n")
    f = _toml(tmp_path, extra + start, "..H\nS.G")
    with pytest.raises(OrlError, match=pattern):
        load_world(f)


def test_layout_characters_must_be_declared(tmp_path):
    with pytest.raises(OrlError, match="'x' that no terrain declares"):
        load_world(_toml(tmp_path, BASE, "..x\nS.G"))
    with pytest.raises(OrlError, match="on exactly one cell"):
        load_world(_toml(tmp_path, BASE, "S.S\n..G"))


def test_failure_probabilities_are_refused_for_terrain_worlds():
    with pytest.raises(OrlError, match="terrain world's moves are set in its file"):
        load_world(T3, fail_normal=0.2)
    assert load_world(T3, gamma=0.9).gamma == 0.9


def test_cli_takes_any_world_file(tmp_path):
    res = ok("world", "show", T3, "--json", "--png", tmp_path / "w.png")
    info = json.loads(res.stdout)
    assert info["terrains"]["ice"] == 18 and info["name"] == "terrains-3"
    assert (tmp_path / "w.png").read_bytes()[:4] == b"\x89PNG"
    ok("data", "--out", tmp_path / "d", "--world", T3, "-n", "50", "--seed", "2")
    assert load_dataset(tmp_path / "d").world.fingerprint == load_world(T3).fingerprint
    shown = ok("world", "show", tmp_path / "d" / "world.json", "--json")
    assert json.loads(shown.stdout)["fingerprint"] == info["fingerprint"]
    text = ok("world", "show", T3).stdout
    assert "~ ice (18)" in text and "optimal value" in text
    bad = run("world", "show", T3, "--fail-normal", "0.3")
    assert bad.exit_code == 2 and "terrain world's moves" in bad.stderr


def test_spec_with_a_world_file(tmp_path):
    from orl_cli.experiments.specs import load_spec

    spec = load_spec("terrains-3")
    assert spec.world().fingerprint == load_world(T3).fingerprint
    f = tmp_path / "s.toml"
    f.write_text(
        'name = "t"\nworld = "terrains-3"\nobs_dims = [2]\nns = [20]\nruns = 1\n'
        'methods = ["Comp(1)"]\nbase_seed = 1\ngamma = 0.9\n'
    )
    assert load_spec(f).world().gamma == 0.9
    f.write_text(f.read_text() + 'layout = "default"\n')
    with pytest.raises(OrlError, match="one of 'world', 'layout'"):
        load_spec(f)
