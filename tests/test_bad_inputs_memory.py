"""Memory estimated on the newer paths (issue 22, class 7): ``orl learn`` (its steps, its
observation dimension, its refits), ``orl data --from-gym``, ``orl export`` (whatever
``--max-bytes`` says), online specs and terrain worlds are checked before anything is
allocated or written: exit 2, one ``error:`` line naming the limit, no traceback, nothing
written. Accepted sizes still run."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_bad_inputs import _spec, check_clean_error, runner

from orl_cli.cli.app import app
from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.online.agent import AgentConfig, make_agent
from orl_cli.utils.limits import MEMORY_ENV
from orl_cli.world.files import load_world
from orl_cli.world.layouts import random_layout
from orl_cli.world.worlds import World

LIMIT = "2G"  # the same limit on every machine (ORL_MEMORY_LIMIT)


def _learn(*args):
    return lambda t: ["learn", "-q", "--out", t / "out" / "run.parquet", *args]


def _gym(*args):
    pytest.importorskip("gymnasium")
    return lambda t: ["data", "--from-gym", "FrozenLake-v1", "--out", t / "out", *args]


def _big_dataset(tmp):
    """A 100x100 world (9 604 states: a dense export of 2.9 GB) with 10 transitions."""
    world = World(random_layout(100, 0))
    return save_dataset(sample_dataset(world, 10, 0), tmp / "in" / "big")


def _export(*args, to="npz"):
    return lambda t: [
        "export", _big_dataset(t), "--to", to, "--out", t / "out.npz", *args
    ]  # fmt: skip


ONLINE = """kind = "online"
name = "huge"
layout = "default"
obs_dims = [2]
runs = 1
methods = ["Comp(CV)"]
strategies = ["optimistic"]
steps = {steps}
refit_every = 100
checkpoint_every = 100
base_seed = 1
"""

CASES = {
    "learn --steps 1e12": _learn("--steps", 10**12),
    "learn --steps 1e12, the true model": _learn("--steps", 10**12, "-m", "true"),
    "learn --steps 1e9 (Single task)": _learn("--steps", 10**9, "-m", "Single task"),
    "learn --obs-dim 1e8": _learn("--obs-dim", 10**8, "--steps", 100),
    "learn --obs-dim 1e8, the true model": _learn("--obs-dim", 10**8, "-m", "true"),
    "learn --obs-dim 1e6, discrete": _learn("--obs-dim", 10**6, "--obs-kind", "discrete"),
    "learn Comp(CV) on 1e7 steps": _learn("--steps", 10**7, "-m", "Comp(CV)"),
    "data --from-gym -n 1e12": _gym("-n", 10**12),
    "data --from-gym -n 1e9": _gym("-n", 10**9),
    "data --from-gym --obs-dim 1e9": _gym("-n", 10, "--obs-dim", 10**9),
    "export --max-bytes 1P": _export("--max-bytes", 2**50),
    "export --max-bytes 235 GiB": _export("--max-bytes", 235 * 2**30),
    "export (default --max-bytes)": _export(),
    "export --to quantecon --max-bytes 1T": _export("--max-bytes", 2**40, to="quantecon"),
    "online spec steps = 1e12": lambda t: [
        "run",
        _spec(t, ONLINE.format(steps=10**12)),
        "--results",
        t / "s",
        "-q",
    ],  # fmt: skip
}


@pytest.mark.parametrize("case", list(CASES))
def test_class7_requests_too_big_for_memory_are_refused_first(tmp_path, monkeypatch, case):
    monkeypatch.setenv(MEMORY_ENV, LIMIT)
    line = check_clean_error(tmp_path, CASES[case](tmp_path))
    assert "memory" in line and MEMORY_ENV in line and "2.0 GB" in line, line


@pytest.mark.parametrize(
    "case", ["learn --steps 1e12", "data --from-gym -n 1e12", "learn --obs-dim 1e8"]
)
def test_class7_beyond_any_machine_is_refused_without_a_limit_set(tmp_path, monkeypatch, case):
    """Against the memory actually available (no ORL_MEMORY_LIMIT): 10^12 steps or
    transitions need terabytes anywhere."""
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    line = check_clean_error(tmp_path, CASES[case](tmp_path))
    assert "80% of the memory available" in line, line


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(exponent=st.integers(10, 18), method=st.sampled_from(["true", "Single task", "Sim(CV)"]))
def test_class7_any_budget_beyond_memory_is_refused_by_the_agent(monkeypatch, exponent, method):
    """The library refuses before allocating (make_agent), whatever the caller: the agent's
    arrays are 33 bytes a step at least, so 10^10 steps or more exceed 2 GB."""
    monkeypatch.setenv(MEMORY_ENV, LIMIT)
    config = AgentConfig(method=method, steps=10**exponent)
    with pytest.raises(OrlError, match="an agent of .* steps .* needs about .* ORL_MEMORY_LIMIT"):
        make_agent(load_world(), config, 0)


def test_class7_accepted_sizes_still_run(tmp_path, monkeypatch):
    """Under the same limit, ordinary requests pass the checks and write their results."""
    monkeypatch.setenv(MEMORY_ENV, LIMIT)
    out = tmp_path / "run.parquet"
    res = runner.invoke(app, ["learn", "-q", "--steps", "300", "-m", "Single task", "--out", out])
    assert res.exit_code == 0, res.output
    assert out.is_file()
    ds = save_dataset(sample_dataset(load_world(), 50, 0), tmp_path / "d")
    res = runner.invoke(
        app,
        [
            "export",
            str(ds),
            "--to",
            "npz",
            "--out",
            str(tmp_path / "x.npz"),
            "--max-bytes",
            str(2**40),
        ],
    )  # the default world's 0.9 MB array: --max-bytes above memory is no refusal by itself
    assert res.exit_code == 0, res.output
    assert (tmp_path / "x.npz").is_file()
    pytest.importorskip("gymnasium")
    gym = ["data", "--from-gym", "FrozenLake-v1", "-n", "500", "--out", str(tmp_path / "g")]
    res = runner.invoke(app, gym)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "g" / "transitions.parquet").is_file()


def test_class7_the_documented_world_estimate_is_this_codes(tmp_path, monkeypatch):
    """docs/limits.md quotes the refusal of a 100000x100000 random world: the same size."""
    from pathlib import Path

    monkeypatch.setenv(MEMORY_ENV, LIMIT)
    line = check_clean_error(tmp_path, ["world", "show", "--random-size", "100000"])
    size = line.split("needs about ")[1].split(" of memory")[0]
    doc = (Path(__file__).parents[1] / "docs" / "limits.md").read_text()
    assert f"(100000x100000 cells) needs about {size} of memory" in " ".join(doc.split())


def _terrain_world(path, k: int):
    """terrains-3's terrains on a k x k map: grass, ice and mud bands, S bottom-left, G top."""
    import re
    from importlib.resources import files

    rows = ["#" * k]
    for r in range(1, k - 1):
        fill = ".~m"[(r // 7) % 3] if r % 7 == 3 else "."
        rows.append("#" + fill * (k - 2) + "#")
    rows.append("#" * k)
    rows[1] = "#" + "." * (k - 3) + "G#"
    rows[k - 2] = "#S" + "." * (k - 3) + "#"
    src = (files("orl_cli") / "data" / "worlds" / "terrains-3.toml").read_text()
    src = re.sub(
        r'layout = """.*?"""', 'layout = """\n' + "\n".join(rows) + '\n"""', src, flags=re.S
    )
    path.write_text(src)
    return path


def _under_ulimit(gb: float):
    import resource

    def limit():
        b = int(gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (b, b))

    return limit


def test_class7_a_1400x1400_terrain_world_is_refused_under_7_gb(tmp_path):
    """The issue's case: a 1400x1400 terrain world passed the check (2 kB a state priced,
    where the exact solve maps 3.3 kB of address space) and broke SuperLU under ``ulimit -v``;
    now refused before the file is read, the limit in the message."""
    import os
    import subprocess
    import sys

    (tmp_path / "in").mkdir()
    world = _terrain_world(tmp_path / "in" / "big.toml", 1400)
    env = {k: v for k, v in os.environ.items() if k != MEMORY_ENV}
    before = sorted(tmp_path.rglob("*"))
    res = subprocess.run(
        [sys.executable, "-m", "orl_cli", "world", "show", str(world)],
        capture_output=True,
        text=True,
        env=env,
        preexec_fn=_under_ulimit(7),
        timeout=300,
    )
    lines = res.stderr.splitlines()
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "needs about" in lines[0] and "80% of the memory available" in lines[0], lines[0]
    assert res.stdout == "" and sorted(tmp_path.rglob("*")) == before


def test_class7_superlu_out_of_memory_is_one_line_with_the_limit(tmp_path, monkeypatch):
    """Should an exact solve still run out of memory (SuperLU's gstrf fails with SystemError,
    its allocations and the small worlds' banded LU with MemoryError), the command ends in
    one line naming the limit."""
    import scipy.sparse.linalg as sla

    def broken(*args, **kwargs):
        raise SystemError("gstrf was called with invalid arguments")

    def no_room(*args, **kwargs):
        raise MemoryError("Unable to allocate 52.5 KiB for an array")

    from collections import OrderedDict

    from orl_cli.planning import metrics, solve

    monkeypatch.setattr(sla, "splu", broken)
    monkeypatch.setattr(sla, "spsolve", broken)
    monkeypatch.setattr(solve, "solve_banded", no_room)
    # plans and optima are kept by content: one made by an earlier test in this process needs
    # no solve
    monkeypatch.setattr(metrics, "_plans", OrderedDict())
    monkeypatch.setattr(metrics, "_optima", OrderedDict())
    monkeypatch.setenv(MEMORY_ENV, LIMIT)
    for args, why in (
        (["world", "show"], "banded LU: MemoryError Unable to allocate"),
        (["world", "show", "--random-size", "40"], "SuperLU: SystemError gstrf"),
    ):
        line = check_clean_error(tmp_path, args, "ran out of memory")
        assert why in line and "2.0 GB" in line, line


def test_class7_a_step_of_minutes_says_so_where_no_spinner_shows():
    """1000x1000 planned > 500 s without a word in a log: from NOTICE_STATES states one line
    comes first where the terminal's spinner cannot show; smaller worlds print nothing."""
    import io
    from types import SimpleNamespace

    from rich.console import Console
    from rich.progress import Progress

    from orl_cli.cli.io import BUSY_STATES, NOTICE_STATES, busy

    def log():
        return Console(file=io.StringIO(), force_terminal=False, width=200)

    huge, big = SimpleNamespace(n_states=998_004), SimpleNamespace(n_states=BUSY_STATES)
    assert huge.n_states >= NOTICE_STATES > big.n_states
    console = log()
    with busy(console, huge, "planning the optimal policy"):
        pass
    lines = console.file.getvalue().splitlines()
    assert lines == [
        "planning the optimal policy (998,004 states): a large world, this can take many minutes"
    ]
    console = log()
    with busy(console, big, "planning the optimal policy"):
        pass
    assert console.file.getvalue() == ""
    tty = Console(file=io.StringIO(), force_terminal=True)
    assert isinstance(busy(tty, huge, "planning"), Progress)  # the spinner instead
