"""The task files of a store: their names, schemas and keys, offline and online.

An offline task file ``d<obs_dim>-n<N>-r<run>.parquet`` holds one row per method; an online one
``d<obs_dim>-m<i>-s<j>-r<run>.parquet`` (indices into the spec's ``methods`` and ``strategies``)
one row per checkpoint of the agent's run.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

TASK_FILE = re.compile(r"d(\d+)-n(\d+)-r(\d+)\.parquet")


SCHEMA = pa.schema(
    [
        ("experiment", pa.string()),
        ("run_id", pa.string()),
        ("obs_kind", pa.string()),
        ("obs_dim", pa.int64()),
        ("n", pa.int64()),
        ("run", pa.int64()),
        ("method", pa.string()),
        ("kl", pa.float64()),
        ("value", pa.float64()),
        ("optimal_value", pa.float64()),
        ("params", pa.string()),  # JSON of the chosen hyper-parameters
        ("converged", pa.bool_()),
        ("n_iter", pa.int64()),
        ("warnings", pa.string()),
        ("data_seed", pa.string()),  # SeedSequence entropy of the task's dataset
        ("method_seed", pa.int64()),
        ("fit_seconds", pa.float64()),
        ("eval_seconds", pa.float64()),
        ("version", pa.string()),
        ("spec_fingerprint", pa.string()),
    ]
)


TIMING_COLUMNS = ("fit_seconds", "eval_seconds")


@dataclass(frozen=True)
class TaskFiles:
    """How one kind of experiment lays out its task files: name pattern, key -> name, schema.
    A spec names its own with a ``task_files`` attribute (online specs); others are OFFLINE."""

    pattern: re.Pattern
    template: str  # str.format of the task key's fields, e.g. 'd{0}-n{1}-r{2}.parquet'
    schema: pa.Schema
    sort_keys: tuple[str, ...]
    # the column that must hold each key field in every row of the task's file (None: a
    # field no column holds as such); experiment and run_id are always checked
    key_columns: tuple[str | None, ...] = ()

    def name(self, key) -> str:
        return self.template.format(*key)

    def key(self, name: str) -> tuple[int, ...] | None:
        """The task key of a file name, or None if it is not one of these task files."""
        match = self.pattern.fullmatch(name)
        return tuple(int(x) for x in match.groups()) if match else None


OFFLINE = TaskFiles(
    TASK_FILE,
    "d{0}-n{1}-r{2}.parquet",
    SCHEMA,
    ("experiment", "run_id", "obs_dim", "n", "run", "method"),
    ("obs_dim", "n", "run"),
)


def files_of(spec) -> TaskFiles:
    return getattr(spec, "task_files", OFFLINE)


def files_of_entry(spec: dict) -> TaskFiles:
    """The task files of a manifest entry's spec (by its ``kind``)."""
    if spec.get("kind") == "online":
        return ONLINE_FILES
    return OFFLINE


# what pyarrow raises on a damaged file (bytes in the footer's names: UnicodeDecodeError)
READ_ERRORS = (pa.ArrowException, OSError, UnicodeDecodeError)


def bad_file_message(path: Path, problem: str) -> str:
    return (
        f"{path} is {problem}: move it away or delete it, then rerun 'orl run' to recompute "
        "that task; nothing else is lost"
    )


ONLINE_SCHEMA = pa.schema(
    [
        ("experiment", pa.string()),
        ("run_id", pa.string()),
        ("obs_kind", pa.string()),
        ("obs_dim", pa.int64()),
        ("run", pa.int64()),
        ("method", pa.string()),
        ("strategy", pa.string()),
        ("step", pa.int64()),
        ("episodes", pa.int64()),
        ("value", pa.float64()),
        ("optimal_value", pa.float64()),
        ("kl", pa.float64()),
        ("discounted_return", pa.float64()),
        ("regret", pa.float64()),
        ("refits", pa.int64()),
        ("effective_count", pa.float64()),
        ("params", pa.string()),  # JSON of the last refit's chosen hyper-parameters
        ("converged", pa.bool_()),
        ("warnings", pa.string()),
        ("data_seed", pa.string()),
        ("fit_seconds", pa.float64()),
        ("plan_seconds", pa.float64()),
        ("version", pa.string()),
        ("spec_fingerprint", pa.string()),
        ("return_shortfall", pa.float64()),
    ]
)
# columns added after stores were written without them: such a file reads them as null
ADDED_COLUMNS = frozenset({"return_shortfall"})


ONLINE_TIMING_COLUMNS = ("fit_seconds", "plan_seconds")


ONLINE_FILES = TaskFiles(
    re.compile(r"d(\d+)-m(\d+)-s(\d+)-r(\d+)\.parquet"),
    "d{0}-m{1}-s{2}-r{3}.parquet",
    ONLINE_SCHEMA,
    ("experiment", "run_id", "obs_dim", "method", "strategy", "run", "step"),
    ("obs_dim", None, None, "run"),  # the method and strategy indices: no column holds them
)
