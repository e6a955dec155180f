"""The result store: a directory of Parquet files, one per finished task (docs/formats.md).

Layout: ``DIR/manifest.json`` (schema version; per experiment and run id, the spec and its
fingerprint) and ``DIR/<experiment>/<run_id>/d<obs_dim>-n<N>-r<run>.parquet``, each holding one
row per method. Files are written to a dot-named temporary file in the same directory and moved
into place with ``os.replace``, so readers (who only look at ``*.parquet``) never see a partial
file; a task whose file exists is done and is never recomputed.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .datasets import write_parquet_atomic
from .errors import OrlError
from .experiments import Spec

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
RUN_ID = re.compile(r"[A-Za-z0-9_.-]+")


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
            m["experiments"]  # noqa: B018 - shape check
        except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError):
            raise OrlError(
                f"{self.manifest_path}: corrupt store manifest; move it away and "
                "rerun (finished task files are kept)"
            ) from None
        if m.get("schema_version", 0) > STORE_VERSION:
            raise OrlError(f"{self.manifest_path}: written by a newer orl; upgrade orl")
        return m

    def task_dir(self, experiment: str, run_id: str) -> Path:
        return self.root / experiment / run_id

    def open(self, spec: Spec, run_id: str = "main") -> None:
        """Register the spec under (experiment, run_id); refuse a different fingerprint."""
        if not RUN_ID.fullmatch(run_id):
            raise OrlError(f"run id {run_id!r}: use letters, digits, '.', '_' or '-'")
        m = self.manifest()
        key = f"{spec.name}/{run_id}"
        have = m["experiments"].get(key)
        if have and have["fingerprint"] != spec.fingerprint:
            raise OrlError(
                f"{self.root} holds {key} results of spec fingerprint {have['fingerprint']}, "
                f"this spec has {spec.fingerprint}: use another --results directory or "
                f"--run-id NEW to keep both"
            )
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

    def task_path(self, spec: Spec, run_id: str, key) -> Path:
        d, n, r = key
        return self.task_dir(spec.name, run_id) / f"d{d}-n{n}-r{r}.parquet"

    def done(self, spec: Spec, run_id: str = "main") -> set[tuple[int, int, int]]:
        """Keys of finished tasks; a file that is not readable Parquet is a one-line error."""
        out = set()
        for path in sorted(self.task_dir(spec.name, run_id).glob("*.parquet")):
            match = TASK_FILE.fullmatch(path.name)
            if not match:
                continue
            _check_file(path)
            out.add(tuple(int(x) for x in match.groups()))
        return out

    def write_task(self, spec: Spec, run_id: str, key, rows: list[dict]) -> None:
        table = pa.Table.from_pylist(rows, schema=SCHEMA)
        try:
            write_parquet_atomic(table, self.task_path(spec, run_id, key), "results")
        except OSError as exc:
            raise OrlError(f"cannot write results into {self.root}: {exc.strerror}") from None

    def read(self, experiment: str | None = None) -> pd.DataFrame:
        """Every stored row (optionally of one experiment), sorted by task and method."""
        if not self.root.is_dir():
            raise OrlError(f"results directory {self.root} not found: run 'orl run' first")
        pattern = f"{experiment}/*/*.parquet" if experiment else "*/*/*.parquet"
        files = sorted(p for p in self.root.glob(pattern) if TASK_FILE.fullmatch(p.name))
        if not files:
            raise OrlError(
                f"{self.root} holds no results: run 'orl run SPEC --results {self.root}'"
            )
        tables = []
        for p in files:
            _check_file(p)
            tables.append(pq.read_table(p, schema=SCHEMA))
        df = pa.concat_tables(tables).to_pandas()
        keys = ["experiment", "run_id", "obs_dim", "n", "run", "method"]
        return df.sort_values(keys, kind="stable").reset_index(drop=True)

    def summary(self) -> list[dict]:
        """Per (experiment, run id): tasks done/total, methods, fingerprint."""
        rows = []
        for key, entry in sorted(self.manifest()["experiments"].items()):
            name, run_id = key.split("/", 1)
            spec = entry["spec"]
            total = len(spec["obs_dims"]) * len(spec["ns"]) * spec["runs"]
            files = [
                p
                for p in self.task_dir(name, run_id).glob("*.parquet")
                if TASK_FILE.fullmatch(p.name)
            ]
            rows.append(
                {
                    "experiment": name,
                    "run_id": run_id,
                    "done": len(files),
                    "total": total,
                    "methods": spec["methods"],
                    "fingerprint": entry["fingerprint"],
                }
            )
        return rows


def _check_file(path: Path) -> None:
    try:
        meta = pq.read_metadata(path)
    except (pa.ArrowException, OSError):
        raise OrlError(
            f"{path} is corrupt (not readable Parquet): delete it and run again "
            "to recompute that task; nothing else is lost"
        ) from None
    if not set(SCHEMA.names) <= set(meta.schema.names):
        raise OrlError(f"{path} is not an orl result file (columns differ): move it away")


def _write_json_atomic(path: Path, obj) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(obj, fh, indent=2)
    os.replace(tmp, path)
