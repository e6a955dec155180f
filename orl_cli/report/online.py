"""Tables of online experiments (``kind = "online"``) from a result store.

One table per (experiment, run id, observation dimension); a row per method and strategy; the
columns are the exact value from S of the greedy policy at chosen step counts (the spec's
``report_steps``), the steps until that value stays within 5 % and 1 % of the optimum, and at
the end of the budget two different "regrets", named for what they are: the greedy policy's
*value gap* (sum over steps of V* minus its value, the area between the optimum and the
learning curve) and the acting agent's *return shortfall* per episode (the mean over its
finished episodes of V* minus the discounted return it collected). Cells are mean ± std
over runs and bold follows the offline tables' rule (``report.mark_column``: the best row of
each column and every row not significantly different from it, paired t-test over runs by
default, the same ``correction``); every agent of a run shares its seed, so rows are paired
by run. A run whose value never stays within the band counts as the whole budget (censored),
and a note lists how many runs of each row are. A note names the columns a bold does not
resolve (``_unresolved``). rliable's aggregates of these tables are in ``online_aggregate.py``.

The tables are ``report.Table`` objects, rendered by ``report.render`` like the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from orl_cli.online.agent import steps_to_within

from .cells import Cell, Table
from .ordering import order_methods
from .significance import (
    GAP_FLAG,
    bootstrap_ci,
    correction_text,
    mark_column,
    smallest_rank_p,
    sure_level,
    unresolved_bold,
    unresolved_item,
)

WITHIN_PCT = (5, 1)
HIGHER = {"value": True, "steps_to": False, "value_gap": False, "shortfall": False}
DECIMALS = {"value": 3, "steps_to": 0, "value_gap": 1, "shortfall": 3}


@dataclass
class OnlineTable(Table):
    """A report.Table whose columns are (kind, x): ('value', step), ('steps_to', pct),
    ('value_gap', None), ('shortfall', None); its rows are 'method, strategy'."""

    budget: int = 0
    censored: dict | None = None  # (row, pct) -> runs that never stayed within
    spec: dict | None = None

    @property
    def description(self) -> str:
        return (
            "Online learning: value from S of the greedy policy after t steps (higher is "
            "better), steps until it stays within 5 % / 1 % of the optimum, the greedy "
            "policy's value gap and the acting agent's return shortfall per episode (lower "
            f"is better) ({self.where})"
        )

    @property
    def title(self) -> str:
        return self.description

    @property
    def label(self) -> str:
        return self.label_of("online")

    def column_label(self, col, latex: bool = False) -> str:
        kind, x = col
        if kind == "value":
            return f"value @ {x}"
        if kind == "steps_to":
            return f"steps to {x}\\%" if latex else f"steps to {x}%"
        if kind == "value_gap":
            return f"value gap @ {self.budget}"
        return "shortfall / episode"


def with_shortfall(df: pd.DataFrame) -> tuple[pd.DataFrame, bool]:
    """``df`` with ``return_shortfall`` filled where a store written before orl recorded it
    has none: episodes x V* - the discounted return collected, which also counts the
    rewards of the episode in progress so far, so it is the exact shortfall when only
    terminal transitions pay (the paper's world: +1 at G, -1 at an edge); True if filled."""
    missing = df["return_shortfall"].isna() if "return_shortfall" in df else None
    if missing is not None and not missing.any():
        return df, False
    df = df.copy()
    derived = df["episodes"] * df["optimal_value"] - df["discounted_return"]
    df["return_shortfall"] = derived if missing is None else df["return_shortfall"].fillna(derived)
    return df, True


def run_summaries(df: pd.DataFrame, steps: list[int]) -> pd.DataFrame:
    """One row per agent run: its value at ``steps``, steps to 5 % / 1 %, and at the end the
    greedy policy's value gap and the agent's return shortfall per finished episode (NaN for
    a store written before orl recorded it, or no finished episode)."""
    keys = ["experiment", "run_id", "obs_dim", "method", "strategy", "run"]
    out = []
    for key, g in df.sort_values(keys + ["step"], kind="stable").groupby(keys, sort=True):
        g = g.drop_duplicates("step")
        st, val = g["step"].to_numpy(), g["value"].to_numpy(dtype=float)
        opt, budget = float(g["optimal_value"].iloc[0]), int(st[-1])
        row = dict(zip(keys, key, strict=True), budget=budget, optimal=opt)
        row[("value_gap", None)] = float(g["regret"].iloc[-1])
        episodes = int(g["episodes"].iloc[-1])
        short = g["return_shortfall"].iloc[-1] if "return_shortfall" in g else None
        row[("shortfall", None)] = (
            float(short) / episodes
            if episodes and short is not None and pd.notna(short)
            else math.nan
        )
        for s in steps:  # the value in force at step s: the last checkpoint at or before it
            i = np.searchsorted(st, s, side="right") - 1
            row[("value", s)] = float(val[i]) if i >= 0 and s <= budget else math.nan
        for pct in WITHIN_PCT:
            reached = steps_to_within(st, val, opt, pct / 100)
            row[("reached", pct)] = reached is not None
            row[("steps_to", pct)] = float(budget if reached is None else reached)
        out.append(row)
    return pd.DataFrame(out)


def _rows(runs: pd.DataFrame, spec: dict) -> list[tuple[str, str]]:
    """(method, strategy) in the spec's order (else the paper's method order)."""
    have = set(zip(runs["method"], runs["strategy"], strict=True))
    methods = list(spec.get("methods") or order_methods(runs["method"].unique()))
    strategies = list(spec.get("strategies") or sorted(runs["strategy"].unique()))
    methods += [m for m in order_methods(runs["method"].unique()) if m not in methods]
    strategies += sorted(set(runs["strategy"]) - set(strategies))
    return [(m, s) for s in strategies for m in methods if (m, s) in have]


def _report_steps(spec: dict, df: pd.DataFrame) -> list[int]:
    from orl_cli.experiments.online import report_steps

    budget = int(df["step"].max())
    every = spec.get("checkpoint_every") or int(np.diff(np.unique(df["step"]))[:1].max())
    return list(report_steps(int(spec.get("steps", budget)), int(every), spec.get("report_steps")))


def online_table(
    df, spec: dict, test: str, alpha: float, bootstrap: bool, correction: str = "none"
) -> OnlineTable:
    """The table of one (experiment, run id, obs_dim) group of online rows."""
    first = df.iloc[0]
    exp, run_id, obs_dim = str(first["experiment"]), str(first["run_id"]), int(first["obs_dim"])
    steps = _report_steps(spec, df)
    df, derived = with_shortfall(df)
    runs = run_summaries(df, steps)
    rows = _rows(runs, spec)
    labels = [f"{m}, {s}" for m, s in rows]
    cols = [("value", s) for s in steps] + [("steps_to", p) for p in WITHIN_PCT]
    cols += [("value_gap", None), ("shortfall", None)]
    per_row = {
        f"{m}, {s}": g.set_index("run").sort_index()
        for (m, s), g in runs.groupby(["method", "strategy"], sort=True)
    }
    cells, censored, unresolved = {}, {}, []
    opt = float(runs["optimal"].iloc[0])
    for col in cols:
        samples = {r: per_row[r][col].dropna() for r in labels}
        marks = mark_column(samples, HIGHER[col[0]], test, alpha, correction)
        if test == "paired":
            level = sure_level(marks, alpha, correction)
            unresolved += _unresolved(col, samples, marks, level, opt)
        for r, x in samples.items():
            if not len(x):
                continue
            c = Cell(float(x.mean()), float(x.std(ddof=1)) if len(x) > 1 else math.nan, len(x))
            c.decimals = DECIMALS[col[0]]
            c.bold, c.best = r in marks.bold, r == marks.best
            c.p_value, c.tested = marks.p_values.get(r), r not in marks.untested
            c.p_adjusted = marks.adjusted.get(r)
            if bootstrap:
                c.ci = bootstrap_ci(x, f"{exp}|{run_id}|{obs_dim}|online|{r}|{col}")
            cells[(r, col)] = c
            if col[0] == "steps_to":
                miss = int((~per_row[r][("reached", col[1])]).sum())
                if miss:
                    censored[(r, col[1])] = (miss, len(x))
    t = OnlineTable(exp, run_id, obs_dim, "online", None, labels, cols, cells)
    t.samples, t.spec = per_row, spec
    t.optimal = {c: opt for c in cols if c[0] == "value"}
    t.budget, t.censored = int(runs["budget"].max()), censored
    t.ties, t.correction = str(spec.get("ties", "first")), correction
    t.notes = _notes(t, test, alpha, runs, spec, unresolved)
    if derived:
        t.notes.insert(
            3,
            "shortfall / episode of rows stored without it (orl before the column): from "
            "episodes x optimal value - the discounted return collected, exact when only "
            "terminal transitions pay (the paper's world: +1 at G, -1 at an edge).",
        )
    return t


def _unresolved(col, samples, marks, alpha: float, optimal: float) -> list[tuple]:
    """``unresolved_bold`` of one column, scaled by |V*| for values and the shortfall, by
    |best| for steps and the value gap; (column, row, gap, detectable) each."""
    if marks.best is None:
        return []
    best = float(samples[marks.best].mean())
    # values and the shortfall per episode are in value units: a fraction of |V*|; steps and
    # the value gap (value x steps) are not: a fraction of the best's own
    scale = abs(optimal) if col[0] in ("value", "shortfall") else abs(best)
    return [(col, *u) for u in unresolved_bold(samples, marks, alpha, scale)]


def _notes(t: OnlineTable, test, alpha, runs: pd.DataFrame, spec: dict, unresolved) -> list[str]:
    how = (
        "a two-sided paired t-test over runs (scipy.stats.ttest_rel; the agents of a run share "
        "its seed: observations, and the world's answers to the same tries)"
        if test == "paired"
        else "a two-sided Welch t-test (scipy.stats.ttest_ind, equal_var=False)"
    )
    every = spec.get("checkpoint_every", "k")
    notes = [
        "Cells: mean ± sample standard deviation (ddof = 1) over runs.",
        f"Bold: the best row in each column (highest value; fewest steps; lowest gap or "
        "shortfall) and "
        f"every row whose difference from it is not significant at alpha = {alpha:g} by {how}; "
        f"{correction_text(t.correction)}.",
        "value @ t: the exact value from S, on the true model, of the policy planned on the "
        "agent's model after t steps; steps to x%: the first checkpoint (every "
        f"{every} steps) from which that value stays within x% of the optimum; value gap: "
        "the greedy policy's, sum over the steps of (optimal value - that value), in value x "
        "steps (the area between the optimum and the learning curve: it stops growing once "
        "the greedy policy is optimal, whatever the agent does); shortfall / episode: what "
        "the acting (exploring) agent pays, the mean over its finished episodes of (optimal "
        "value - the discounted return it collected from S).",
    ]
    if t.censored:
        parts = []
        for pct in WITHIN_PCT:
            items = [f"{r} {m}/{n}" for (r, p), (m, n) in t.censored.items() if p == pct]
            if items:
                parts.append(f"to {pct}%: " + "; ".join(items))
        notes.append(
            f"Runs that never stayed within by the end count as the whole budget, {t.budget} "
            f"steps (censored runs / runs): {' | '.join(parts)}."
        )
    none = [r for r in t.methods if not t.samples[r][("shortfall", None)].notna().any()]
    if none:
        notes.append(
            "shortfall / episode: – where no run finished an episode within the budget (or "
            f"the store predates the column): {'; '.join(none)}."
        )
    n_runs = int(runs.groupby(["method", "strategy"]).size().min())
    if test == "paired" and smallest_rank_p(n_runs) >= alpha:
        notes.append(
            f"With {n_runs} runs no distribution-free paired test can reach alpha = {alpha:g} "
            f"(the smallest two-sided p of a sign test is 2 x 0.5^{n_runs} = "
            f"{smallest_rank_p(n_runs):.2g}): the bolding rests on the t-test's normality."
        )
    if unresolved:
        by_col: dict = {}
        for col, r, gap, d in unresolved:
            by_col.setdefault(col, []).append((r, gap, d))
        items = []
        for col, flagged in by_col.items():
            items.append(f"{t.column_label(col)} ({unresolved_item(flagged, DECIMALS[col[0]])})")
        holm = (
            "; with the Holm correction a difference is detected surely at alpha / m, m the "
            "column's tested rows"
            if t.correction == "holm"
            else ""
        )
        notes.append(
            f"Not resolved at alpha = {alpha:g} with these runs (bold, yet more than "
            f"{GAP_FLAG:.0%} of the optimum (values, shortfall) or of the best (steps, gaps) "
            f"from the best{holm}): {'; '.join(items)}."
        )
    counts = sorted(set(runs.groupby(["method", "strategy"]).size()))
    span = f"{counts[0]}-{counts[-1]}" if len(counts) > 1 else f"{counts[0]}"
    notes.append(f"Runs per row: {span}.")
    return notes


def online_tables(
    store, *, test="paired", alpha=0.001, bootstrap=False, correction="none"
) -> list[OnlineTable]:
    """The online tables of a ``ResultStore`` (none if it holds no online rows)."""
    from orl_cli.store.taskfiles import ONLINE_FILES

    df = store.read(kind=ONLINE_FILES, empty_ok=True)
    if df.empty:
        return []
    specs = store.manifest()["experiments"]
    tables = []
    for (exp, run_id, _), g in df.groupby(["experiment", "run_id", "obs_dim"], sort=True):
        spec = specs.get(f"{exp}/{run_id}", {}).get("spec", {})
        tables.append(online_table(g, spec, test, alpha, bootstrap, correction))
    return tables


__all__ = ["OnlineTable", "online_table", "online_tables", "run_summaries"]
