"""The policy figure (`orl plan --png`): the model's value of its plan beside the plan's true
value, from the planning module's exact evaluation; terrains and holes marked; the truth's
absence said."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from helpers import SMALL, ok, run

from orl_cli.errors import OrlError
from orl_cli.figures.policy import draw_policy, policy_figure, policy_panels
from orl_cli.planning.metrics import model_value, optimal_value, policy_value
from orl_cli.planning.policy import plan_policy
from orl_cli.planning.solve import evaluate_policy, sparse_model
from orl_cli.world.files import load_world
from orl_cli.world.worlds import World

PNG = b"\x89PNG\r\n\x1a\n"
WORLDS = Path(__file__).resolve().parents[2] / "orl_cli" / "data" / "worlds"


@pytest.fixture(scope="module")
def wrong_model():
    """SMALL's world and a model of it that believes its slippery cells hardly slip: the
    plan crosses them, and its true value falls short of what the model promises."""
    w = World(SMALL)
    return w, World(SMALL, fail_slippery=0.05).true_outcome_probs


def _cells(grid, world):
    return grid.reshape(-1)[world.learnable_states]


def test_panels_are_the_exact_values_of_the_planning_module(wrong_model):
    w, model = wrong_model
    policy = plan_policy(w, model)
    p = policy_panels(w, policy, truth=w.true_outcome_probs)
    on_model = evaluate_policy(sparse_model(w, model), policy.actions)
    on_truth = evaluate_policy(sparse_model(w, w.true_outcome_probs), policy.actions)
    np.testing.assert_allclose(_cells(p.model, w), on_model, rtol=1e-12)
    np.testing.assert_allclose(_cells(p.truth, w), on_truth, rtol=1e-12)
    # from S: what orl eval reports, the value under the model and on the truth
    assert p.model_start == pytest.approx(model_value(w, model), rel=1e-12)
    assert p.true_start == pytest.approx(policy_value(w, model), rel=1e-12)
    assert p.optimal == pytest.approx(optimal_value(w), rel=1e-12)
    assert p.true_start < p.model_start - 0.01  # the panels differ: the test means something
    idle = w.learnable_index.reshape(p.model.shape) < 0
    assert np.isnan(p.model[idle]).all() and np.isnan(p.truth[idle]).all()
    assert not np.isnan(p.truth[~idle]).any()


def test_the_truth_evaluates_the_plan_the_model_made(wrong_model):
    # the truth's own plan is optimal: its two panels are the same, at the optimum
    w, _ = wrong_model
    p = policy_panels(w, plan_policy(w, w.true_outcome_probs), truth=w.true_outcome_probs)
    np.testing.assert_allclose(p.truth, p.model, rtol=1e-12)
    assert p.true_start == pytest.approx(p.optimal, rel=1e-12)


def test_slippery_cells_and_terrains_are_marked(wrong_model, terrain_world):
    w, model = wrong_model
    p = policy_panels(w, plan_policy(w, model))
    np.testing.assert_array_equal(p.marked.reshape(-1), w.slippery)
    assert w.terrain_set[p.plain].name == "normal"
    t = terrain_world
    p = policy_panels(t, plan_policy(t, t.true_outcome_probs))
    np.testing.assert_array_equal(p.marked.reshape(-1), np.isin(t.cells, ["~", "m"]))
    assert t.terrain_set[p.plain].name == "grass"  # S is marked by its letter, not a corner
    fig = policy_figure(t, plan_policy(t, t.true_outcome_probs))
    legend = [x.get_text() for x in fig.legends[0].get_texts()]
    assert any(x.startswith("ice (") and x.endswith("the corner mark") for x in legend)
    assert any(x.startswith("grass (") and x.endswith("the unmarked cells") for x in legend)
    assert any(x.startswith("cliff (reward -10") for x in legend)
    assert not any(x.startswith("start") for x in legend)


def test_holes_are_labelled_and_the_edge_ring_is_not():
    # FrozenLake-like: holes inside, the goal on the border (most of the ring is ice)
    from orl_cli.world.terrains import Terrain, fail_to_stay

    terrains = (
        Terrain("frozen", "F", moves=fail_to_stay(0.1)),
        Terrain("start", "S", start=True, moves=fail_to_stay(0.1)),
        Terrain("hole", "H", terminal=True, colour="#27408b"),
        Terrain("goal", "G", terminal=True, reward=1.0),
    )
    w = World(("SFFF", "FHFH", "FFFH", "HFFG"), terrains=terrains)
    fig = policy_figure(w, plan_policy(w, w.true_outcome_probs))
    texts = fig.axes[0].texts
    assert [x.get_text() for x in texts] == ["H", "H", "H", "H", "G", "S"]
    assert texts[0].get_color() == "white" and texts[4].get_color() == "black"


def test_without_a_truth_one_panel_and_the_title_says_so(wrong_model):
    w, model = wrong_model
    policy = plan_policy(w, model)
    p = policy_panels(w, policy)
    assert p.truth is None and p.true_start is None and p.optimal is None
    fig = policy_figure(w, policy, "planned on M")
    assert len([ax for ax in fig.axes if ax.images]) == 1
    assert "no true model known" in fig.get_suptitle()
    fig = policy_figure(w, policy, "planned on M", truth=w.true_outcome_probs)
    assert len([ax for ax in fig.axes if ax.images]) == 2
    assert "no true model" not in fig.get_suptitle()
    # one colour scale for both panels
    (a, b) = [ax.images[-1] for ax in fig.axes if ax.images]
    assert a.norm.vmin == b.norm.vmin and a.norm.vmax == b.norm.vmax


def test_the_png_is_written(wrong_model, tmp_path):
    w, model = wrong_model
    path = draw_policy(tmp_path / "p.png", w, plan_policy(w, model), truth=w.true_outcome_probs)
    assert path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_plan_png_draws_the_truth_beside_the_model(tmp_path, saved_dataset):
    _, d = saved_dataset
    model = tmp_path / "m.parquet"
    ok("fit", d, "--method", "Single task", "--out", model)
    both, one = tmp_path / "both.png", tmp_path / "one.png"
    ok("plan", d, "--model", model, "--out", tmp_path / "p.parquet", "--png", both)
    ok(
        "plan",
        d,
        "--model",
        model,
        "--out",
        tmp_path / "q.parquet",
        "--png",
        one,
        "--truth",
        "none",
    )
    # two panels where the truth is known, one without it (--truth none)
    assert matplotlib.image.imread(both).shape[1] > 1.5 * matplotlib.image.imread(one).shape[1]


def test_a_world_without_a_grid_is_refused_before_any_work(tmp_path):
    taxi = WORLDS / "taxi-v4.json"
    ok("data", "--world", taxi, "--out", tmp_path / "t", "-n", 30)
    res = run("plan", tmp_path / "t", "--out", tmp_path / "p.parquet", "--png", tmp_path / "p.png")
    assert res.exit_code == 2 and "is a tabular MDP without one: leave out --png" in res.stderr
    assert not (tmp_path / "p.parquet").exists() and not (tmp_path / "p.png").exists()
    with pytest.raises(OrlError, match="tabular MDP"):
        policy_panels(load_world(taxi), None)
