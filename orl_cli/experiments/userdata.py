"""A user's own dataset directory as an experiment's data: read once per process, resampled per
task (``bootstrap``), its content hashed into the spec's fingerprint."""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np

from orl_cli.datasets.dataset import Dataset, load_dataset
from orl_cli.datasets.truth import check_support, resolve_truth
from orl_cli.errors import OrlError


@functools.cache
def user_data(directory: str):
    """(dataset, truth, content hash) of a dataset directory, read once per process."""
    ds = load_dataset(directory)
    truth, where = resolve_truth(directory, ds.world, None)
    check_support(ds, truth, f"its truth ({where})")
    h = hashlib.sha256()
    for f in sorted(Path(directory).iterdir()):
        if f.is_file() and f.suffix in (".parquet", ".json"):
            h.update(f.name.encode() + b"\0" + f.read_bytes())
    return ds, truth, h.hexdigest()[:16]


def bootstrap(base: Dataset, n: int, rng: np.random.Generator) -> Dataset:
    """n transitions of ``base`` drawn with replacement (its observations and regions kept)."""
    if base.n == 0:
        raise OrlError("the dataset has no transitions to resample")
    idx = rng.integers(0, base.n, size=n)
    rewards = None if base.rewards is None else base.rewards[idx]
    return Dataset(
        base.world,
        base.states[idx],
        base.actions[idx],
        base.next_states[idx],
        base.observations,
        base.regions,
        rewards,
    )
