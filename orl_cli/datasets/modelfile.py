"""Fitted transition models as Parquet: one row per (state, action, next_state) with prob.

File metadata (key ``orl.model``) holds JSON: method, chosen parameters, tool version and the
world fingerprint, so that a model is never evaluated against another world by mistake.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from orl_cli.errors import OrlError
from orl_cli.utils.arrow import column_as_float
from orl_cli.utils.parquet import int_column, json_metadata, read_parquet, write_parquet_atomic
from orl_cli.version import __version__
from orl_cli.world.worlds import World

META_MODEL = b"orl.model"


def write_model(
    path: str | Path, world: World, outcome_probs: np.ndarray, method: str, params: dict
):
    """Write (n_learnable, A, K) outcome probabilities as next-state rows."""
    shape = (world.n_learnable, world.n_actions, world.n_outcomes)
    probs = world.merge_outcomes(np.asarray(outcome_probs).reshape(shape))
    li, a, o = np.nonzero(probs > 0)
    table = pa.table(
        {
            "state": pa.array(world.learnable_states[li], pa.int64()),
            "action": pa.array(a, pa.int64()),
            "next_state": pa.array(world.outcome_next_state[li, o], pa.int64()),
            "prob": pa.array(probs[li, a, o], pa.float64()),
        }
    )
    meta = {"method": method, "params": params, "version": __version__, "world": world.fingerprint}
    table = table.replace_schema_metadata({META_MODEL: json.dumps(meta).encode()})
    try:
        write_parquet_atomic(table, Path(path), "model")
    except OSError as exc:
        raise OrlError(f"cannot write model file {path}: {exc.strerror}") from None


def read_model(path: str | Path, world: World):
    """Read a model file for ``world``; returns ((n_learnable, A, K) probs, metadata)."""
    path = Path(path)
    t = read_parquet(path)
    meta = json_metadata(t, META_MODEL, path)
    if meta.get("world") not in (None, world.fingerprint):
        raise OrlError(
            f"{path}: the model was fitted on another world than this dataset's "
            "(fingerprints differ): fit it again on this dataset"
        )
    s, a, s2 = (int_column(t, c, path) for c in ("state", "action", "next_state"))
    if "prob" not in t.column_names:
        raise OrlError(f"{path}: missing column 'prob'")
    ptype = t.column("prob").type
    if not (pa.types.is_floating(ptype) or pa.types.is_integer(ptype)):
        raise OrlError(f"{path}: column 'prob' must hold numbers, found {ptype}")
    p = column_as_float(t.column("prob"))
    if not np.isfinite(p).all() or (p < 0).any():
        raise OrlError(f"{path}: column 'prob' must hold finite non-negative numbers")
    li = world.learnable_index[np.clip(s, 0, world.n_states - 1)]
    o = world.outcome_of(s, s2)
    if ((s < 0) | (s >= world.n_states) | (li < 0)).any() or (
        (a < 0) | (a >= world.n_actions)
    ).any():
        raise OrlError(f"{path}: columns 'state'/'action' name pairs this world cannot learn")
    if (o < 0).any():
        raise OrlError(f"{path}: column 'next_state' holds cells not next to their state")
    probs = np.zeros((world.n_learnable, world.n_actions, world.n_outcomes))
    np.add.at(probs, (li, a, o), p)
    sums = probs.sum(axis=2)
    if not np.allclose(sums, 1.0, atol=1e-6):
        bad = int(np.sum(~np.isclose(sums, 1.0, atol=1e-6)))
        raise OrlError(
            f"{path}: {bad} state-action pair(s) missing or not summing to 1: "
            "a model must cover every learnable pair of the dataset's world"
        )
    return probs, meta
