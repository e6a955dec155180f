"""Transition datasets with their world, observations and region map (files: docs/formats.md).

A dataset directory holds ``world.json``, ``transitions.parquet``, ``observations.parquet`` and
(optionally) ``regions.parquet``. Data is collected uniformly over learnable state-action
pairs, as in the paper's experiments, unless a collection policy (``collect.py``) is given.
"""

from __future__ import annotations

import contextlib
import functools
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

from .arrow import column_as_float, column_to_numpy
from .errors import OrlError
from .limits import check_dataset, check_seed
from .observations import GaussianClasses, sample_observations
from .regions import RegionLayout, RegionMap
from .worlds import N_ACTIONS, World, world_from_dict

SCHEMA_VERSION = 1
META_VERSION = b"orl.schema_version"
META_KIND = b"orl.kind"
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
        """(n_learnable * 4, 2) rows ``(task, action)`` of every learnable pair, state-major."""
        t = self.regions.tasks
        return np.column_stack([t.ravel(), np.tile(np.arange(N_ACTIONS), len(t))])


def sample_transitions(world: World, n: int, rng: np.random.Generator):
    """n transitions, pairs drawn uniformly over learnable pairs, next states from the truth."""
    if n < 0:
        raise OrlError(f"number of transitions {n} must be non-negative")
    pair = rng.integers(0, world.n_learnable * N_ACTIONS, size=n)
    u = rng.random(n)
    # o = number of cumulative outcome probabilities of the pair below u, one outcome at a
    # time: no (n, 9) array (72 B per transition), the same draws and outcomes
    probs = world.true_outcome_probs
    cum = probs.reshape(-1, probs.shape[-1]).cumsum(axis=1)  # per pair l * 4 + a
    o = np.zeros(n, dtype=np.int64)
    for j in range(cum.shape[1]):
        o += u > cum[pair, j]
    li, a = np.divmod(pair, N_ACTIONS)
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


# --- files ------------------------------------------------------------------------------------
def _table_with_meta(table: pa.Table, kind: str) -> pa.Table:
    meta = {META_VERSION: str(SCHEMA_VERSION).encode(), META_KIND: kind.encode()}
    return table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})


@functools.cache
def _umask() -> int:
    """The process umask, read once; /proc first, since os.umask can only read it by setting it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    # no /proc: set and restore at once; once, at the first write, in the main process
    old = os.umask(0o022)
    os.umask(old)
    return old


def mkstemp_beside(path: Path) -> tuple[int, str]:
    """A temporary file next to ``path`` (for os.replace) with the mode open() would give it.

    mkstemp creates files 0600; results, reports and figures are meant to be shared like any
    other file, so the umask decides, as for a plain open().
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    # a filesystem that refuses chmod keeps 0600: safe, and no reason to fail the write
    with contextlib.suppress(OSError):
        os.chmod(tmp, 0o666 & ~_umask())
    return fd, tmp


def fsync_dir(directory: Path) -> None:
    """Make a rename or an unlink in ``directory`` durable (as SQLite and git do)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # a filesystem without directory handles: nothing more to do
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on directories; the file's own fsync stands
    finally:
        os.close(fd)


def _replace_durably(fd: int, tmp: str, path: Path, sync_dir: bool = True) -> None:
    """fsync the temporary file, rename it over ``path``, fsync the directory: an OS crash
    then leaves the old file or the new one under the real name, never an empty one (and,
    with ``sync_dir``, the rename itself survives it)."""
    os.fsync(fd)
    os.replace(tmp, path)
    if sync_dir:
        fsync_dir(path.parent)


def write_text_atomic(path: Path, text: str) -> None:
    """Write a text file through a temporary file beside it and os.replace (OSError on
    failure, with no temporary file left behind)."""
    path = Path(path)
    fd, tmp = mkstemp_beside(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            _replace_durably(fh.fileno(), tmp, path)
    finally:  # gone after a successful replace; after a failure it must not be left behind
        Path(tmp).unlink(missing_ok=True)


def write_parquet_atomic(
    table: pa.Table, path: Path, kind: str, meta: dict | None = None, sync_dir: bool = True
):
    """Write a Parquet file through a temporary file in the same directory and os.replace;
    ``meta`` adds schema metadata (bytes keys and values); ``sync_dir`` off skips the fsync
    of the directory after the rename (for files whose lost rename costs only a redo)."""
    path = Path(path)
    fd, tmp = mkstemp_beside(path)
    try:
        table = _table_with_meta(table, kind)
        if meta:
            table = table.replace_schema_metadata({**table.schema.metadata, **meta})
        pq.write_table(table, tmp)
        _replace_durably(fd, tmp, path, sync_dir)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)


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
            "state": pa.array(np.repeat(w.learnable_states, N_ACTIONS), pa.int64()),
            "action": pa.array(np.tile(np.arange(N_ACTIONS), w.n_learnable), pa.int64()),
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

    The files are written (and fsynced) into a temporary sibling directory first. A new or
    empty ``out`` is that directory renamed into place; an existing dataset has each of its
    files replaced in turn, and files of the old dataset that the new one lacks removed. A
    crash between those replacements leaves files of two datasets, which ``load_dataset``
    refuses by their ``orl.dataset_id``; it never accepts a mix.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OrlError(f"cannot write dataset into {out}: it exists and is not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    except OSError as exc:
        raise OrlError(f"cannot create output directory {out}: {exc.strerror}") from None
    try:
        _write_dataset_files(ds, stage)
        _move_dataset(stage, out)
    except OSError as exc:
        raise OrlError(f"cannot write dataset into {out}: {exc.strerror}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out


def _write_dataset_files(ds: Dataset, stage: Path) -> None:
    """Every file of the dataset into ``stage``, each tagged with the dataset's id."""
    with contextlib.suppress(OSError):
        os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 -> what mkdir would give
    ident = dataset_id(ds)
    for name, (kind, table) in _dataset_tables(ds).items():
        write_parquet_atomic(table, stage / name, kind, {META_DATASET: ident.encode()})
    world = {**ds.world.to_dict(), "dataset_id": ident}
    write_text_atomic(stage / "world.json", json.dumps(world, indent=2) + "\n")


def _move_dataset(stage: Path, out: Path) -> None:
    """Move the staged files into ``out``: one rename when out is new (or empty)."""
    if not out.exists() or not any(out.iterdir()):
        os.replace(stage, out)  # an empty directory is replaced whole
        fsync_dir(out.parent)
        return
    new = {p.name for p in stage.iterdir()}
    for name in sorted(new - {"world.json"}) + ["world.json"]:  # world.json, the id read
        os.replace(stage / name, out / name)  # first on load, goes last
    for name in set(DATASET_FILES) - new:  # an old dataset's file the new one has not
        (out / name).unlink(missing_ok=True)
    fsync_dir(out)


def read_parquet(path: str | Path) -> pa.Table:
    """Read a Parquet file, or raise a one-line OrlError naming it."""
    path = Path(path)
    if not path.exists():
        raise OrlError(f"{path}: file not found")
    if path.is_dir():  # pyarrow would read it as a (here empty) partitioned dataset
        raise OrlError(f"{path}: is a directory, not a Parquet file")
    try:  # not pq.read_table: it goes through pyarrow.dataset, which imports pandas (~0.4 s)
        with pq.ParquetFile(path) as f:
            table = f.read()
    except (pa.ArrowException, OSError) as exc:
        raise OrlError(f"{path}: not a readable Parquet file ({exc.__class__.__name__})") from None
    version = (table.schema.metadata or {}).get(META_VERSION)
    if version is not None and not version.strip().isdigit():
        raise OrlError(f"{path}: metadata orl.schema_version {version!r} is not an integer")
    if version is not None and int(version) > SCHEMA_VERSION:
        raise OrlError(
            f"{path}: schema version {int(version)} is newer than this orl reads "
            f"({SCHEMA_VERSION}): upgrade orl"
        )
    return table


def int_column(table: pa.Table, name: str, path: Path, nullable: bool = False) -> np.ndarray:
    """An integer column as int64 (nulls -> -1 when allowed), else a one-line OrlError."""
    if name not in table.column_names:
        raise OrlError(f"{path}: missing column {name!r} (have {', '.join(table.column_names)})")
    col = table.column(name)
    if pa.types.is_floating(col.type):  # what pandas makes of an integer column with a None
        raise OrlError(
            f"{path}: column {name!r} must hold integers, found {col.type} (pandas turns an "
            f"integer column with None into floats): write df[{name!r}] = "
            f"df[{name!r}].astype('Int64'), which keeps None as a missing value"
        )
    if not (pa.types.is_integer(col.type) or pa.types.is_null(col.type)):
        raise OrlError(f"{path}: column {name!r} must hold integers, found {col.type}")
    if col.null_count and not nullable:
        raise OrlError(f"{path}: column {name!r} has {col.null_count} missing value(s)")
    try:  # unsigned and null-typed columns cannot be filled with -1 before the cast
        values, missing = column_to_numpy(col, pa.int64())
    except pa.ArrowInvalid:
        raise OrlError(f"{path}: column {name!r} has values beyond the int64 range") from None
    values[missing] = -1
    return values


def _load_world(path: Path) -> tuple[World, str | None]:
    """The dataset's world and its ``dataset_id`` (None in a hand-made world.json)."""
    if not path.exists():
        raise OrlError(f"{path}: file not found")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise OrlError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except UnicodeDecodeError:
        raise OrlError(f"{path}: not valid JSON (not UTF-8 text)") from None
    except RecursionError:
        raise OrlError(f"{path}: not valid JSON (nested too deeply)") from None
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
    if len(a) and ((a < 0) | (a >= N_ACTIONS)).any():
        raise OrlError(f"{path}: column 'action' must be 0..3 (up, down, left, right)")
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
    if ((s < 0) | (s >= world.n_states) | (li < 0)).any() or ((a < 0) | (a >= N_ACTIONS)).any():
        raise OrlError(f"{path}: columns 'state'/'action' must name learnable pairs")
    if (r >= n_regions).any() or (r < -1).any():
        raise OrlError(f"{path}: column 'region' names regions absent from observations.parquet")
    region = np.full((world.n_learnable, N_ACTIONS), -1, dtype=np.int64)
    if len(np.unique(li * N_ACTIONS + a)) != len(li):
        raise OrlError(f"{path}: a state-action pair is listed twice")
    region[li, a] = r
    return RegionMap(region, n_regions)


def load_dataset(directory: str | Path) -> Dataset:
    """Load and validate a dataset directory (one made by ``orl data`` or by hand)."""
    d = Path(directory)
    if not d.is_dir():
        raise OrlError(f"dataset directory {d} not found: make one with 'orl data --out {d}'")
    world, ident = _load_world(d / "world.json")
    _check_dataset_ids(d, ident)
    s, a, s2, rewards = _load_transitions(d / "transitions.parquet", world)
    obs = _load_observations(d / "observations.parquet")
    regions = _load_regions(d / "regions.parquet", world, len(obs))
    return Dataset(world, s, a, s2, obs, regions, rewards)
