"""``orl results``: what a result store holds, per experiment and run id, from its manifest
and the footers (and method columns) of its task files."""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow.parquet as pq

from .growth import entry_methods
from .taskfiles import OFFLINE, READ_ERRORS, bad_file_message, files_of_entry


def summary(store, verify: bool = False) -> list[dict]:
    """Per (experiment, run id): tasks done/total, methods (the last spec's, and every
    method stored), fingerprint, unusable files.

    A task counts as done only if its footer reads and has the SCHEMA columns (cheap: the
    footer only; offline tasks also read their method column, since a task counts as done
    only once it holds every method of the spec), and with ``verify`` only if its data read
    too (as ``read`` does); the others are listed under ``unusable`` with what is wrong.
    """
    rows = []
    for key, entry in sorted(store.manifest()["experiments"].items()):
        name, run_id = key.split("/", 1)
        spec = entry["spec"]
        kind = files_of_entry(spec)
        sizes = [spec[k] for k in ("obs_dims", "ns", "strategies") if k in spec]
        if kind is not OFFLINE:  # online tasks: obs_dims x methods x strategies x runs
            sizes.append(spec["methods"])
        files = sorted(
            p
            for p in store.task_dir(name, run_id).glob("*.parquet")
            if kind.pattern.fullmatch(p.name)
        )
        done, problems = _count(store, files, spec, kind, verify)
        rows.append(
            {
                "experiment": name,
                "run_id": run_id,
                "done": done,
                "total": spec["runs"] * math.prod(len(x) for x in sizes),
                "methods": spec["methods"],
                "stored_methods": entry_methods(entry),
                "fingerprint": entry["fingerprint"],
                "unusable": problems,
            }
        )
    return rows


def _count(store, files: list[Path], spec: dict, kind, verify: bool) -> tuple[int, list[str]]:
    """(tasks of ``spec`` done, the messages of unusable files) of an entry's task files."""
    done, problems = 0, []
    for p in files:
        q = store._file_problem(p, verify, kind)
        if q is None and kind is OFFLINE:
            if not _in_spec(kind.key(p.name), spec):
                continue  # e.g. N values a later spec leaves out: not of this total
            q, held = _methods_problem(p)
            if q is None and not set(spec["methods"]) <= held:
                continue  # a task yet to grow by a method is not done
        if q:
            problems.append(q)
        else:
            done += 1
    return done, problems


def _in_spec(key: tuple[int, ...], spec: dict) -> bool:
    """Whether an offline task key is one of a manifest entry's spec's tasks."""
    d, n, r = key
    return d in spec["obs_dims"] and n in spec["ns"] and r < spec["runs"]


def _methods_problem(path: Path) -> tuple[str | None, set]:
    """(what is wrong, None if nothing; the methods) of a task file's method column."""
    try:
        return None, set(pq.read_table(path, columns=["method"]).column(0).to_pylist())
    except READ_ERRORS:
        return bad_file_message(path, "damaged (its data cannot be read)"), set()
