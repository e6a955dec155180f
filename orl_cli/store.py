"""The result store: a directory of Parquet files, one per finished task (docs/formats.md).

Layout: ``DIR/manifest.json`` (schema version; per experiment and run id, the spec and its
fingerprint) and ``DIR/<experiment>/<run_id>/d<obs_dim>-n<N>-r<run>.parquet``, each holding one
row per method. Files are written to a dot-named temporary file in the same directory and moved
into place with ``os.replace``, so readers (who only look at ``*.parquet``) never see a partial
file; a task whose file exists is done and is never recomputed.
"""

from __future__ import annotations

import json
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .datasets import write_parquet_atomic, write_text_atomic
from .errors import OrlError
from .experiments import Spec, is_valid_name

STORE_VERSION = 1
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

    def name(self, key) -> str:
        return self.template.format(*key)


OFFLINE = TaskFiles(
    TASK_FILE,
    "d{0}-n{1}-r{2}.parquet",
    SCHEMA,
    ("experiment", "run_id", "obs_dim", "n", "run", "method"),
)


def files_of(spec) -> TaskFiles:
    return getattr(spec, "task_files", OFFLINE)


def files_of_entry(spec: dict) -> TaskFiles:
    """The task files of a manifest entry's spec (by its ``kind``)."""
    if spec.get("kind") == "online":
        from .online_store import ONLINE_FILES

        return ONLINE_FILES
    return OFFLINE


# what pyarrow raises on a damaged file (bytes in the footer's names: UnicodeDecodeError)
READ_ERRORS = (pa.ArrowException, OSError, UnicodeDecodeError)
# a letter or digit first: '.', '..' and dot-names would put task files outside DIR/<exp>/
RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class ResultStore:
    """A results directory; ``open`` checks that a spec may write into it."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def manifest(self) -> dict:
        if not self.manifest_path.exists():
            return {"schema_version": STORE_VERSION, "experiments": {}}
        try:
            m = json.loads(self.manifest_path.read_text())
        except OSError as exc:
            raise OrlError(f"cannot read {self.manifest_path}: {exc.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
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

    def check(self, spec: Spec, run_id: str = "main") -> set[tuple[int, int, int]]:
        """Everything ``open`` refuses, without writing: the run id, the manifest's fingerprint
        and every task file (``done``). Returns the finished task keys."""
        self._check_fingerprint(spec, run_id)
        return self.done(spec, run_id)

    def _check_fingerprint(self, spec: Spec, run_id: str) -> dict | None:
        """The manifest entry of (experiment, run_id), if any; refuse another fingerprint."""
        if not RUN_ID.fullmatch(run_id):
            raise OrlError(
                f"run id {run_id!r}: start with a letter or digit, then use letters, digits, "
                "'.', '_' or '-' (e.g. --run-id seed8)"
            )
        key = f"{spec.name}/{run_id}"
        have = self.manifest()["experiments"].get(key)
        if have and have["fingerprint"] != spec.fingerprint:
            raise OrlError(
                f"{self.root} holds {key} results of spec fingerprint {have['fingerprint']}, "
                f"this spec has {spec.fingerprint}: use another --results directory or "
                f"--run-id NEW to keep both"
            )
        return have

    def open(self, spec: Spec, run_id: str = "main") -> set[tuple[int, int, int]]:
        """Register the spec under (experiment, run_id) once ``check`` found nothing against
        it (so a refused run leaves the manifest as it was); returns the finished task keys."""
        done = self.check(spec, run_id)
        m = self.manifest()
        key = f"{spec.name}/{run_id}"
        have = m["experiments"].get(key)
        try:
            self.task_dir(spec.name, run_id).mkdir(parents=True, exist_ok=True)
            for stale in self.task_dir(spec.name, run_id).glob(".*.tmp"):
                stale.unlink()
            entry = {"fingerprint": spec.fingerprint, "spec": spec.to_dict()}
            if have:  # keep the largest run count asked for, so summaries show it
                entry["spec"]["runs"] = max(have["spec"]["runs"], spec.runs)
            m["experiments"][key] = entry
            _write_json_atomic(self.manifest_path, m)  # also proves the store is writable
        except OSError as exc:
            raise OrlError(f"cannot write results into {self.root}: {exc.strerror}") from None
        return done

    def task_path(self, spec: Spec, run_id: str, key) -> Path:
        return self.task_dir(spec.name, run_id) / files_of(spec).name(key)

    def done(self, spec: Spec, run_id: str = "main") -> set[tuple[int, int, int]]:
        """Keys of finished tasks; a file that cannot be read whole is a one-line error.

        Every file is read completely (about 2 ms each), so a damaged task stops the run before
        it computes anything rather than surfacing later in ``orl report``; it is never
        recomputed over, since that would delete the user's file.
        """
        out, files = set(), files_of(spec)
        for path in sorted(self.task_dir(spec.name, run_id).glob("*.parquet")):
            match = files.pattern.fullmatch(path.name)
            if not match:
                continue
            table = _read_task_file(path, files.schema)
            prints = set(table.column("spec_fingerprint").to_pylist())
            if not prints:
                raise OrlError(_bad_file_message(path, "empty (no result rows)"))
            if prints != {spec.fingerprint}:  # e.g. files kept after a manifest was moved away
                raise OrlError(
                    f"{path} holds results of spec fingerprint "
                    f"{', '.join(sorted(map(str, prints)))}, this spec has {spec.fingerprint}: "
                    "use another --results directory or --run-id NEW to keep both"
                )
            out.add(tuple(int(x) for x in match.groups()))
        return out

    def write_task(self, spec: Spec, run_id: str, key, rows: list[dict]) -> None:
        table = pa.Table.from_pylist(rows, schema=files_of(spec).schema)
        try:
            write_parquet_atomic(table, self.task_path(spec, run_id, key), "results")
        except OSError as exc:
            raise OrlError(f"cannot write results into {self.root}: {exc.strerror}") from None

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
        files = sorted(p for p in self.root.glob(pattern) if kind.pattern.fullmatch(p.name))
        if not files and empty_ok:
            return kind.schema.empty_table().to_pandas()
        if not files:
            raise OrlError(
                f"{self.root} holds no results: run 'orl run SPEC --results {self.root}'"
            )
        with ThreadPoolExecutor(max(1, min(4, os.cpu_count() or 1))) as pool:  # Arrow frees
            tables = list(pool.map(lambda p: _read_task_file(p, kind.schema), files))  # the
        df = pa.concat_tables(tables).to_pandas()  # GIL; errors in file order
        return df.sort_values(list(kind.sort_keys), kind="stable").reset_index(drop=True)

    def summary(self, verify: bool = False) -> list[dict]:
        """Per (experiment, run id): tasks done/total, methods, fingerprint, unusable files.

        A task counts as done only if its footer reads and has the SCHEMA columns (cheap: the
        footer only), and with ``verify`` only if its data read too (as ``read`` does); the
        others are listed under ``unusable`` with what is wrong.
        """
        rows = []
        for key, entry in sorted(self.manifest()["experiments"].items()):
            name, run_id = key.split("/", 1)
            spec = entry["spec"]
            kind = files_of_entry(spec)
            sizes = [spec[k] for k in ("obs_dims", "ns", "strategies") if k in spec]
            if kind is not OFFLINE:  # online tasks: obs_dims x methods x strategies x runs
                sizes.append(spec["methods"])
            total = spec["runs"] * math.prod(len(x) for x in sizes)
            files = sorted(
                p
                for p in self.task_dir(name, run_id).glob("*.parquet")
                if kind.pattern.fullmatch(p.name)
            )
            problems = [q for p in files if (q := _file_problem(p, verify, kind.schema))]
            rows.append(
                {
                    "experiment": name,
                    "run_id": run_id,
                    "done": len(files) - len(problems),
                    "total": total,
                    "methods": spec["methods"],
                    "fingerprint": entry["fingerprint"],
                    "unusable": problems,
                }
            )
        return rows


def _footer_problem(path: Path, expected: pa.Schema = SCHEMA) -> str | None:
    """What is wrong with a task file's footer (unreadable, ``expected`` columns missing or
    of another type), or None; reads the footer only."""
    try:
        schema = pq.read_schema(path)
    except READ_ERRORS:
        return "corrupt (not readable Parquet)"
    for field in expected:
        i = schema.get_field_index(field.name)  # -1 if missing or duplicated
        if i < 0:
            return f"not an orl result file (no column {field.name!r})"
        if schema.field(i).type != field.type:
            got = schema.field(i).type
            return f"not an orl result file (column {field.name!r} is {got}, not {field.type})"
    return None


def _bad_file_message(path: Path, problem: str) -> str:
    return (
        f"{path} is {problem}: move it away or delete it, then rerun 'orl run' to recompute "
        "that task; nothing else is lost"
    )


def _file_problem(path: Path, verify: bool, schema: pa.Schema = SCHEMA) -> str | None:
    """The one-line message of what is wrong with a task file (its footer; with ``verify``
    its data too, by reading it as ``read`` does), or None."""
    if not verify:
        problem = _footer_problem(path, schema)
        return _bad_file_message(path, problem) if problem else None
    try:
        _read_task_file(path, schema)  # checks the footer first
    except OrlError as exc:
        return str(exc)
    return None


def _read_task_file(path: Path, schema: pa.Schema = SCHEMA) -> pa.Table:
    """A task file's rows; any Arrow or OS error is a one-line OrlError naming file and fix."""
    problem = _footer_problem(path, schema)
    if problem is None:
        try:
            table = pq.read_table(path, schema=schema)
            table.validate(full=True)  # bad offsets or UTF-8 would only fail later, in pandas
            return table
        except READ_ERRORS:
            problem = "damaged (its data cannot be read)"
    raise OrlError(_bad_file_message(path, problem))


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
    return None


def _write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2))
