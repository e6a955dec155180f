"""The result store: a directory of Parquet files, one per finished task (docs/formats.md).

Layout: ``DIR/manifest.json`` (schema version; per experiment and run id, the spec, its
setting fingerprint and the methods stored) and
``DIR/<experiment>/<run_id>/d<obs_dim>-n<N>-r<run>.parquet``, each holding one row per method.
Files are written to a dot-named temporary file in the same directory, fsynced and moved into
place with ``os.replace``, so readers (who only look at ``*.parquet``, and take no lock) never
see a partial file; a task whose file holds every method of the spec is done and is never
recomputed, and one that lacks some gains their rows (``growth.py``), its stored rows kept.

Several ``orl run`` processes may share a store (``locking.py``): the manifest is changed under
its lock, a task is computed only by the process that claimed it, and a temporary file is
deleted only by the holder of the lock its writer held, so no live writer loses one. Nothing is
written or deleted through a symbolic link that leads out of the store.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from orl_cli.errors import OrlError
from orl_cli.utils.atomic import write_text_atomic
from orl_cli.utils.parquet import write_parquet_atomic
from orl_cli.utils.plaintext import check_name_bytes, is_valid_name, printable
from orl_cli.utils.textfiles import loads_json

from .growth import check_methods, entry_matches, foreign_prints, grown_entry, known_methods
from .locking import acquire, manifest_lock, release, task_offset
from .taskfiles import (
    ADDED_COLUMNS,
    OFFLINE,
    READ_ERRORS,
    SCHEMA,
    TaskFiles,
    bad_file_message,
    files_of,
)

if TYPE_CHECKING:  # a spec of experiments/, the room above: only its attributes are used
    import pandas as pd

    from orl_cli.experiments.offline import Spec

STORE_VERSION = 2  # 1: one fingerprint per spec; 2: per setting, rows per method (growth.py)
TASK_TEMP = re.compile(r"\.(.+\.parquet)\.[^.]+\.tmp")  # mkstemp_beside's temporary names
MANIFEST_TEMP = ".manifest.json.*.tmp"
PRINTED_COLUMNS = {"experiment", "run_id", "method", "strategy"}
MAX_LABEL = 1000  # characters of a method or strategy label: longer ones are no orl's


# a letter or digit first: '.', '..' and dot-names would put task files outside DIR/<exp>/
RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class ResultStore:
    """A results directory; ``open`` checks that a spec may write into it."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        # (path, kind of task file) -> (digest of the file's bytes, its checked rows): a task
        # file is parsed and checked once while its bytes stay the same, so ``orl run``
        # decodes each one once, not in check() and again in open()
        self._tables: dict[tuple[str, str], tuple[bytes, pa.Table]] = {}

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def manifest(self) -> dict:
        if not self.manifest_path.exists():
            return {"schema_version": STORE_VERSION, "experiments": {}}
        try:
            m = loads_json(self.manifest_path.read_text(), self.manifest_path)
        except OSError as exc:
            raise OrlError(f"cannot read {self.manifest_path}: {exc.strerror}") from None
        except (OrlError, UnicodeDecodeError):
            m = None
        problem = _manifest_problem(m)
        if problem:
            raise OrlError(
                f"{self.manifest_path}: corrupt store manifest ({problem}); move it away and "
                "rerun 'orl run' (finished task files are kept)"
            )
        if m.get("schema_version", 0) > STORE_VERSION:
            raise OrlError(f"{self.manifest_path}: written by a newer orl; upgrade orl")
        return m

    def task_dir(self, experiment: str, run_id: str) -> Path:
        return self.root / experiment / run_id

    def check(self, spec: Spec, run_id: str = "main") -> dict[tuple, frozenset[str]]:
        """Everything ``open`` refuses, without writing: the run id, the manifest's fingerprint,
        every task file (``stored``) and the spec's methods against the stored ones
        (``growth.check_methods``). Returns the methods stored per task key."""
        have = self._check_fingerprint(spec, run_id)
        stored = self.stored(spec, run_id)
        check_methods(f"{self.root} {spec.name}/{run_id}", spec, known_methods(have, stored, spec))
        return stored

    def _check_fingerprint(self, spec: Spec, run_id: str) -> dict | None:
        """The manifest entry of (experiment, run_id), if any; refuse another setting (or,
        for a spec that does not grow, another spec: ``growth.entry_matches``)."""
        if not RUN_ID.fullmatch(run_id):
            raise OrlError(
                f"run id {run_id!r}: start with a letter or digit, then use letters, digits, "
                "'.', '_' or '-' (e.g. --run-id seed8)"
            )
        check_name_bytes(spec.name, f"experiment {spec.name[:40]}...")
        check_name_bytes(run_id, f"run id {run_id[:40]}...")
        key = f"{spec.name}/{run_id}"
        have = self.manifest()["experiments"].get(key)
        if have and not entry_matches(have, spec):
            raise OrlError(
                f"{self.root} holds {key} results of spec fingerprint {have['fingerprint']}, "
                f"this spec has {spec.fingerprint}: use another --results directory or "
                f"--run-id NEW to keep both"
            )
        return have

    def open(self, spec: Spec, run_id: str = "main") -> dict[tuple, frozenset[str]]:
        """Register the spec under (experiment, run_id) once ``check`` found nothing against
        it (so a refused run leaves the manifest as it was); returns the methods stored per
        task key.

        The manifest is re-read, checked and written under its lock, so concurrent runs of
        other specs lose no entry and a run of another fingerprint is refused; leftover
        temporary files of dead writers are removed (those of live writers are kept).
        """
        stored = self.check(spec, run_id)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            with manifest_lock(self.root):
                have = self._check_fingerprint(spec, run_id)  # another run may have come
                known = known_methods(have, stored, spec)
                check_methods(f"{self.root} {spec.name}/{run_id}", spec, known)
                m = self.manifest()
                for stale in self.root.glob(MANIFEST_TEMP):  # only a manifest writer makes
                    stale.unlink(missing_ok=True)  # them, and it holds this lock
                self.task_dir(spec.name, run_id).mkdir(parents=True, exist_ok=True)
                self._check_links(spec.name, run_id)  # a link made since check()
                m["experiments"][f"{spec.name}/{run_id}"] = grown_entry(spec, have, known)
                m["schema_version"] = STORE_VERSION  # older orl: refused, not misread
                _write_json_atomic(self.manifest_path, m)  # also proves the store is writable
            self._remove_dead_temps(spec, run_id)
        except OSError as exc:
            raise OrlError(f"cannot write results into {self.root}: {exc.strerror}") from None
        return stored

    def _check_links(self, experiment: str, run_id: str) -> None:
        """Refuse an experiment or run directory that is a symbolic link out of the store."""
        for path in (self.root / experiment, self.task_dir(experiment, run_id)):
            if path.is_symlink() and not _inside(path.resolve(), self.root):
                raise OrlError(
                    f"{path} is a symbolic link that leads out of the result store {self.root}: "
                    "orl writes nothing outside it; remove the link, or give --results the "
                    "directory it points to"
                )

    # --- claims: one process computes each task ------------------------------------------
    def claim(self, spec: Spec, run_id: str, key, block: bool = False) -> bool:
        """Claim a task for this process (False if another holds it and not ``block``)."""
        return acquire(self.root, task_offset(spec.name, run_id, key), block)

    def release(self, spec: Spec, run_id: str, key) -> None:
        release(self.root, task_offset(spec.name, run_id, key))

    def remove_temps(self, spec: Spec, run_id: str, key) -> None:
        """Delete a task's temporary files; only its claim's holder may (no one writes them)."""
        name = self.task_path(spec, run_id, key).name
        for tmp in self.task_dir(spec.name, run_id).glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)

    def _remove_dead_temps(self, spec: Spec, run_id: str) -> None:
        """Temporary files of writers that died: their task's claim is free."""
        files = files_of(spec)
        for tmp in self.task_dir(spec.name, run_id).glob(".*.tmp"):
            match = TASK_TEMP.fullmatch(tmp.name)
            key = files.key(match.group(1)) if match else None
            if key is None:
                continue  # not a task file's of this spec: not ours to judge
            if self.claim(spec, run_id, key):
                try:
                    self.remove_temps(spec, run_id, key)
                finally:
                    self.release(spec, run_id, key)

    def task_path(self, spec: Spec, run_id: str, key) -> Path:
        return self.task_dir(spec.name, run_id) / files_of(spec).name(key)

    def stored(self, spec: Spec, run_id: str = "main") -> dict[tuple, frozenset[str]]:
        """The methods stored per task key; a file that cannot be read whole, or whose rows
        are of another setting, is a one-line error.

        Every file is read completely (about 0.6 ms each; decoded once per ResultStore while
        its bytes stay the same, so ``open`` after ``check`` costs little), so a damaged task
        stops the run before it computes anything rather than surfacing later in ``orl
        report``; it is never recomputed over, since that would delete the user's file.
        """
        out, files, legacy = {}, files_of(spec), {}
        self._check_links(spec.name, run_id)
        for path in sorted(self.task_dir(spec.name, run_id).glob("*.parquet")):
            key = files.key(path.name)
            if key is None:
                continue
            table = self._read_task(path, files)
            if not table.num_rows:
                raise OrlError(bad_file_message(path, "empty (no result rows)"))
            methods = table.column("method").to_pylist()
            prints = table.column("spec_fingerprint").to_pylist()
            bad = foreign_prints(prints, methods, spec, legacy)
            if bad:  # e.g. files kept after a manifest was moved away
                raise OrlError(
                    f"{path} holds results of spec fingerprint {', '.join(bad)}, this spec "
                    f"has {spec.fingerprint}: use another --results directory or --run-id NEW "
                    "to keep both"
                )
            out[key] = frozenset(methods)
        return out

    def methods_in(self, spec: Spec, run_id: str, key) -> frozenset[str] | None:
        """The methods of a task's file (None: no file); for a caller holding its claim."""
        path = self.task_path(spec, run_id, key)
        if not path.exists():
            return None
        return frozenset(self._read_task(path, files_of(spec)).column("method").to_pylist())

    def write_task(self, spec: Spec, run_id: str, key, rows: list[dict]) -> None:
        """Write a task's file under its claim (taken here too, if the caller did not); a
        task that has a file (a spec grown by methods) gets its rows added to the stored ones,
        which stay as they are: the file is replaced whole, so a crash leaves the old one."""
        files = files_of(spec)
        table = pa.Table.from_pylist(rows, schema=files.schema)
        try:
            self.claim(spec, run_id, key, block=True)
            try:
                path = self.task_path(spec, run_id, key)
                if path.exists():
                    table = self._grown_table(path, files, table)
                    if table is None:
                        return
                # fsynced before the rename, so an OS crash never leaves an empty task file
                # under its name; the directory is not synced: a lost rename is only a task
                # computed again on resume (it halves the cost, benchmarks/fsync_cost.py)
                write_parquet_atomic(table, path, "results", sync_dir=False, in_memory=True)
            finally:
                self.release(spec, run_id, key)
        except OSError as exc:
            raise OrlError(f"cannot write results into {self.root}: {exc.strerror}") from None

    def _grown_table(self, path: Path, files: TaskFiles, new: pa.Table) -> pa.Table | None:
        """The stored rows of a task file, as they are (any extra columns too), then the rows
        of ``new`` whose method it lacks; None if it lacks none."""
        have = set(self._read_task(path, files).column("method").to_pylist())
        keep = [m not in have for m in new.column("method").to_pylist()]
        if not any(keep):
            return None
        try:
            old = pq.read_table(path)
        except READ_ERRORS:
            raise OrlError(bad_file_message(path, "damaged (its data cannot be read)")) from None
        old = old.replace_schema_metadata(None)
        return pa.concat_tables([old, new.filter(keep)], promote_options="default")

    def read(
        self,
        experiment: str | None = None,
        kind: TaskFiles = OFFLINE,
        empty_ok: bool = False,
    ) -> pd.DataFrame:
        """Every stored row of one kind of task file (optionally of one experiment), sorted
        by task and method; ``empty_ok``: no such file gives an empty frame, not an error."""
        if not self.root.is_dir():
            raise OrlError(f"results directory {self.root} not found: run 'orl run' first")
        pattern = f"{experiment}/*/*.parquet" if experiment else "*/*/*.parquet"
        files = _distinct_files(
            (p for p in self.root.glob(pattern) if kind.pattern.fullmatch(p.name)),
            set(self.manifest()["experiments"]),
        )
        if not files and empty_ok:
            return kind.schema.empty_table().to_pandas()
        if not files:
            raise OrlError(
                f"{self.root} holds no results: run 'orl run SPEC --results {self.root}'"
            )
        with ThreadPoolExecutor(max(1, min(4, os.cpu_count() or 1))) as pool:  # Arrow frees
            tables = list(pool.map(lambda p: self._read_task(p, kind), files))  # the
        df = pa.concat_tables(tables).to_pandas()  # GIL; errors in file order
        for col in PRINTED_COLUMNS.intersection(df.columns):  # printed by report and figures:
            df[col] = df[col].map(printable, na_action="ignore")  # no control characters
        return df.sort_values(list(kind.sort_keys), kind="stable").reset_index(drop=True)

    def _read_task(self, path: Path, files: TaskFiles = OFFLINE) -> pa.Table:
        """A task file's rows: readable, inside the store, and the task its name says. Its
        bytes are read each time, but decoded and checked again only once they change."""
        if not _inside(path.resolve(), self.root):
            raise OrlError(
                bad_file_message(path, "a symbolic link that leads out of the result store")
            )
        data = _small_file_bytes(path)
        if data is None:  # not a small regular file: read (and refused) from the path
            return self._checked_task(path, files)
        key, digest = (str(path), files.template), hashlib.blake2b(data, digest_size=16).digest()
        kept = self._tables.get(key)
        if kept is not None and kept[0] == digest:
            return kept[1]
        table = self._checked_task(path, files, data)
        self._tables[key] = (digest, table)
        return table

    def _checked_task(self, path: Path, files: TaskFiles, data: bytes | None = None):
        """A task file's rows (from ``data``, its bytes, where given), checked against its
        name and directory."""
        table = _read_task_file(path, files.schema, data)
        expect = {"experiment": path.parent.parent.name, "run_id": path.parent.name}
        key = files.key(path.name)
        expect.update((c, v) for c, v in zip(files.key_columns, key, strict=False) if c)
        for col, want in expect.items():
            if set(table.column(col).to_pylist()) - {want}:
                raise OrlError(
                    bad_file_message(
                        path,
                        f"not the file of its task (its rows have another {col} than its "
                        "name and directory say: a copied or renamed file)",
                    )
                )
        for col in ("method", "strategy"):  # what report and figures print and group by
            problem = _label_problem(table, col)
            if problem:
                raise OrlError(bad_file_message(path, problem))
        return table

    def _file_problem(self, path: Path, verify: bool, files: TaskFiles = OFFLINE) -> str | None:
        """The one-line message of what is wrong with a task file (its footer; with ``verify``
        its data too, by reading it as ``read`` does), or None."""
        if not verify:
            problem = _footer_problem(path, files.schema)
            return bad_file_message(path, problem) if problem else None
        try:
            self._read_task(path, files)  # checks the footer first
        except OrlError as exc:
            return str(exc)
        return None

    def summary(self, verify: bool = False) -> list[dict]:
        """Per (experiment, run id): tasks done/total, methods, fingerprint, unusable files
        (``summary.summary``)."""
        from .summary import summary

        return summary(self, verify)


def _footer_problem(path: Path, expected: pa.Schema = SCHEMA) -> str | None:
    """What is wrong with a task file's footer (unreadable, ``expected`` columns missing or
    of another type), or None; reads the footer only."""
    try:
        schema = pq.read_schema(path)
    except READ_ERRORS:
        return FOOTER_UNREADABLE
    return _schema_problem(schema, expected)


FOOTER_UNREADABLE = "corrupt (not readable Parquet)"


def _schema_problem(schema: pa.Schema, expected: pa.Schema) -> str | None:
    """What is wrong with a task file's columns (``expected`` ones missing or of another
    type), or None."""
    for field in expected:
        i = schema.get_field_index(field.name)  # -1 if missing or duplicated
        if i < 0 and field.name in ADDED_COLUMNS and field.name not in schema.names:
            continue  # written before the column existed: read as null
        if i < 0:
            return f"not an orl result file (no column {field.name!r})"
        if schema.field(i).type != field.type:
            got = schema.field(i).type
            return f"not an orl result file (column {field.name!r} is {got}, not {field.type})"
    return None


def _read_task_file(path: Path, schema: pa.Schema = SCHEMA, data: bytes | None = None):
    """A task file's rows (from ``data``, its bytes, where given); any Arrow or OS error is a
    one-line OrlError naming file and fix.

    The file is opened once: its footer checked (``_schema_problem``), then its data read
    whole. A file of ``schema``'s columns as orl writes them is read as it is (0.6 ms here
    against 2 ms through ``pq.read_table``, which also imports pandas); any other (columns
    added since it was written, extra ones, another order) as ``pq.read_table`` reads it to
    ``schema``. Either way the table is the same: ``schema``'s columns, without the file's
    metadata."""
    try:
        f = pq.ParquetFile(path if data is None else pa.BufferReader(data))
    except READ_ERRORS:
        raise OrlError(bad_file_message(path, FOOTER_UNREADABLE)) from None
    with f:
        try:
            problem = _schema_problem(f.schema_arrow, schema)
        except READ_ERRORS:
            problem = FOOTER_UNREADABLE
        if problem is None:
            try:
                # one thread: Arrow's pool costs more than it saves on a few rows (0.9 ms
                # against 0.4 ms here); read() reads the files on threads of its own
                table = f.read(use_threads=False).replace_schema_metadata(schema.metadata)
                if not table.schema.equals(schema, check_metadata=True):
                    source = path if data is None else pa.BufferReader(data)
                    table = pq.read_table(source, schema=schema)
                table.validate(full=True)  # bad offsets or UTF-8 would only fail later, in pandas
                return table
            except READ_ERRORS:
                problem = "damaged (its data cannot be read)"
    raise OrlError(bad_file_message(path, problem))


def _manifest_problem(m) -> str | None:
    """What is wrong with the shape of a parsed manifest, or None."""
    if not isinstance(m, dict):
        return "not a JSON object"
    version = m.get("schema_version", STORE_VERSION)  # a missing version is accepted
    if isinstance(version, bool) or not isinstance(version, int):
        return "'schema_version' is not an integer"
    if not isinstance(m.get("experiments"), dict):
        return "'experiments' is not an object"
    for key, entry in m["experiments"].items():
        problem = _entry_problem(key, entry)
        if problem:
            return f"experiment {key!r}: {problem}"
    return None


def _entry_problem(key: str, entry) -> str | None:
    """The fields of one manifest entry that open() and summary() rely on."""
    name, _, run_id = key.partition("/")
    if not is_valid_name(name) or not RUN_ID.fullmatch(run_id):
        return "the key is not '<experiment>/<run id>'"
    if not isinstance(entry, dict) or not isinstance(entry.get("fingerprint"), str):
        return "no 'fingerprint' string"
    spec = entry.get("spec")
    if not isinstance(spec, dict):
        return "no 'spec' object"
    sizes = ("obs_dims", "strategies", "methods") if spec.get("kind") == "online" else None
    for field in sizes or ("obs_dims", "ns", "methods"):
        if not isinstance(spec.get(field), list):
            return f"'spec.{field}' is not a list"
    if isinstance(spec.get("runs"), bool) or not isinstance(spec.get("runs"), int):
        return "'spec.runs' is not an integer"
    methods = entry.get("methods", [])
    if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        return "'methods' is not a list of strings"
    return None


def _label_problem(table: pa.Table, col: str) -> str | None:
    """A missing or absurdly long label in column ``col`` (a hand-edited file), or None."""
    if col not in table.column_names:
        return None
    column = table.column(col)
    if column.null_count:
        return f"edited by hand (a row has no {col})"
    import pyarrow.compute as pc

    longest = pc.max(pc.utf8_length(column)).as_py() if len(column) else 0
    if longest and longest > MAX_LABEL:
        return f"edited by hand (a {col} of {longest} characters; orl writes at most {MAX_LABEL})"
    return None


def _distinct_files(paths, known: set[str]) -> list[Path]:
    """The task files of the store's layout, each once: directories that are no experiment
    or run id (``.main-real``, the target of a link that stays inside the store) are not read,
    and two paths to one file (a link to a sibling directory) are one file, read under the
    experiment/run id the manifest knows (else at its own place)."""
    real: dict[Path, Path] = {}
    for p in sorted(paths):
        exp, run_id = p.parent.parent.name, p.parent.name
        if not (is_valid_name(exp) and RUN_ID.fullmatch(run_id)):
            continue
        target = p.resolve()
        if target in real:
            have = real[target]
            if f"{have.parent.parent.name}/{have.parent.name}" in known:
                continue
            if f"{exp}/{run_id}" not in known and p.absolute() != target:
                continue
        real[target] = p
    return sorted(real.values())


KEPT_FILE_BYTES = 1 << 24  # task files are a few kB; larger ones are read from the file


def _small_file_bytes(path: Path) -> bytes | None:
    """A regular file's bytes, up to KEPT_FILE_BYTES; None for anything else (a FIFO is
    opened without waiting for a writer and not read; a large file is left to pyarrow)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > KEPT_FILE_BYTES:
            return None
        with open(fd, "rb", buffering=0, closefd=False) as fh:
            return fh.read()
    except OSError:
        return None
    finally:
        os.close(fd)


def _inside(path: Path, root: Path) -> bool:
    """Whether a resolved path lies in the store (whose root may itself be a link)."""
    return path.is_relative_to(root.resolve())


def _write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2))
