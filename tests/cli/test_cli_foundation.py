"""The foundation commands through Typer's CliRunner: world show/random, data, eval."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import SMALL, ok, run

from orl_cli.datasets.dataset import load_dataset, sample_dataset, save_dataset
from orl_cli.datasets.modelfile import write_model
from orl_cli.planning.metrics import kl_divergence, optimal_value
from orl_cli.version import __version__
from orl_cli.world.layouts import random_layout, read_layout
from orl_cli.world.worlds import World


def _render(rows):
    return ["".join(f" {ch} " for ch in row) for row in rows]


# --- help and version ---------------------------------------------------------------------
@pytest.mark.parametrize("cmd", [["world", "show"], ["world", "random"], ["data"], ["eval"]])
def test_every_command_has_help_with_an_example(cmd):
    res = ok(*cmd, "--help")
    assert "Example: orl " + " ".join(cmd) in res.stdout


def test_version():
    assert ok("--version").stdout == f"orl {__version__}\n"


def test_cli_starts_without_the_heavy_libraries():
    """`orl --help` and `orl world show` must not pay for scikit-learn, SciPy's stats or
    pandas (about 2 s at start-up): the commands import what they need when they run."""
    code = (
        "import sys, orl_cli.cli, orl_cli.world.worlds\n"
        "heavy = [m for m in ('sklearn', 'scipy.stats', 'pandas') if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# --- world --------------------------------------------------------------------------------
def test_world_show_prints_map_and_optimal_value(default_world):
    res = ok("world", "show")
    lines = res.stdout.splitlines()
    assert lines[:15] == _render(default_world.layout)
    assert lines[-1] == (
        f"size 15x15, slippery fraction {default_world.slippery_fraction:.3f}, "
        f"gamma 0.99, optimal value {optimal_value(default_world):.4f}"
    )
    assert res.stderr == ""


def test_world_show_json(default_world):
    info = json.loads(ok("world", "show", "--json").stdout)
    assert info == {
        "name": "default",
        "height": 15,
        "width": 15,
        "slippery_fraction": pytest.approx(default_world.slippery_fraction),
        "n_learnable_states": default_world.n_learnable,
        "optimal_value": pytest.approx(optimal_value(default_world), abs=1e-12),
        "gamma": 0.99,
        "fingerprint": default_world.fingerprint,
        "layout": list(default_world.layout),
    }
    assert 0.7 < info["optimal_value"] < 0.9


def test_world_show_layout_file_and_dynamics_options(tmp_path):
    f = tmp_path / "small.txt"
    f.write_text("\n".join(SMALL) + "\n")
    info = json.loads(
        ok("world", "show", f, "--gamma", "0.9", "--fail-normal", "0.3", "--json").stdout
    )
    assert info["layout"] == list(SMALL)
    expected = optimal_value(World(SMALL, gamma=0.9, fail_normal=0.3))
    assert info["optimal_value"] == pytest.approx(expected, abs=1e-12)
    assert info["optimal_value"] != pytest.approx(optimal_value(World(SMALL)), abs=1e-3)


def test_world_show_random_layout():
    info = json.loads(
        ok("world", "show", "--random-size", "7", "--layout-seed", "2", "--json").stdout
    )
    assert info["layout"] == list(random_layout(7, 2))
    assert (info["height"], info["width"]) == (7, 7)


def test_world_random_prints_and_writes_layout(tmp_path):
    res = ok("world", "random", "--size", "9", "--seed", "4", "--slippery-fraction", "0.2")
    assert res.stdout == "\n".join(random_layout(9, 4, 0.2)) + "\n"
    f = tmp_path / "r.txt"
    res = ok("world", "random", "--size", "9", "--seed", "4", "--out", f)
    assert res.stdout == "" and f"wrote {f}" in res.stderr
    assert read_layout(f) == random_layout(9, 4)


def test_a_long_path_is_printed_on_one_line(tmp_path):
    """A message naming a path longer than the console is one line: copied from the terminal
    or read by a script, the path is whole (rich would break it at 80 columns)."""
    f = tmp_path / ("deep-" * 30) / "layout.txt"
    f.parent.mkdir()
    res = ok("world", "random", "--size", "9", "--seed", "4", "--out", f)
    assert len(str(f)) > 120 and res.stderr == f"wrote {f}\n"
    res = run("fit", tmp_path / ("missing-" * 20), "--method", "Comp(1)", "--out", tmp_path / "m")
    assert res.exit_code == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr


# --- data and eval ------------------------------------------------------------------------
def test_data_then_eval_true_model(tmp_path, default_world):
    d = tmp_path / "d"
    res = ok("data", "--out", d, "-n", "100", "--seed", "3")
    assert "wrote 100 transitions, 168 regions (2-D gaussian)" in res.stderr
    ds, ref = load_dataset(d), sample_dataset(default_world, 100, 3)
    np.testing.assert_array_equal(ds.next_states, ref.next_states)
    np.testing.assert_array_equal(ds.observations, ref.observations)
    opt = optimal_value(default_world)
    for planner in ("policy-iteration", "value-iteration"):
        info = json.loads(ok("eval", d, "--model", "true", "--planner", planner, "--json").stdout)
        assert info["model"] == "true"
        assert info["kl"] == 0.0
        assert info["value"] == pytest.approx(info["optimal_value"], abs=1e-9)
        assert info["optimal_value"] == pytest.approx(opt, abs=1e-9)
    text = ok("eval", d).stdout
    assert text == f"model true: KL 0.0000, value {opt:.4f} (optimal {opt:.4f})\n"


def test_data_options_reach_the_dataset(tmp_path):
    d = tmp_path / "d"
    ok(
        "data",
        "--out",
        d,
        "--random-size",
        "7",
        "--layout-seed",
        "5",
        "--obs-kind",
        "discrete",
        "--obs-dim",
        "4",
        "-n",
        "12",
        "--gamma",
        "0.9",
        "--fail-slippery",
        "0.6",
    )
    ds = load_dataset(d)
    assert ds.world == World(random_layout(7, 5), gamma=0.9, fail_slippery=0.6)
    assert ds.n == 12
    assert ds.observations.shape == (ds.world.n_learnable, 4)
    assert ds.observations.dtype == np.int64


def test_eval_model_file(tmp_path, saved_dataset):
    ds, d = saved_dataset
    w = ds.world
    probs = np.random.default_rng(1).dirichlet(np.ones(9), size=(w.n_learnable, 4))
    m = tmp_path / "m.parquet"
    write_model(m, w, probs, "Single task", {"lambda": 0.25})
    info = json.loads(ok("eval", d, "--model", m, "--json").stdout)
    assert info["method"] == "Single task" and info["params"] == {"lambda": 0.25}
    assert info["kl"] == pytest.approx(kl_divergence(w.true_outcome_probs, probs))
    assert info["value"] < info["optimal_value"]


# --- user errors: exit 2, one line on stderr, no traceback --------------------------------
def _bad_layout(tmp_path):
    f = tmp_path / "bad.txt"
    f.write_text("#####\n#S.G#\n###\n")
    return f


def _binary_layout(tmp_path):
    f = tmp_path / "bin.txt"
    f.write_bytes(bytes(range(256)))
    return f


def _corrupt_dataset(tmp_path):
    ds = sample_dataset(World(SMALL), 10, 0)
    d = save_dataset(ds, tmp_path / "corrupt")
    (d / "transitions.parquet").write_bytes(b"not parquet")
    return d


BAD_INPUTS = {
    "missing dataset dir": (lambda t: ["eval", t / "missing"], "dataset directory"),
    "bad layout file": (lambda t: ["world", "show", _bad_layout(t)], "bad.txt: row 3"),
    "binary layout file": (lambda t: ["world", "show", _binary_layout(t)], "bin.txt"),
    "missing layout file": (
        lambda t: ["data", "--out", t / "d", "--layout", t / "no.txt"],
        "cannot read layout file",
    ),
    "negative n": (lambda t: ["data", "--out", t / "d", "-n", "-5"], "non-negative"),
    "unknown obs kind": (
        lambda t: ["data", "--out", t / "d", "--obs-kind", "camera"],
        "unknown observation kind 'camera'",
    ),
    "layout and random size": (
        lambda t: ["data", "--out", t / "d", "--layout", _bad_layout(t), "--random-size", "7"],
        "either a world file or --random-size",
    ),
    "random size too small": (lambda t: ["world", "random", "--size", "3"], "too small"),
    "gamma out of range": (lambda t: ["world", "show", "--gamma", "1.5"], "gamma"),
    "unknown planner": (
        lambda t: ["eval", _corrupt_dataset(t), "--planner", "astar"],
        "unknown planner 'astar'",
    ),
    "corrupt dataset": (lambda t: ["eval", _corrupt_dataset(t)], "not a readable Parquet"),
    "missing model file": (
        lambda t: [
            "eval",
            save_dataset(sample_dataset(World(SMALL), 5, 0), t / "ok"),
            "--model",
            t / "nomodel.parquet",
        ],
        "nomodel.parquet: file not found",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_is_a_one_line_user_error(tmp_path, case):
    make_args, fragment = BAD_INPUTS[case]
    res = run(*make_args(tmp_path))
    assert res.exit_code == 2, (res.stdout, res.stderr, res.exception)
    assert isinstance(res.exception, SystemExit)  # not an uncaught library exception
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert fragment in lines[0]
    assert "Traceback" not in res.output
    assert not (tmp_path / "d").exists()  # nothing written on error


def test_error_message_with_brackets_in_path(tmp_path):
    res = run("eval", tmp_path / "runs[/bold]")
    assert res.exit_code == 2
    assert "runs[/bold]" in res.stderr
