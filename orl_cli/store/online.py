"""Online rows of the result store (docs/formats.md): one task file per agent run.

An online experiment's task is one agent run, key ``(obs_dim, method index, strategy index,
run)``, file ``DIR/<experiment>/<run_id>/d<obs_dim>-m<i>-s<j>-r<run>.parquet`` (indices into
the spec's ``methods`` and ``strategies``), one row per checkpoint. The store's writing,
resuming and checks (``results.py``) are those of the offline task files.
"""

from __future__ import annotations

import json

import pyarrow as pa

from orl_cli.version import __version__

from .taskfiles import ONLINE_SCHEMA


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
                "return_shortfall": c.return_shortfall,
            }
        )
    return rows


def online_table(rows: list[dict]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=ONLINE_SCHEMA)


__all__ = ["online_rows", "online_table"]
