"""Shared small fixtures: the default world, a tiny corridor world, a small saved dataset."""

from __future__ import annotations

import os

import pytest
from helpers import CORRIDOR, SMALL, TINY_TERRAINS

from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.utils.atomic import umask
from orl_cli.world.files import load_world
from orl_cli.world.worlds import World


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
    forget = umask.cache_clear  # orl reads the umask once: forget it
    old = os.umask(0o027)
    forget()
    yield 0o666 & ~0o027
    os.umask(old)
    forget()


@pytest.fixture(scope="session")
def terrain_world(tmp_path_factory) -> World:
    path = tmp_path_factory.mktemp("worlds") / "tiny-terrains.toml"
    path.write_text(TINY_TERRAINS)
    return load_world(path)
