"""Shared small fixtures: the default world, a tiny corridor world, a small saved dataset."""

from __future__ import annotations

import os

import pytest
from typer.testing import CliRunner

from orl_cli import datasets
from orl_cli.cli import app
from orl_cli.datasets import sample_dataset, save_dataset
from orl_cli.worlds import World, load_world

# 3x5 corridor: S . G in one interior row; the analytic optimal value is known (test_planning).
CORRIDOR = ("#####", "#S.G#", "#####")

# A small valid world with every cell kind: S bottom-left, G top-right, two slippery cells.
SMALL = (
    "######",
    "#...G#",
    "#.~~.#",
    "#S...#",
    "######",
)


@pytest.fixture(scope="session")
def default_world() -> World:
    return load_world()


@pytest.fixture(scope="session")
def small_world() -> World:
    return World(SMALL)


@pytest.fixture(scope="session")
def corridor_world() -> World:
    return World(CORRIDOR)


@pytest.fixture
def saved_dataset(tmp_path, default_world):
    """A 60-transition 2-D dataset of the default world written with save_dataset."""
    ds = sample_dataset(default_world, 60, seed=11)
    return ds, save_dataset(ds, tmp_path / "ds")


@pytest.fixture
def umask_027():
    """A known umask (0o027, so 0o640 files), whatever the test environment's is."""
    forget = getattr(datasets, "_umask", None)  # orl reads the umask once: forget it
    forget = forget.cache_clear if forget else lambda: None
    old = os.umask(0o027)
    forget()
    yield 0o666 & ~0o027
    os.umask(old)
    forget()


runner = CliRunner()  # click >= 8.2: result.stdout and result.stderr are kept apart


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def ok(*args):
    res = run(*args)
    assert res.exit_code == 0, (res.stdout, res.stderr, res.exception)
    return res


def stop_after(k: int):
    """A sweep's ``on_task`` that raises KeyboardInterrupt (Ctrl-C) at the k-th task."""
    seen = []

    def on_task(key):
        seen.append(key)
        if len(seen) == k:
            raise KeyboardInterrupt

    return on_task


# A small terrain world: ice slides sideways, mud holds, a wall bounces, a cliff teleports to S.
TINY_TERRAINS = '''schema_version = 2
name = "tiny-terrains"
gamma = 0.95
layout = """
#######
#..~~G#
#.%mm.#
#S..cc#
#######
"""
[terrains.grass]
char = "."
moves = { forward = 0.85, stay = 0.15 }
observation = { mean = [1.0, 1.0], std = 0.5 }
[terrains.ice]
char = "~"
moves = { forward = 0.4, left = 0.3, right = 0.3 }
observation = { mean = [4.0, 1.0], std = 0.5 }
[terrains.mud]
char = "m"
moves = { forward = 0.25, stay = 0.75 }
observation = { mean = [1.0, 4.0], std = 0.5 }
[terrains.start]
char = "S"
like = "grass"
start = true
[terrains.wall]
char = "%"
blocking = true
[terrains.cliff]
char = "c"
teleport = "S"
reward = -10.0
[terrains.edge]
char = "#"
terminal = true
reward = -1.0
[terrains.goal]
char = "G"
terminal = true
reward = 1.0
'''


@pytest.fixture(scope="session")
def terrain_world(tmp_path_factory) -> World:
    path = tmp_path_factory.mktemp("worlds") / "tiny-terrains.toml"
    path.write_text(TINY_TERRAINS)
    return load_world(path)
