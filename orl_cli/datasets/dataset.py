"""Transition datasets with their world, observations and region map (files: docs/formats.md).

A dataset directory holds ``world.json``, ``transitions.parquet``, ``observations.parquet`` and
(optionally) ``regions.parquet``. Data is collected uniformly over learnable state-action
pairs, as in the paper's experiments, unless a collection policy (``collect.py``) is given.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from orl_cli.errors import OrlError
from orl_cli.utils.arrow import column_as_float
from orl_cli.utils.atomic import fsync_dir, temp_prefix, umask, write_text_atomic
from orl_cli.utils.limits import MAGNITUDE_MAX, check_dataset, check_seed
from orl_cli.utils.parquet import int_column, read_parquet, write_parquet_atomic
from orl_cli.utils.textfiles import loads_json
from orl_cli.world.files import world_from_dict
from orl_cli.world.observations import GaussianClasses, sample_observations
from orl_cli.world.regions import RegionLayout, RegionMap
from orl_cli.world.worlds import World

META_DATASET = b"orl.dataset_id"
# the files of a dataset directory (world.json holds the id as "dataset_id"); truth.parquet
# is the user's own true model (compare.py): one the new dataset lacks goes with the old one
DATASET_FILES = (
    "world.json",
    "transitions.parquet",
    "observations.parquet",
    "regions.parquet",
    "truth.parquet",
)
PANDAS_INDEX = re.compile(r"__index_level_\d+__")


@dataclass(frozen=True, eq=False)
class Dataset:
    """Transitions ``(state, action, next_state)`` of a world plus the observational data."""

    world: World
    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    observations: np.ndarray  # (n_regions, dim)
    regions: RegionMap
    rewards: np.ndarray | None = None  # the reward of each transition, where recorded

    def __post_init__(self):
        want = (self.world.n_learnable, self.world.n_actions)
        if self.regions.region.shape != want:
            raise OrlError(
                f"region map must have shape (n_learnable, n_actions) = {want} for this world, "
                f"got {self.regions.region.shape}"
            )

    @property
    def n(self) -> int:
        return len(self.states)

    @cached_property
    def outcomes(self) -> np.ndarray:
        """Displacement index (0..8) of every transition."""
        return self.world.outcome_of(self.states, self.next_states)

    @cached_property
    def tasks(self) -> np.ndarray:
        """Task id (see ``regions``) of every transition."""
        return self.regions.tasks[self.world.learnable_index[self.states], self.actions]

    @property
    def X(self) -> np.ndarray:
        """Estimator input: one row ``(task, action)`` per transition."""
        return np.column_stack([self.tasks, self.actions])

    @property
    def y(self) -> np.ndarray:
        return self.outcomes

    def pair_tasks(self) -> np.ndarray:
        """(n_learnable * A, 2) rows ``(task, action)`` of every learnable pair, state-major."""
        t = self.regions.tasks
        return np.column_stack([t.ravel(), np.tile(np.arange(t.shape[1]), len(t))])


def sample_transitions(world: World, n: int, rng: np.random.Generator):
    """n transitions, pairs drawn uniformly over learnable pairs, next states from the truth."""
    if n < 0:
        raise OrlError(f"number of transitions {n} must be non-negative")
    pair = rng.integers(0, world.n_learnable * world.n_actions, size=n)
    u = rng.random(n)
    # o = number of cumulative outcome probabilities of the pair below u, one outcome at a
    # time: no (n, 9) array (72 B per transition), the same draws and outcomes
    probs = world.true_outcome_probs
    cum = probs.reshape(-1, probs.shape[-1]).cumsum(axis=1)  # per pair l * A + a
    o = np.zeros(n, dtype=np.int64)
    for j in range(cum.shape[1]):
        o += u > cum[pair, j]
    li, a = np.divmod(pair, world.n_actions)
    return world.learnable_states[li], a, world.outcome_next_state[li, o]


def draw_observations(
    world: World,
    regions: RegionMap,
    obs_dim: int,
    obs_kind: str,
    rng: np.random.Generator,
    classes: GaussianClasses | None = None,
) -> np.ndarray:
    """(n_regions, obs_dim) observation vectors phi(u) of the regions of ``world``.

    ``classes``: the paper world's Gaussian classes (default: the paper-like ones); terrain
    worlds declare their observation distributions in their file.
    """
    if not world.is_terrain_world:
        cls = regions.region_class(world)
        if classes is None:  # the paper's classes, exactly as they always were drawn
            return sample_observations(cls, obs_dim, obs_kind, rng)
        means = np.asarray(classes.means, dtype=float)
        return sample_observations(cls, obs_dim, obs_kind, rng, means=means, stds=classes.std)
    if classes is not None:
        raise OrlError(
            "a terrain world sets the observation distribution of each terrain in its file: "
            "drop the observation means/std options"
        )
    check_obs_dim(world, obs_dim)
    tab = world.tables
    return sample_observations(
        regions.region_class(world),
        obs_dim,
        obs_kind,
        rng,
        means=tab.obs_mean,
        stds=tab.obs_std,
        levels=tab.obs_levels,
    )


def check_obs_dim(world: World, obs_dim: int) -> int:
    """A terrain world's observations keep every informative dimension its terrains declare
    (fewer would make terrains that differ only there indistinguishable)."""
    if world.is_terrain_world:
        k = int(world.tables.obs_mean.shape[1])
        if obs_dim < k:
            raise OrlError(
                f"observation dimension {obs_dim} is below the {k} informative dimensions the "
                f"world's terrains declare: give an observation dimension of {k} or more"
            )
    return obs_dim


def region_map(world: World, regions, ss: np.random.SeedSequence) -> RegionMap:
    """A RegionMap as given, a RegionLayout's map (its pairs in no region drawn from the
    stream spawned after the observations' and transitions', which it leaves as they were),
    or the default one region per state."""
    if isinstance(regions, RegionLayout):
        return regions.region_map(world, ss.spawn(1)[0])
    return regions if regions is not None else RegionMap.per_state(world)


def sample_dataset(
    world: World,
    n: int,
    seed: int | np.random.SeedSequence,
    obs_dim: int = 2,
    obs_kind: str = "gaussian",
    regions: RegionMap | RegionLayout | None = None,
    classes: GaussianClasses | None = None,
    transitions=sample_transitions,
) -> Dataset:
    """Draw observations and n transitions; independent streams, so N does not move phi.

    ``regions``: a region map, or a layout drawn from a third stream of ``seed`` (default:
    one region per state). ``classes``: the Gaussian observation classes of the paper's world
    (default: its own). ``transitions(world, n, rng)`` gathers the transitions: uniformly
    over learnable pairs by default (the paper's); ``collect.collector(policy)`` gives the
    episodic policies.
    """
    if not isinstance(seed, np.random.SeedSequence):
        seed = np.random.SeedSequence(check_seed(seed, "seed", maximum=None))
    ss = seed
    obs_seed, trans_seed = ss.spawn(2)
    regions = region_map(world, regions, ss)
    check_dataset(n, regions.n_regions, obs_dim)
    rng = np.random.default_rng(obs_seed)
    obs = draw_observations(world, regions, obs_dim, obs_kind, rng, classes)
    s, a, s2 = transitions(world, n, np.random.default_rng(trans_seed))
    return Dataset(world, s, a, s2, obs, regions)


def dataset_id(ds: Dataset) -> str:
    """Fingerprint of a dataset's content, stored in each of its files (``orl.dataset_id``),
    so that files of two datasets are never loaded as one."""
    h = hashlib.sha256(ds.world.fingerprint.encode())
    arrays = [ds.states, ds.actions, ds.next_states, ds.observations, ds.regions.region]
    for a in arrays + ([] if ds.rewards is None else [np.asarray(ds.rewards, dtype=float)]):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _dataset_tables(ds: Dataset) -> dict[str, tuple[str, pa.Table]]:
    """The Parquet files of a dataset: file name -> (orl.kind, table)."""
    w = ds.world
    columns = {
        "state": pa.array(ds.states, pa.int64()),
        "action": pa.array(ds.actions, pa.int64()),
        "next_state": pa.array(ds.next_states, pa.int64()),
    }
    if ds.rewards is not None:
        columns["reward"] = pa.array(np.asarray(ds.rewards, dtype=float), pa.float64())
    trans = pa.table(columns)
    obs_type = pa.int64() if ds.observations.dtype.kind in "iu" else pa.float64()
    obs = {"region": pa.array(np.arange(len(ds.observations)), pa.int64())}
    for k in range(ds.observations.shape[1]):
        obs[f"obs_{k}"] = pa.array(ds.observations[:, k], obs_type)
    reg = ds.regions.region.ravel()
    regions = pa.table(
        {
            "state": pa.array(np.repeat(w.learnable_states, w.n_actions), pa.int64()),
            "action": pa.array(np.tile(np.arange(w.n_actions), w.n_learnable), pa.int64()),
            "region": pa.array(reg, pa.int64(), mask=reg < 0),
        }
    )
    return {
        "transitions.parquet": ("transitions", trans),
        "observations.parquet": ("observations", pa.table(obs)),
        "regions.parquet": ("regions", regions),
    }


def save_dataset(ds: Dataset, out: str | Path) -> Path:
    """Write the dataset's files into directory ``out``, all or nothing.

    The files are written (and fsynced) into a temporary directory first: beside a new
    ``out``, then renamed into place; inside an existing one (which may be a mount point,
    that no rename can replace), then each file moved over the old one in turn, and files of
    the old dataset that the new one lacks removed. A crash between those replacements leaves
    files of two datasets, which ``load_dataset`` refuses by their ``orl.dataset_id``; it
    never accepts a mix.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OrlError(f"cannot write dataset into {out}: it exists and is not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        inside = out.is_dir()  # stage where the files go: the same file system
        where = out if inside else out.parent
        prefix = ".stage." if inside else temp_prefix(out)
        stage = Path(tempfile.mkdtemp(dir=where, prefix=prefix, suffix=".tmp"))
    except OSError as exc:
        raise OrlError(f"cannot create output directory {out}: {exc.strerror}") from None
    try:
        _write_dataset_files(ds, stage)
        _move_dataset(stage, out, inside)
    except OSError as exc:
        raise OrlError(f"cannot write dataset into {out}: {exc.strerror}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out


def _write_dataset_files(ds: Dataset, stage: Path) -> None:
    """Every file of the dataset into ``stage``, each tagged with the dataset's id."""
    with contextlib.suppress(OSError):
        os.chmod(stage, 0o777 & ~umask())  # mkdtemp's 0700 -> what mkdir would give
    ident = dataset_id(ds)
    for name, (kind, table) in _dataset_tables(ds).items():
        write_parquet_atomic(table, stage / name, kind, {META_DATASET: ident.encode()})
    world = {**ds.world.to_dict(), "dataset_id": ident}
    write_text_atomic(stage / "world.json", json.dumps(world, indent=2) + "\n")


def _move_dataset(stage: Path, out: Path, inside: bool) -> None:
    """Move the staged files into ``out``: one rename when out is new."""
    if not inside:
        os.replace(stage, out)
        fsync_dir(out.parent)
        return
    new = {p.name for p in stage.iterdir()}
    for name in sorted(new - {"world.json"}) + ["world.json"]:  # world.json, the id read
        os.replace(stage / name, out / name)  # first on load, goes last
    for name in set(DATASET_FILES) - new:  # an old dataset's file the new one has not
        (out / name).unlink(missing_ok=True)
    fsync_dir(out)


def _load_world(path: Path) -> tuple[World, str | None]:
    """The dataset's world and its ``dataset_id`` (None in a hand-made world.json)."""
    if not path.exists():
        raise OrlError(f"{path}: file not found")
    if not path.is_file():  # a FIFO's read would block for ever
        raise OrlError(f"{path}: not a regular file (a FIFO, socket or device): give a file")
    try:
        d = loads_json(path.read_text(), path)
    except UnicodeDecodeError:
        raise OrlError(f"{path}: not valid JSON (not UTF-8 text)") from None
    except OSError as exc:
        raise OrlError(f"{path}: cannot read ({exc.strerror})") from None
    ident = d.get("dataset_id") if isinstance(d, dict) else None
    return world_from_dict(d, source=str(path)), ident


def _check_dataset_ids(d: Path, world_id) -> None:
    """A file that carries an ``orl.dataset_id`` must carry world.json's: a mix of two
    ``orl data`` runs (or an interrupted overwrite, whose world.json is replaced last) is
    refused. Files without one (written by hand) are taken as they are."""
    world_id = world_id if isinstance(world_id, str) else None
    for name in DATASET_FILES[1:]:
        path = d / name
        if not path.is_file():
            continue  # missing or odd files get their own message from their loader
        try:
            raw = (pq.read_schema(path).metadata or {}).get(META_DATASET)
        except (pa.ArrowException, OSError):
            continue
        if raw is not None and raw.decode("utf-8", "replace") != world_id:
            raise OrlError(
                f"{d}: {name} belongs to another dataset than world.json (their "
                "orl.dataset_id differ: an interrupted 'orl data --out', or files copied "
                f"together): write the dataset again with 'orl data --out {d}'"
            )


def _load_transitions(path: Path, world: World):
    t = read_parquet(path)
    s, a, s2 = (int_column(t, c, path) for c in ("state", "action", "next_state"))
    if len(s) and ((s < 0).any() or (s >= world.n_states).any()):
        raise OrlError(f"{path}: column 'state' has ids outside 0..{world.n_states - 1}")
    if len(s) and (world.learnable_index[s] < 0).any():
        raise OrlError(f"{path}: column 'state' holds terminal cells (edge or goal)")
    if len(a) and ((a < 0) | (a >= world.n_actions)).any():
        names = ", ".join(world.action_names)
        raise OrlError(f"{path}: column 'action' must be 0..{world.n_actions - 1} ({names})")
    if (world.outcome_of(s, s2) < 0).any() or ((s2 < 0) | (s2 >= world.n_states)).any():
        raise OrlError(
            f"{path}: column 'next_state' must be a cell the state can reach in one step "
            "(next to or equal to it, or a teleport's destination)"
        )
    return s, a, s2, _reward_column(t, path)


def _reward_column(t: pa.Table, path: Path) -> np.ndarray | None:
    """The optional 'reward' column: finite numbers, no missing values."""
    if "reward" not in t.column_names:
        return None
    col = t.column("reward")
    if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
        raise OrlError(f"{path}: column 'reward' must hold numbers, found {col.type}")
    r = column_as_float(col)
    if col.null_count or not np.isfinite(r).all():
        raise OrlError(f"{path}: column 'reward' has missing, NaN or infinite values")
    if len(r) and np.abs(r).max() > MAGNITUDE_MAX:
        raise OrlError(
            f"{path}: column 'reward' has values beyond {MAGNITUDE_MAX:g} in magnitude, too "
            "large to compute with in float64: scale the rewards down"
        )
    return r


def _feature_columns(t: pa.Table, path: Path) -> list[str]:
    """Every column but 'region' and a pandas index that ``to_parquet`` wrote as a column
    (``__index_level_0__``: row labels, not an observation; dropped with a warning)."""
    index = [c for c in t.column_names if PANDAS_INDEX.fullmatch(c)]
    if index:
        warnings.warn(
            f"{path}: ignored column {index[0]!r}, a pandas index written as a column (not an "
            "observation feature): write the file with to_parquet(..., index=False)",
            UserWarning,
            stacklevel=3,
        )
    return [c for c in t.column_names if c != "region" and c not in index]


def _load_observations(path: Path) -> np.ndarray:
    t = read_parquet(path)
    region = int_column(t, "region", path)
    cols = _feature_columns(t, path)
    if not cols:
        raise OrlError(f"{path}: no observation columns besides 'region'")
    if sorted(region.tolist()) != list(range(len(region))):
        raise OrlError(f"{path}: column 'region' must number the regions 0..{len(region) - 1}")
    types = [t.column(c).type for c in cols]
    if not all(pa.types.is_integer(x) or pa.types.is_floating(x) for x in types):
        bad = next(
            c
            for c, x in zip(cols, types, strict=True)
            if not pa.types.is_integer(x) and not pa.types.is_floating(x)
        )
        raise OrlError(f"{path}: column {bad!r} must be numeric")
    discrete = all(pa.types.is_integer(x) for x in types)
    data = np.column_stack([column_as_float(t.column(c)) for c in cols])
    if not np.isfinite(data).all():
        bad = cols[int(np.flatnonzero(~np.isfinite(data).all(axis=0))[0])]
        raise OrlError(f"{path}: column {bad!r} has NaN, infinite or missing values")
    if data.size and np.abs(data).max() > MAGNITUDE_MAX:
        bad = cols[int(np.flatnonzero((np.abs(data) > MAGNITUDE_MAX).any(axis=0))[0])]
        raise OrlError(
            f"{path}: column {bad!r} has values beyond {MAGNITUDE_MAX:g} in magnitude, too "
            "large to compute with in float64: scale the observations down"
        )
    data = data[np.argsort(region)]
    return data.astype(np.int64) if discrete else data


def _load_regions(path: Path, world: World, n_regions: int) -> RegionMap:
    if not path.exists():
        if n_regions != world.n_learnable:
            raise OrlError(
                f"{path}: missing, and the {n_regions} observed regions are not one per "
                f"learnable state ({world.n_learnable}): write regions.parquet"
            )
        return RegionMap.per_state(world)
    t = read_parquet(path)
    s, a = int_column(t, "state", path), int_column(t, "action", path)
    r = int_column(t, "region", path, nullable=True)
    li = world.learnable_index[np.clip(s, 0, world.n_states - 1)]
    if ((s < 0) | (s >= world.n_states) | (li < 0)).any() or (
        (a < 0) | (a >= world.n_actions)
    ).any():
        raise OrlError(f"{path}: columns 'state'/'action' must name learnable pairs")
    if (r >= n_regions).any() or (r < -1).any():
        raise OrlError(f"{path}: column 'region' names regions absent from observations.parquet")
    region = np.full((world.n_learnable, world.n_actions), -1, dtype=np.int64)
    if len(np.unique(li * world.n_actions + a)) != len(li):
        raise OrlError(f"{path}: a state-action pair is listed twice")
    region[li, a] = r
    return RegionMap(region, n_regions)


def load_dataset(directory: str | Path) -> Dataset:
    """Load and validate a dataset directory (one made by ``orl data`` or by hand)."""
    d = Path(directory)
    if d.exists() and not d.is_dir():
        parent = f"{d.parent}" if d.name in DATASET_FILES else "DIR"
        raise OrlError(
            f"{d} is a file, not a dataset directory: give the directory ({parent}) that "
            "holds world.json and the Parquet files"
        )
    if not d.is_dir():
        raise OrlError(f"dataset directory {d} not found: make one with 'orl data --out {d}'")
    world, ident = _load_world(d / "world.json")
    _check_dataset_ids(d, ident)
    s, a, s2, rewards = _load_transitions(d / "transitions.parquet", world)
    obs = _load_observations(d / "observations.parquet")
    regions = _load_regions(d / "regions.parquet", world, len(obs))
    return Dataset(world, s, a, s2, obs, regions, rewards)
