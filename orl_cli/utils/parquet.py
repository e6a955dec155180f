"""orl's Parquet files: schema-version metadata, atomic writes, and checked reads.

Every Parquet file orl writes (datasets, models, policies, task files) carries
``orl.schema_version`` and ``orl.kind``; a file from a newer orl is refused with a one-line
error, and so is one that is not Parquet.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from orl_cli.errors import OrlError

from .arrow import column_to_numpy
from .atomic import mkstemp_beside, replace_durably

SCHEMA_VERSION = 1


META_VERSION = b"orl.schema_version"


META_KIND = b"orl.kind"


# --- files ------------------------------------------------------------------------------------
def table_with_meta(table: pa.Table, kind: str) -> pa.Table:
    meta = {META_VERSION: str(SCHEMA_VERSION).encode(), META_KIND: kind.encode()}
    return table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})


def write_parquet_atomic(
    table: pa.Table,
    path: Path,
    kind: str,
    meta: dict | None = None,
    sync_dir: bool = True,
    in_memory: bool = False,
):
    """Write a Parquet file through a temporary file in the same directory and os.replace;
    ``meta`` adds schema metadata (bytes keys and values); ``sync_dir`` off skips the fsync
    of the directory after the rename (for files whose lost rename costs only a redo).
    ``in_memory``: the file is made in memory, then written through the temporary file's
    descriptor (the same bytes; for small files, such as a store's task files, about 1 ms
    less than pyarrow opening the temporary file by its path; a large file would be held in
    memory twice)."""
    path = Path(path)
    fd, tmp = mkstemp_beside(path)
    try:
        table = table_with_meta(table, kind)
        if meta:
            table = table.replace_schema_metadata({**table.schema.metadata, **meta})
        if in_memory:
            sink = pa.BufferOutputStream()
            pq.write_table(table, sink)
            _write_all(fd, sink.getvalue())
        else:
            pq.write_table(table, tmp)
        replace_durably(fd, tmp, path, sync_dir)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)


def _write_all(fd: int, data) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def read_parquet(path: str | Path) -> pa.Table:
    """Read a Parquet file, or raise a one-line OrlError naming it."""
    path = Path(path)
    if not path.exists():
        raise OrlError(f"{path}: file not found")
    if path.is_dir():  # pyarrow would read it as a (here empty) partitioned dataset
        raise OrlError(f"{path}: is a directory, not a Parquet file")
    if not path.is_file():  # a FIFO would block the read where no signal reaches it
        raise OrlError(f"{path}: not a regular file (a FIFO, socket or device): give a file")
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


def json_metadata(table: pa.Table, key: bytes, path: Path) -> dict:
    """The JSON object stored under ``key`` in a Parquet file's metadata ({} if absent)."""
    raw = (table.schema.metadata or {}).get(key)
    name = key.decode()
    try:
        meta = json.loads(raw) if raw else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise OrlError(f"{path}: metadata {name} is not valid JSON") from None
    if not isinstance(meta, dict):
        raise OrlError(f"{path}: metadata {name} must be a JSON object")
    return meta
