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
