"""The paper's published tables (``data/paper/published_tables.csv``), read and checked."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from orl_cli.errors import OrlError
from orl_cli.utils.plaintext import printable
from orl_cli.utils.resources import data_path

DEFAULT_PAPER_CSV = data_path("paper", "published_tables.csv")
PAPER_CSV_COLUMNS = ("table", "obs_dim", "metric", "method", "N", "mean", "std")
PAPER_RUNS = 50
PAPER_OPTIMAL_VALUE = 0.799  # the text of section 5.1 (not in the published tables)
METRICS = ("kl", "value")


def load_published(path: str | Path | None = None) -> pd.DataFrame:
    """Read the published tables CSV (columns table,obs_dim,metric,method,N,mean,std)."""
    p = Path(path) if path is not None else DEFAULT_PAPER_CSV
    if p.is_dir():
        raise OrlError(f"published tables {p} is a directory: give --paper CSV (a file)")
    if not p.is_file():
        raise OrlError(
            f"published tables {p} not found: give --paper CSV (columns "
            f"{','.join(PAPER_CSV_COLUMNS)}) or --no-paper"
        )
    try:
        df = pd.read_csv(p, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise OrlError(f"{p}: not a readable CSV ({reason})") from None
    missing = [c for c in PAPER_CSV_COLUMNS if c not in df.columns]
    if missing:
        raise OrlError(
            f"{p}: missing column(s) {', '.join(missing)}; expected {','.join(PAPER_CSV_COLUMNS)}"
        )
    df = df[list(PAPER_CSV_COLUMNS)].copy()
    for col, kind in (("table", int), ("obs_dim", int), ("N", int), ("mean", float)):
        df[col] = _numeric_column(df[col], col, kind, p)
    df["std"] = _numeric_column(df["std"], "std", float, p, allow_empty=True)
    df["method"] = df["method"].str.strip().map(printable)
    df["metric"] = df["metric"].str.strip()
    bad = sorted(set(df["metric"]) - set(METRICS))
    if bad:
        raise OrlError(f"{p}: unknown metric {bad[0]!r} (use {' or '.join(METRICS)})")
    dup = df.duplicated(["table", "method", "N"])
    if dup.any():
        r = df[dup].iloc[0]
        raise OrlError(f"{p}: table {r['table']} lists {r['method']} at N = {r['N']} twice")
    return df.sort_values(["table", "method", "N"], kind="stable").reset_index(drop=True)


def _numeric_column(col: pd.Series, name: str, kind, path: Path, allow_empty=False):
    out = []
    for i, text in enumerate(col, start=2):
        text = str(text).strip()
        if allow_empty and text == "":
            out.append(math.nan)
            continue
        try:
            v = kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
        except ValueError:
            raise OrlError(f"{path}: line {i}: {name} {text!r} is not a number") from None
        if kind is float and not math.isfinite(v):
            raise OrlError(f"{path}: line {i}: {name} {text!r} is not a finite number")
        out.append(v)
    return pd.Series(out, index=col.index, dtype="int64" if kind is int else "float64")
