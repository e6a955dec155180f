"""Online rows of the result store (docs/formats.md): one task file per agent run.

An online experiment's task is one agent run, key ``(obs_dim, method index, strategy index,
run)``, file ``DIR/<experiment>/<run_id>/d<obs_dim>-m<i>-s<j>-r<run>.parquet`` (indices into
the spec's ``methods`` and ``strategies``), one row per checkpoint. The store's writing,
resuming and checks (``store.py``) are those of the offline task files.
"""

from __future__ import annotations

import json
import re

import pyarrow as pa

from . import __version__
from .store import TaskFiles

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
    ]
)
ONLINE_TIMING_COLUMNS = ("fit_seconds", "plan_seconds")
ONLINE_FILES = TaskFiles(
    re.compile(r"d(\d+)-m(\d+)-s(\d+)-r(\d+)\.parquet"),
    "d{0}-m{1}-s{2}-r{3}.parquet",
    ONLINE_SCHEMA,
    ("experiment", "run_id", "obs_dim", "method", "strategy", "run", "step"),
    ("obs_dim", None, None, "run"),  # the method and strategy indices: no column holds them
)


def online_rows(run, *, experiment, run_id, obs_kind, obs_dim, run_index, data_seed, print_):
    """The rows of one agent run (an ``online.AgentRun``), one per checkpoint."""
    warnings = "; ".join(run.warnings) or None
    rows = []
    for c in run.checkpoints:
        rows.append(
            {
                "experiment": experiment,
                "run_id": run_id,
                "obs_kind": obs_kind,
                "obs_dim": obs_dim,
                "run": run_index,
                "method": run.method,
                "strategy": run.strategy,
                "step": c.step,
                "episodes": c.episodes,
                "value": c.value,
                "optimal_value": run.optimal_value,
                "kl": c.kl,
                "discounted_return": c.discounted_return,
                "regret": c.regret,
                "refits": c.refits,
                "effective_count": c.effective_count,
                "params": json.dumps(c.params, sort_keys=True),
                "converged": c.converged,
                "warnings": warnings,
                "data_seed": data_seed,
                "fit_seconds": c.fit_seconds,
                "plan_seconds": c.plan_seconds,
                "version": __version__,
                "spec_fingerprint": print_,
            }
        )
    return rows


def online_table(rows: list[dict]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=ONLINE_SCHEMA)


__all__ = ["ONLINE_FILES", "ONLINE_SCHEMA", "ONLINE_TIMING_COLUMNS", "online_rows", "online_table"]
