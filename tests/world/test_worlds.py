"""Layouts (parser, validation, random layouts) and the true transition model."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import CORRIDOR, SMALL
from hypothesis import given, settings
from hypothesis import strategies as st

from orl_cli.errors import OrlError
from orl_cli.world.files import load_world, world_from_dict
from orl_cli.world.layouts import random_layout, read_layout, validate_layout
from orl_cli.world.terrains import ACTION_DELTAS, ACTIONS, STAY, outcome_index
from orl_cli.world.worlds import OUTCOME_DELTAS, World


# --- the committed default layout ---------------------------------------------------------
def test_default_world_matches_design(default_world):
    w = default_world
    assert (w.height, w.width) == (15, 15)
    assert w.start == 13 * 15 + 1  # bottom-left interior cell
    gr, gc = divmod(w.goal, w.width)
    assert 1 <= gr <= 13 and 1 <= gc <= 13
    assert 0.25 <= w.slippery_fraction <= 0.35
    assert w.n_learnable == 13 * 13 - 1  # interior minus G
    assert w.name == "default"


def test_read_layout_skips_comments_blank_lines_and_trailing_spaces(tmp_path):
    f = tmp_path / "w.txt"
    f.write_text("; a comment\n\n" + "\n".join(r + "  " for r in SMALL) + "\n\n; end\n")
    assert read_layout(f) == SMALL
    w = load_world(f, gamma=0.9, fail_slippery=0.5, fail_normal=0.1)
    assert (w.gamma, w.fail_slippery, w.fail_normal, w.name) == (0.9, 0.5, 0.1, "w")


def test_cell_classification(small_world):
    w = small_world
    cells = {(r, c): ch for r, row in enumerate(SMALL) for c, ch in enumerate(row)}
    for (r, c), ch in cells.items():
        s = r * w.width + c  # state id = r * width + c
        assert w.cells[s] == ch
        assert w.terminal[s] == (ch in "#G")
        assert w.slippery[s] == (ch == "~")
        assert w.rewards[s] == {"G": 1.0, "#": -1.0}.get(ch, 0.0)
    assert w.start == 3 * 6 + 1 and w.goal == 1 * 6 + 4
    assert list(w.learnable_states) == [s for s in range(w.n_states) if not w.terminal[s]]
    assert list(w.learnable_index[w.learnable_states]) == list(range(w.n_learnable))
    assert (w.learnable_index[w.terminal] == -1).all()
    assert w.slippery_fraction == pytest.approx(2 / 12)


# --- layout errors ------------------------------------------------------------------------
BAD_LAYOUTS = {
    "ragged": (("#####", "#S.G#", "####"), r"row 3 has 4 cells.*same length"),
    "unknown char": (("#####", "#SxG#", "#####"), r"row 2 has unknown character.*'x'"),
    "tab char": (("#####", "#S\tG#", "#####"), r"unknown character"),
    "no start": (("#####", "#..G#", "#####"), r"found 0 start cells"),
    "two starts": (("######", "#SS.G#", "######"), r"found 2 start cells"),
    "no goal": (("#####", "#S..#", "#####"), r"found 0 goal cells"),
    "two goals": (("######", "#SG.G#", "######"), r"found 2 goal cells"),
    "ring gap top": (("##.##", "#S.G#", "#####"), r"outer ring"),
    "ring gap left": (("#####", ".S.G#", "#####"), r"outer ring"),
    "ring gap right": (("#####", "#S.G.", "#####"), r"outer ring"),
    "ring gap bottom": (("#####", "#S.G#", "###~#"), r"outer ring"),
    "start on ring": (("##S##", "#..G#", "#####"), r"outer ring"),
    "too few rows": (("#S.G#", "#####"), r"at least 3 rows"),
    "too few columns": (("##", "#S", "##"), r"at least 3 columns"),
    "unreachable": (("#######", "#S.#G.#", "#..#..#", "#######"), r"cannot be reached"),
    "goal walled in": (
        ("#######", "#S....#", "#..####", "#..#G.#", "#######"),
        r"cannot be reached",
    ),
}


@pytest.mark.parametrize("name", list(BAD_LAYOUTS))
def test_bad_layout_raises_orl_error_naming_problem(name):
    layout, pattern = BAD_LAYOUTS[name]
    with pytest.raises(OrlError, match=pattern):
        validate_layout(layout)
    with pytest.raises(OrlError, match=pattern):
        World(layout)


def test_orl_error_is_value_error():
    assert issubclass(OrlError, ValueError)


def test_bad_layout_file_message_names_the_file(tmp_path):
    f = tmp_path / "ragged.txt"
    f.write_text("#####\n#S.G#\n###\n")
    with pytest.raises(OrlError, match=r"ragged\.txt: row 3"):
        read_layout(f)


def test_missing_layout_file(tmp_path):
    with pytest.raises(OrlError, match=r"cannot read layout file .*nope\.txt"):
        read_layout(tmp_path / "nope.txt")


def test_binary_layout_file_is_a_user_error(tmp_path):
    f = tmp_path / "bin.txt"
    f.write_bytes(bytes(range(256)))
    with pytest.raises(OrlError, match=r"bin\.txt"):
        read_layout(f)


def test_diagonal_step_does_not_count_for_reachability():
    # G is only diagonally adjacent to the S component: no action reaches it.
    validate_layout(("#####", "#S.##", "##G.#", "#####"))  # S -> right -> down reaches G
    with pytest.raises(OrlError, match="cannot be reached"):
        validate_layout(("#####", "#S###", "##G.#", "#####"))


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"fail_slippery": 1.5}, "fail_slippery"),
        ({"fail_normal": -0.01}, "fail_normal"),
    ],
)
def test_world_parameter_errors(kwargs, pattern):
    with pytest.raises(OrlError, match=pattern):
        World(CORRIDOR, **kwargs)


# --- JSON form and fingerprint ------------------------------------------------------------
def test_world_dict_round_trip_and_fingerprint(small_world):
    d = json.loads(json.dumps(small_world.to_dict()))
    assert d == {
        "schema_version": 1,
        "layout": list(SMALL),
        "gamma": 0.99,
        "fail_slippery": 0.8,
        "fail_normal": 0.15,
    }
    back = world_from_dict(d)
    assert back == small_world and back.fingerprint == small_world.fingerprint
    assert World(SMALL, gamma=0.9).fingerprint != small_world.fingerprint
    assert World(SMALL, fail_normal=0.2).fingerprint != small_world.fingerprint
    assert len(small_world.fingerprint) == 16


def test_world_from_dict_defaults_and_errors():
    assert world_from_dict({"layout": list(CORRIDOR)}) == World(CORRIDOR)
    with pytest.raises(OrlError, match="missing key 'layout'"):
        world_from_dict({"gamma": 0.9}, source="x.json")
    with pytest.raises(OrlError, match="list of row strings"):
        world_from_dict({"layout": "#####"})
    with pytest.raises(OrlError, match="'gamma' must be a number, not 'high'"):
        world_from_dict({"layout": list(CORRIDOR), "gamma": "high"})
    with pytest.raises(OrlError, match="'fail_normal' must be a number, not '0.5'"):
        world_from_dict({"layout": list(CORRIDOR), "fail_normal": "0.5"})
    with pytest.raises(OrlError, match="unknown key.*fail_slipery"):
        world_from_dict({"layout": list(CORRIDOR), "fail_slipery": 0.5})
    with pytest.raises(OrlError, match=r"^x\.json: gamma"):
        world_from_dict({"layout": list(CORRIDOR), "gamma": 2.0}, source="x.json")
    with pytest.raises(OrlError, match=r"x\.json: found 0 goal"):
        world_from_dict({"layout": ["#####", "#S..#", "#####"]}, source="x.json")


# --- random layouts -----------------------------------------------------------------------
def test_random_layout_is_seeded():
    assert random_layout(11, 3) == random_layout(11, 3)
    assert len({random_layout(11, s) for s in range(5)}) == 5


@settings(max_examples=40, deadline=None)
@given(size=st.integers(5, 30), seed=st.integers(0, 2**32 - 1))
def test_random_layout_is_valid(size, seed):
    rows = random_layout(size, seed)
    w = World(rows)  # validates ring, S/G, reachability
    assert (w.height, w.width) == (size, size)
    assert w.start == (size - 2) * size + 1
    gr, gc = divmod(w.goal, size)
    assert 1 <= gr <= (size - 2) // 2 and gc >= 1 + (size - 2) // 2  # top-right quarter
    n = (size - 2) ** 2
    assert w.slippery_fraction == pytest.approx(round(0.3 * n) / n)


@pytest.mark.parametrize("size", [-1, 0, 3, 4])
def test_random_layout_too_small(size):
    with pytest.raises(OrlError, match=f"size {size} is too small"):
        random_layout(size, 0)


@pytest.mark.parametrize("frac", [-0.1, 1.0])
def test_random_layout_bad_fraction(frac):
    with pytest.raises(OrlError, match="slippery fraction"):
        random_layout(9, 0, frac)


@pytest.mark.parametrize("size, frac", [(5, 0.99), (15, 0.999), (5, 0.0)])
def test_random_layout_extreme_fractions_terminate(size, frac):
    w = World(random_layout(size, 1, frac))
    n = (size - 2) ** 2
    assert w.slippery_fraction == pytest.approx(min(round(frac * n), n - 2) / n)
    assert not w.slippery[w.start] and not w.slippery[w.goal]


# --- the true model -----------------------------------------------------------------------
def test_outcome_index_convention():
    assert ACTIONS == ("up", "down", "left", "right")
    assert ACTION_DELTAS == ((-1, 0), (1, 0), (0, -1), (0, 1))
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            o = outcome_index(dr, dc)
            assert o == (dr + 1) * 3 + (dc + 1)
            assert tuple(OUTCOME_DELTAS[o]) == (dr, dc)
    assert STAY == outcome_index(0, 0) == 4
    assert [outcome_index(*d) for d in ACTION_DELTAS] == [1, 7, 3, 5]


def test_true_model_rows_and_failure_probabilities(default_world):
    w = default_world
    p = w.true_outcome_probs
    assert p.shape == (w.n_learnable, 4, 9)
    np.testing.assert_allclose(p.sum(axis=2), 1.0, atol=1e-12)
    assert (p >= 0).all()
    slip = w.slippery[w.learnable_states]
    assert slip.any() and (~slip).any()
    np.testing.assert_allclose(p[slip, :, STAY], 0.8)
    np.testing.assert_allclose(p[~slip, :, STAY], 0.15)
    for a, (dr, dc) in enumerate(ACTION_DELTAS):
        move = outcome_index(dr, dc)
        np.testing.assert_allclose(p[slip, a, move], 0.2)
        np.testing.assert_allclose(p[~slip, a, move], 0.85)
        others = [o for o in range(9) if o not in (move, STAY)]
        assert (p[:, a, others] == 0).all()


def test_true_model_moves_to_the_right_cells(small_world):
    w = small_world
    # (2, 2) is slippery; its "up" neighbour is (1, 2), "right" is the slippery (2, 3).
    li = w.learnable_index[2 * 6 + 2]
    p = w.true_outcome_probs[li]
    nxt = w.outcome_next_state[li]
    expected = {0: 1 * 6 + 2, 1: 3 * 6 + 2, 2: 2 * 6 + 1, 3: 2 * 6 + 3}
    for a, cell in expected.items():
        dist = {int(nxt[o]): p[a, o] for o in range(9) if p[a, o] > 0}
        assert dist == pytest.approx({2 * 6 + 2: 0.8, cell: 0.2})
    # S (3, 1) is a normal cell: left runs into the edge (3, 0) with 0.85.
    li = w.learnable_index[w.start]
    dist = {int(w.outcome_next_state[li, o]): w.true_outcome_probs[li, 2, o] for o in range(9)}
    assert dist[3 * 6 + 0] == pytest.approx(0.85) and dist[w.start] == pytest.approx(0.15)


def test_failure_probabilities_are_configurable(small_world):
    w = World(SMALL, fail_slippery=0.5, fail_normal=0.0)
    slip = w.slippery[w.learnable_states]
    np.testing.assert_allclose(w.true_outcome_probs[slip, :, STAY], 0.5)
    np.testing.assert_allclose(w.true_outcome_probs[~slip, :, STAY], 0.0)
    np.testing.assert_allclose(w.true_outcome_probs.sum(axis=2), 1.0)


def test_outcome_next_state_and_outcome_of_are_inverse(default_world):
    w = default_world
    s = np.repeat(w.learnable_states, 9)
    o = np.tile(np.arange(9), w.n_learnable)
    s2 = w.outcome_next_state.ravel()
    np.testing.assert_array_equal(s2, s + OUTCOME_DELTAS[o, 0] * w.width + OUTCOME_DELTAS[o, 1])
    np.testing.assert_array_equal(w.outcome_of(s, s2), o)


def test_outcome_of_rejects_non_neighbours(default_world):
    w = default_world
    s = 5 * 15 + 1  # column 1
    far = [s + 2, s - 2, s + 2 * 15, s - 15 - 2, s + 14 - 1]  # s - 2 wraps to the row above
    assert (w.outcome_of(np.full(len(far), s), np.array(far)) == -1).all()
    assert w.outcome_of(np.array([s]), np.array([s + 16]))[0] == outcome_index(1, 1)
