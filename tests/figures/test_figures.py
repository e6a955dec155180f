"""Figures 1-3: files written (PNG/PDF magic bytes), curve data, skipped figures, CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers import SMALL
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_sweep
from orl_cli.figures.paper import curve_data, make_figures, sweep_figure
from orl_cli.store.results import ResultStore
from orl_cli.world.worlds import World

PNG = b"\x89PNG\r\n\x1a\n"
runner = CliRunner()

FIG3A = """
name = "fig3a"
obs_dims = [2]
ns = [30, 60]
runs = 2
methods = ["Comp(M=2, reg=0.01)", "Comp(2)", "Comp(M=2, reg=1)"]
metrics = ["kl"]
base_seed = 3
"""
FIG3B = """
name = "fig3b"
obs_dims = [2]
ns = [30, 60]
runs = 2
methods = ["Sim(sigma=0.5)", "Sim(sigma=2.5)", "Sim(sigma=6)"]
metrics = ["kl"]
base_seed = 3
"""


@pytest.fixture(scope="module")
def fig_store(tmp_path_factory):
    d = tmp_path_factory.mktemp("figstore")
    for name, text in (("fig3a", FIG3A), ("fig3b", FIG3B)):
        (d / f"{name}.toml").write_text(text)
        run_sweep(load_spec(d / f"{name}.toml"), ResultStore(d / "results"))
    return d / "results"


def test_all_four_figures_from_a_store(fig_store, tmp_path):
    rep = make_figures(fig_store, tmp_path / "figs")
    names = [p.name for p in rep.written]
    assert names == [
        "fig1_world.png",
        "fig2_observations.png",
        "fig3a_comp_reg.png",
        "fig3b_sim_sigma.png",
    ]
    for p in rep.written:
        data = p.read_bytes()
        assert len(data) > 5000 and data.startswith(PNG)
    assert rep.notes == []
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == sorted(names)  # no temp files


def test_figures_1_2_need_no_store_skip_3_with_a_note_and_are_deterministic(tmp_path):
    a = make_figures(None, tmp_path / "a", world=World(SMALL), seed=4)
    assert [p.name for p in a.written] == ["fig1_world.png", "fig2_observations.png"]
    assert all(p.read_bytes().startswith(PNG) for p in a.written)
    assert len(a.notes) == 2 and all("skipped" in n for n in a.notes)
    assert "orl run fig3a" in a.notes[0] and "orl run fig3b" in a.notes[1]
    b = make_figures(None, tmp_path / "b", world=World(SMALL), seed=4)
    for pa, pb in zip(a.written, b.written, strict=True):
        assert pa.read_bytes() == pb.read_bytes()


def test_curve_data_uses_params_then_the_label():
    df = pd.DataFrame(
        {
            "n": [100, 100, 100, 100, 200],
            "method": ["Comp(2)", "Comp(2)", "Comp(M=2, reg=10)", "Single task", "Comp(2)"],
            "params": ['{"M": 2, "reg": 0.001}', "{}", '{"M": 2, "reg": 10.0}', "{}", None],
            "kl": [0.1, 0.3, 0.5, 1.6, 0.05],
        }
    )
    g = curve_data(df, "reg")
    assert g[["n", "x"]].values.tolist() == [[100, 0.001], [100, 10.0], [200, 0.001]]
    row = g.iloc[0]
    assert row["mean"] == pytest.approx(0.2) and row["std"] == pytest.approx(
        np.std([0.1, 0.3], ddof=1)
    )
    assert list(g["count"]) == [2, 1, 1]


def test_fig3_experiment_rows_from_the_store(fig_store):
    df = ResultStore(fig_store).read("fig3a")
    g = curve_data(df, "reg")
    assert sorted(g["x"].unique()) == [0.001, 0.01, 1.0]
    assert set(g["count"]) == {2}


def test_bad_figure_inputs(tmp_path):
    with pytest.raises(OrlError, match="unknown figure format"):
        make_figures(None, tmp_path, fmt="svg")
    with pytest.raises(OrlError, match="not found"):
        make_figures(tmp_path / "missing", tmp_path / "out")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_cli_figures(fig_store, tmp_path):
    res = invoke("figures", fig_store, "--out", tmp_path / "f", "--format", "pdf")
    assert res.exit_code == 0, res.stderr
    assert res.stdout.count("wrote ") == 4
    assert (tmp_path / "f" / "fig3b_sim_sigma.pdf").read_bytes().startswith(b"%PDF")
    res = invoke("figures", "--help")
    assert res.exit_code == 0 and "Example: orl figures" in res.stdout


def test_cli_figures_empty_store_skips_figure_3(tmp_path):
    (tmp_path / "store").mkdir()
    res = invoke("figures", tmp_path / "store", "--out", tmp_path / "f")
    assert res.exit_code == 0, res.stderr
    assert res.stdout.count("wrote ") == 2 and res.stderr.count("skipped") == 2


@pytest.mark.parametrize(
    "args, match",
    [
        (["--format", "svg"], "unknown figure format 'svg'"),
        (["--store", "missing"], "not found"),
    ],
)
def test_cli_figures_bad_inputs(tmp_path, args, match):
    store = tmp_path
    if args[0] == "--store":
        store, args = tmp_path / args[1], []
    res = invoke("figures", store, "--out", tmp_path / "f", *args)
    assert res.exit_code == 2
    assert res.stderr.count("\n") == 1 and match in res.stderr


@pytest.mark.parametrize("dim", [2, 10])
def test_sweep_figure_title_names_the_observation_dimension(dim):
    df = pd.DataFrame(
        {
            "n": [100, 100],
            "obs_dim": [dim, dim],
            "method": ["Comp(M=2, reg=0.1)", "Comp(M=2, reg=1)"],
            "params": ['{"M": 2, "reg": 0.1}', '{"M": 2, "reg": 1.0}'],
            "kl": [0.2, 0.1],
        }
    )
    fig = sweep_figure(df, "reg", log_x=True, title="Figure 3(a)", xlabel="reg")
    assert f"\n{dim}-D observations, mean ± std over 1 run" in fig.axes[0].get_title()


def test_the_band_is_the_t_quantile_of_scipy_stats():
    """``mean_band`` takes its quantile from scipy.special (scipy.stats costs about 0.7 s to
    import): the same numbers as ``scipy.stats.t.ppf``, to the bit."""
    from scipy import stats

    from orl_cli.figures.common import mean_band

    count = np.array([0, 1, 2, 3, 5, 10, 20, 50, 51, 200, 1000])
    std = np.linspace(0.0, 2.0, len(count))
    ok = count >= 2
    t = stats.t.ppf(0.975, np.where(ok, count - 1, 1))
    want = np.where(ok, t * std / np.sqrt(np.where(ok, count, 1)), 0.0)
    assert mean_band(std, count).tobytes() == want.tobytes()
    t90 = stats.t.ppf(0.95, np.where(ok, count - 1, 1))
    want90 = np.where(ok, t90 * std / np.sqrt(np.where(ok, count, 1)), 0.0)
    assert mean_band(std, count, level=0.9).tobytes() == want90.tobytes()


def test_figures_of_an_offline_store_do_not_load_scipy_stats(fig_store, tmp_path):
    """Nothing of the online report (and so of scipy.stats) is imported for a store without
    online rows (issue 21: about 0.7 s of each ``orl figures``)."""
    import subprocess
    import sys

    code = (
        "import sys; from orl_cli.figures.paper import make_figures; "
        f"make_figures({str(fig_store)!r}, {str(tmp_path / 'figs')!r}); "
        "print(sorted(m for m in sys.modules if m.startswith(('scipy.stats', 'orl_cli.online'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
