"""rliable's aggregates of a report table, as tables: the interquartile mean of each cell's runs
with its stratified bootstrap 95 % interval, and the probability of improvement of a row over
a reference row (``aggregate.py`` computes them). One piece for both kinds of table: the online
tables (``online_aggregate.py`` picks Single task as the reference) and, with
``orl report --aggregate``, the offline ones (the reference is the column's best method).

A table's rows' runs are ``Table.samples`` (row -> a frame indexed by run, a column per table
column); each cell's bootstrap is seeded from the table, the row and the column, so the same
store gives the same numbers and a cell's interval does not depend on the other cells.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from .aggregate import REPS, iqm, probability_of_improvement_ci, stratified_bootstrap
from .cells import METRIC_TEXT, Cell, Table, fmt_n

SEED = 20211006  # the bootstrap's, with the cell's key
OFFLINE_BETTER = {"kl": "lower KL", "value": "higher value"}
OFFLINE_HIGHER = {"kl": False, "value": True}


def seed_of(key: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([SEED, zlib.crc32(key.encode())])


@dataclass
class AggregateTable(Table):
    """A table of point estimates with intervals (cells with ``std`` None)."""

    caption: str = ""
    kind: str = "iqm"
    headers: dict | None = None  # column -> header (None: the N headers of an offline table)
    row_header: str = "Method"

    sources: tuple[str, ...] = ()  # the experiments a pooled table draws on

    @property
    def description(self) -> str:
        if self.sources:  # pooled over experiments: name them all
            where = f"{', '.join(self.sources)}, {self.obs_dim}-D observations"
            return f"{self.caption} ({where})"
        return f"{self.caption} ({self.where})"

    @property
    def title(self) -> str:
        return self.description

    @property
    def label(self) -> str:
        return self.label_of(f"{self.metric}-{self.kind}")  # metric 'online' for online tables

    def column_label(self, col, latex: bool = False) -> str:
        if self.headers is None:
            return super().column_label(col, latex)
        text = self.headers[col]
        return text.replace("%", "\\%") if latex else text


def interval_cell(value: float, ci, decimals: int) -> Cell:
    c = Cell(value, None, 0, ci=ci)
    c.decimals = decimals
    return c


def aggregate_of(t: Table, rows: list, cells: dict, kind: str, caption: str, headers=None):
    """An AggregateTable of ``t``'s columns (and its experiment, observations, tie rule)."""
    a = AggregateTable(t.experiment, t.run_id, t.obs_dim, t.metric, None, list(rows), [], {})
    a.ns, a.cells, a.ties, a.kind, a.caption = list(t.ns), cells, t.ties, kind, caption
    a.headers = headers
    return a


def iqm_cells(t: Table, key: str, decimals, reps: int = REPS) -> dict:
    """(row, column) -> IQM [95 % stratified bootstrap interval] of the cell's runs;
    ``decimals(column)``; ``key``: the table's part of every cell's seed."""
    cells = {}
    for r in t.methods:
        for col in t.ns:
            x = t.samples[r][col].dropna().to_numpy()
            if len(x) < 1:
                continue
            seed = seed_of(f"{key}|iqm|{r}|{col}")
            value, ci = stratified_bootstrap(x, iqm, reps=reps, seed=seed)
            c = interval_cell(value, ci, decimals(col))
            c.count = len(x)
            cells[(r, col)] = c
    return cells


def improvement_cells(t: Table, refs: dict, higher, key: str, reps: int = REPS) -> dict:
    """(row, column) -> P(row better than refs[(row, column)]) [95 % interval] over their
    runs; ``higher(column)``: whether higher is better there (else the scores are negated)."""
    cells = {}
    for (r, col), ref in refs.items():
        sign = 1.0 if higher(col) else -1.0  # higher scores are better for P(X > Y)
        x = sign * t.samples[r][col].dropna().to_numpy()
        y = sign * t.samples[ref][col].dropna().to_numpy()
        if not len(x) or not len(y):
            continue
        seed = seed_of(f"{key}|poi|{r}|{col}")
        p, ci = probability_of_improvement_ci(x, y, reps=reps, seed=seed)
        cells[(r, col)] = interval_cell(p, ci, 2)
    return cells


def iqm_note(reps: int) -> str:
    return (
        "IQM: the mean of the middle 50 % of the runs' scores (scipy.stats.trim_mean, 25 % cut "
        "at each end), rliable's aggregate; interval: the percentile interval of "
        f"{reps} stratified bootstrap replicates (the runs resampled within each task; one "
        "world here, so one task). Columns as in the table above."
    )


def improvement_note(reps: int, better: str) -> str:
    """``better``: what a better score is, said in the note's parenthesis."""
    return (
        "P(X better than Y): over all pairs (a run of X, a run of Y), 1 if X's is better "
        f"({better}), 1/2 if tied, 0 otherwise, "
        "averaged (the Mann-Whitney statistic / (n_X n_Y), rliable's probability of "
        "improvement); 0.5: no difference; interval: the percentile interval of "
        f"{reps} replicates resampling X's and Y's runs independently within each task."
    )


# --- the offline tables (orl report --aggregate) -------------------------------------------
def _key(t: Table) -> str:
    return f"{t.experiment}|{t.run_id}|{t.obs_dim}|{t.metric}"


def _metric_text(t: Table) -> str:
    text = METRIC_TEXT[t.metric]
    return f"{text[0].upper()}{text[1:]}"


def _of_table(t: Table) -> str:
    return f", the runs of Table {t.paper_table}" if t.paper_table else ""


def offline_iqm_table(t: Table, reps: int = REPS) -> AggregateTable:
    """Interquartile mean [95 % stratified bootstrap interval] of every cell of ``t``."""
    cells = iqm_cells(t, _key(t), lambda col: 3, reps)
    caption = (
        f"{_metric_text(t)}: interquartile mean [95 % stratified bootstrap interval] over "
        f"runs{_of_table(t)}"
    )
    a = aggregate_of(t, t.methods, cells, "iqm", caption)
    a.notes = [iqm_note(reps)]
    return a


def column_best(t: Table) -> dict:
    """column -> the method marked best there (the bolding's: by mean, ties to the earlier)."""
    return {n: m for (m, n), c in t.cells.items() if c.best}


def offline_improvement_table(t: Table, reps: int = REPS) -> AggregateTable | None:
    """P(method better than the column's best) [95 % interval]; None with one method."""
    if len(t.methods) < 2:
        return None
    best = column_best(t)
    refs = {(m, n): best[n] for n in t.ns if n in best for m in t.methods if m != best[n]}
    higher = OFFLINE_HIGHER[t.metric]
    cells = improvement_cells(t, refs, lambda col: higher, _key(t), reps)
    caption = (
        f"{_metric_text(t)}: probability of improvement over the column's best method, "
        f"P(X better than Y) [95 % interval]{_of_table(t)}"
    )
    a = aggregate_of(t, t.methods, cells, "poi", caption)
    ys = "; ".join(f"{fmt_n(n)} {best[n]}" for n in t.ns if n in best)
    a.notes = [
        f"Y: the best method of each column by mean, as bold takes it (its own cell –): {ys}.",
        improvement_note(reps, OFFLINE_BETTER[t.metric]),
    ]
    return a


def offline_aggregates(t: Table, reps: int = REPS) -> list[AggregateTable]:
    """The IQM table of an offline table, and its improvement table (with two methods or more)."""
    poi = offline_improvement_table(t, reps)
    return [offline_iqm_table(t, reps)] + ([poi] if poi is not None else [])


__all__ = [
    "AggregateTable",
    "column_best",
    "improvement_cells",
    "improvement_note",
    "interval_cell",
    "iqm_cells",
    "iqm_note",
    "aggregate_of",
    "offline_aggregates",
    "offline_improvement_table",
    "offline_iqm_table",
    "seed_of",
]
