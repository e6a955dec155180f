"""Shared small fixtures: the default world, a tiny corridor world, a small saved dataset."""

from __future__ import annotations

import pytest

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
