"""orl figures on any store: each experiment's own world and observations, KL/value vs N."""

from __future__ import annotations

from helpers import ok


def _spec(tmp_path, name, world_line):
    f = tmp_path / f"{name}.toml"
    f.write_text(
        f'name = "{name}"\n{world_line}\nobs_dims = [2]\nns = [20, 40]\nruns = 2\n'
        'methods = ["Comp(1)", "Sim(fixed)", "Single task"]\nbase_seed = 5\n'
    )
    return f


def test_figures_of_a_users_store(tmp_path):
    store = tmp_path / "store"
    ok("run", _spec(tmp_path, "mine", 'world = "terrains-3"'), "--results", store, "-q")
    res = ok("figures", store, "--out", tmp_path / "figs")
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == [
        "mine_d2_kl_vs_n.png",
        "mine_d2_value_vs_n.png",
        "mine_observations.png",
        "mine_world.png",
    ]
    assert "Figures 1-2 (the paper's world) skipped" in res.stderr
    assert "fig3a_comp_reg skipped" in res.stderr


def test_paper_world_experiments_keep_figures_1_and_2(tmp_path):
    store = tmp_path / "store"
    ok("run", _spec(tmp_path, "p", 'layout = "default"'), "--results", store, "-q")
    ok("figures", store, "--out", tmp_path / "figs")
    names = {p.name for p in (tmp_path / "figs").iterdir()}
    assert {"fig1_world.png", "fig2_observations.png", "p_d2_kl_vs_n.png"} <= names
    assert "p_world.png" not in names  # the paper's world: Figure 1 shows it


def test_an_online_store_on_another_world_gets_no_paper_world(tmp_path):
    """Figures 1-2 draw the paper's world only for a store that uses it (issue: a FrozenLake-
    only online store drew the paper's world as fig1/fig2)."""
    spec = tmp_path / "fl.toml"
    spec.write_text(
        'kind = "online"\nname = "fl"\nworld = "frozenlake-8x8.toml"\nobs_dims = [2]\n'
        'runs = 1\nmethods = ["Comp(1)"]\nstrategies = ["greedy"]\nsteps = 200\n'
        "checkpoint_every = 100\nrefit_every = 100\nbase_seed = 1\n"
    )
    ok("run", spec, "--results", tmp_path / "s", "-q")
    res = ok("figures", tmp_path / "s", "--out", tmp_path / "f")
    names = {p.name for p in (tmp_path / "f").iterdir()}
    assert "fig1_world.png" not in names and "fig2_observations.png" not in names
    assert "Figures 1-2 (the paper's world) skipped" in res.stdout + res.stderr


def test_a_tabular_world_gets_its_curves_and_a_note_instead_of_its_world(tmp_path):
    """Taxi has states but no grid: orl figures of make beyond's store raised AttributeError
    drawing its world."""
    store = tmp_path / "store"
    spec = _spec(tmp_path, "taxi", 'world = "taxi-v4.json"')
    ok("run", spec, "--results", store, "--runs", 1, "-q")
    res = ok("figures", store, "--out", tmp_path / "figs")
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["taxi_d2_kl_vs_n.png", "taxi_d2_value_vs_n.png"]
    assert "taxi: its world and observations skipped (a tabular MDP, no grid)" in res.stderr
