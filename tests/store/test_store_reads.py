"""How a store reads its task files (issue 21): each file opened once, read as
``pq.read_table(path, schema=...)`` reads it, and decoded again by a ResultStore only once its
bytes change: a replaced or damaged file is never taken for what it was."""

from __future__ import annotations

import os

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_sweep
from orl_cli.store import results
from orl_cli.store.results import ResultStore
from orl_cli.store.taskfiles import ADDED_COLUMNS, ONLINE_SCHEMA, SCHEMA

SPEC = """
name = "reads"
obs_dims = [2]
ns = [20]
runs = 2
methods = ["Comp(1)", "Single task"]
metrics = ["kl", "value"]
base_seed = 3
"""


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("reads")
    (root / "reads.toml").write_text(SPEC)
    spec = load_spec(root / "reads.toml")
    run_sweep(spec, ResultStore(root / "store"))
    return spec, root / "store"


def _same(a: pa.Table, b: pa.Table) -> None:
    assert a.equals(b) and a.schema.equals(b.schema, check_metadata=True)


def test_a_task_file_reads_as_pyarrow_reads_it_to_the_schema(stored, tmp_path):
    _, store = stored
    path = sorted(store.rglob("*.parquet"))[0]
    _same(results._read_task_file(path), pq.read_table(path, schema=SCHEMA))
    _same(
        results._read_task_file(path, SCHEMA, path.read_bytes()), pq.read_table(path, schema=SCHEMA)
    )
    table = pq.read_table(path)
    shuffled = tmp_path / "shuffled.parquet"
    pq.write_table(table.select(list(reversed(table.column_names))), shuffled)
    extra = tmp_path / "extra.parquet"
    pq.write_table(table.append_column("note", pa.array(["x"] * len(table))), extra)
    for other in (shuffled, extra):  # another layout: read to the schema, as pyarrow does
        _same(results._read_task_file(other), pq.read_table(other, schema=SCHEMA))
        assert results._read_task_file(other).column_names == SCHEMA.names


def test_an_online_file_without_an_added_column_reads_it_as_null(tmp_path):
    older = pa.schema([f for f in ONLINE_SCHEMA if f.name not in ADDED_COLUMNS])
    path = tmp_path / "old.parquet"
    pq.write_table(older.empty_table(), path)
    table = results._read_task_file(path, ONLINE_SCHEMA)
    _same(table, pq.read_table(path, schema=ONLINE_SCHEMA))
    assert table.column_names == ONLINE_SCHEMA.names


def test_a_store_decodes_a_file_once_while_its_bytes_stay(stored, monkeypatch):
    spec, store = stored
    rs = ResultStore(store)
    calls = []
    read = results._read_task_file
    monkeypatch.setattr(results, "_read_task_file", lambda *a: calls.append(a[0]) or read(*a))
    first = rs.check(spec)
    assert rs.check(spec) == first and rs.open(spec) == first
    assert len(calls) == len(first) == 2  # check, check again and open: each file once
    assert ResultStore(store).check(spec) == first and len(calls) == 4  # a new store reads


def test_a_file_changed_after_a_read_is_read_again(stored, tmp_path):
    """Replaced by another task's file (refused as a copy), or damaged in place at the same
    size at once: the same ResultStore notices, whatever the file's times say."""
    spec, store = stored
    paths = sorted(store.rglob("*.parquet"))
    rs = ResultStore(store)
    rs.check(spec)
    kept = paths[0].read_bytes()
    try:
        os.replace(_copy(paths[1], tmp_path), paths[0])
        with pytest.raises(OrlError, match="not the file of its task"):
            rs.check(spec)
        paths[0].write_bytes(kept)
        assert rs.check(spec)  # as it was: fine again
        col = pq.read_metadata(paths[0]).row_group(0).column(0)
        data = bytearray(kept)
        start = col.data_page_offset
        data[start : start + col.total_compressed_size] = b"\xab" * col.total_compressed_size
        with open(paths[0], "r+b") as fh:  # in place: same inode, same size
            fh.write(bytes(data))
        with pytest.raises(OrlError, match="damaged"):
            rs.check(spec)
    finally:
        paths[0].write_bytes(kept)
    assert rs.check(spec)


def _copy(path, tmp_path):
    out = tmp_path / "copy.parquet"
    out.write_bytes(path.read_bytes())
    return out


def test_a_fifo_named_like_a_task_file_is_not_waited_for(stored, tmp_path):
    """Its bytes are not read (a FIFO has no writer): it is refused as before, from its
    path (pyarrow cannot read its footer)."""
    _, store = stored
    assert results._small_file_bytes(tmp_path) is None  # a directory: not a file's bytes
    fifo = tmp_path / "d2-n20-r9.parquet"
    os.mkfifo(fifo)
    assert results._small_file_bytes(fifo) is None
