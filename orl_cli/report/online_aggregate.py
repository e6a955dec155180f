"""rliable-style tables of online experiments, beside the mean ± std tables (``online.py``).

For each online table: the interquartile mean of every column with its stratified bootstrap
95 % interval (``aggregate.py``; one world is one task, so the strata are that one task and
its runs are resampled), and the probability of improvement of each method over Single task
with the same strategy, P(X better than Y), ties counting 1/2. Over all of a store's online
tables: how many times fewer interactions each method needs than Single task to stay within
5 % of the optimum, per replanning cadence (``refit_every``) and strategy, because the ratio
depends on it. The IQM and improvement tables are built as the offline ones are
(``aggregate_tables.py``). And for each online table the performance profile of every row
(``online_profile``, drawn by ``figures/online.py``): the fraction of its runs whose normalised
value at the last reported step exceeds tau, with a stratified bootstrap 95 % band.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orl_cli.online.agent import KNOWN_COUNT, VALUE_TOL

from .aggregate import REPS, percentile_interval, performance_profile_ci
from .aggregate_tables import (
    AggregateTable,
    aggregate_of,
    improvement_cells,
    improvement_note,
    interval_cell,
    iqm_cells,
    iqm_note,
    seed_of,
)
from .cells import Cell
from .online import DECIMALS, HIGHER, OnlineTable

SINGLE_TASK = "Single task"
# spec keys that do not change what an agent faces or how it learns: the cadence ratio pools
# the Single task runs of one experiment with the other methods of another when the rest agree
NOT_SETTING = (
    "name",
    "description",
    "source",
    "methods",
    "strategies",
    "steps",
    "runs",
    "obs_dims",
    "report_steps",
    "checkpoint_every",
    "refit_every",
)


def _headers(t: OnlineTable) -> dict:
    return {c: t.column_label(c) for c in t.ns}


def _key(t: OnlineTable) -> str:
    return f"{t.experiment}|{t.run_id}|{t.obs_dim}"


def iqm_table(t: OnlineTable, reps: int = REPS) -> AggregateTable:
    """Interquartile mean [95 % stratified bootstrap interval] of every column of ``t``."""
    cells = iqm_cells(t, _key(t), lambda col: DECIMALS[col[0]], reps)
    caption = "Online learning, interquartile mean [95 % stratified bootstrap interval] over runs"
    a = aggregate_of(t, t.methods, cells, "iqm", caption, _headers(t))
    a.notes = [iqm_note(reps)]
    return a


def improvement_table(t: OnlineTable, reps: int = REPS) -> AggregateTable | None:
    """P(method better than Single task, same strategy) [95 % interval] for every column."""
    rows = []
    for r in t.methods:
        method, _, strategy = r.partition(", ")
        if method != SINGLE_TASK and f"{SINGLE_TASK}, {strategy}" in t.samples:
            rows.append(r)
    if not rows:
        return None
    refs = {(r, col): f"{SINGLE_TASK}, {r.partition(', ')[2]}" for r in rows for col in t.ns}
    cells = improvement_cells(t, refs, lambda col: HIGHER[col[0]], _key(t), reps)
    caption = (
        "Online learning, probability of improvement over Single task with the same strategy, "
        "P(X better than Y) [95 % interval]"
    )
    a = aggregate_of(t, rows, cells, "poi", caption, _headers(t))
    a.notes = [improvement_note(reps, "higher value; fewer steps; lower gap or shortfall")]
    return a


def _setting(t: OnlineTable) -> str:
    spec = {k: v for k, v in (t.spec or {}).items() if k not in NOT_SETTING}
    return repr(sorted(spec.items())) + f"|d{t.obs_dim}"


def ratio_cell(y, y_miss: int, x, miss: int, key: str, reps: int) -> Cell:
    """Single task's mean steps ``y`` / the method's ``x`` with its bootstrap interval. A run
    never within 5 % counts as its budget, so the ratio is a bound: at least it when only
    Single task has such runs, at most it when only the method has (when none of the
    method's runs got there: at most Single task's steps / its budget, no interval); no
    number when both were cut short."""
    ratio = float(y.mean() / max(x.mean(), 1.0))
    c = interval_cell(ratio, None, 1)
    if miss and y_miss:
        c.text = "n/a (both cut short)"
        return c
    if miss == len(x):
        c.text = f"≤ {ratio:.1f} (none within by {x.max():.0f})"
        return c
    rng = np.random.default_rng(seed_of(key))
    reps_ = [
        rng.choice(y, len(y)).mean() / max(rng.choice(x, len(x)).mean(), 1.0) for _ in range(reps)
    ]
    c.ci = percentile_interval(reps_)
    c.prefix = "≥ " if y_miss else "≤ " if miss else ""
    return c


def first_of(tables: list[OnlineTable], setting: str) -> OnlineTable:
    return next(t for t in tables if _setting(t) == setting)


def _known_text(t: OnlineTable) -> str:
    """', R-MAX known_count K' where a spec sets another threshold than the default: the
    number of tries before a pair is trusted moves Single task's steps most of all."""
    k = (t.spec or {}).get("known_count", KNOWN_COUNT)
    if not isinstance(k, int | float) or isinstance(k, bool) or float(k) == KNOWN_COUNT:
        return ""
    return f", known_count {float(k):g}"


def _row_labels(tables: list[OnlineTable], kept: list) -> list[str]:
    """'refit every E, strategy[, known_count K]' per group; where groups of other settings
    would share one (another obs_dim, seed, world...), the observation dimension is added,
    then the experiments the group's rows come from, so that no row hides another."""

    def widen(labels: list[str], extra) -> list[str]:
        return [
            f"{lab}{extra(k)}" if labels.count(lab) > 1 else lab for k, lab in enumerate(labels)
        ]

    def dim(k: int) -> str:
        return f", {first_of(tables, kept[k][0][0]).obs_dim}-D"

    def sources(k: int) -> str:
        return " (" + ", ".join(sorted({e for (*_, e) in kept[k][1].values()})) + ")"

    labels = [
        f"refit every {every}, {strategy}" + _known_text(first_of(tables, setting))
        for (setting, every, strategy), _ in kept
    ]
    return widen(widen(labels, dim), sources)


def cadence_table(tables: list[OnlineTable], reps: int = REPS) -> AggregateTable | None:
    """Mean steps to 5 % of Single task / of each method, per (refit_every, strategy), over
    every online table of one setting; None when no setting has both Single task and another
    method. Single task's runs come from the table with the largest budget."""
    groups: dict[tuple, dict] = {}
    for t in tables:
        every = int((t.spec or {}).get("refit_every", 100))
        for r in t.methods:
            method, _, strategy = r.partition(", ")
            slot = groups.setdefault((_setting(t), every, strategy), {})
            x = t.samples[r][("steps_to", 5)].dropna().to_numpy()
            miss = int(t.censored.get((r, 5), (0, 0))[0]) if t.censored else 0
            if method not in slot or slot[method][2] < t.budget:
                slot[method] = (x, miss, t.budget, t.experiment)
    rows, cols, cells, notes, first = [], [], {}, [], None
    kept = [
        (key, slot)
        for key, slot in sorted(groups.items(), key=lambda kv: kv[0][1:])
        if SINGLE_TASK in slot and len(slot) >= 2
    ]
    labels = _row_labels(tables, kept)
    for ((setting, _, _), slot), row in zip(kept, labels, strict=True):
        first = first or first_of(tables, setting)
        rows.append(row)
        y, y_miss, y_budget, y_exp = slot[SINGLE_TASK]
        cells[(row, SINGLE_TASK)] = interval_cell(float(y.mean()), None, 0)
        if y_miss:  # its censored runs count as the budget: the mean is a lower bound
            cells[(row, SINGLE_TASK)].prefix = "≥ "
        if SINGLE_TASK not in cols:
            cols.append(SINGLE_TASK)
        censored = []
        for method, (x, miss, _, _) in slot.items():
            if method == SINGLE_TASK:
                continue
            if miss:
                censored.append(f"{method} {miss}/{len(x)}")
            if method not in cols:
                cols.append(method)
            cells[(row, method)] = ratio_cell(y, y_miss, x, miss, f"cadence|{row}|{method}", reps)
        where = f"Single task from {y_exp} ({len(y)} runs, {y_budget}-step budget)"
        if y_miss:
            where += f", {y_miss} of them never within 5 % (counted as the budget: a lower bound)"
        others = sorted({e for m, (_, _, _, e) in slot.items() if m != SINGLE_TASK})
        where += f"; the others from {', '.join(others)}"
        if censored:
            where += f", never within 5 % by their budget: {', '.join(censored)}"
        notes.append(f"{row}: {where}.")
    if not rows:
        return None
    headers = {c: ("Single task, steps" if c == SINGLE_TASK else f"{c}, x fewer") for c in cols}
    a = AggregateTable(first.experiment, first.run_id, first.obs_dim, "online", None, rows, [], {})
    a.ns, a.cells, a.headers, a.kind = cols, cells, headers, "cadence"
    a.row_header = "Replanning, strategy"
    a.sources = tuple(sorted({e for slot in groups.values() for (_, _, _, e) in slot.values()}))
    a.caption = (
        "Interactions to stay within 5 % of the optimum: Single task's mean steps, and how many "
        "times fewer each method needs, per replanning cadence and strategy"
    )
    a.notes = notes + [
        "x fewer: Single task's mean steps to 5 % / the method's [95 % percentile bootstrap "
        f"interval, {reps} replicates, each method's runs resampled]; a run never within 5 % "
        "counts as its budget, so the ratio is a bound where some runs were cut short: "
        "'≥ x' when only Single task's were, '≤ x' when only the method's were, 'never' "
        "when none of the method's runs got there. It depends on the cadence: an agent "
        "replans every refit_every steps, so Single task, whose model changes with every "
        "sample, gains most from prompt replanning.",
    ]
    return a


@dataclass
class OnlineProfile:
    """The performance profile of every row of an online table: ``profile[row][i]`` is the
    fraction of the row's runs whose score exceeds ``taus[i]``, ``low``/``high`` its band;
    the score is the normalised value at ``step`` (``normalised_value``)."""

    experiment: str
    run_id: str
    obs_dim: int
    step: int
    optimal: float
    taus: np.ndarray
    rows: list[str]
    scores: dict  # row -> its runs' scores
    profile: dict  # row -> fraction above each tau
    low: dict
    high: dict
    reps: int


def normalised_value(values, optimal: float) -> np.ndarray:
    """1 - (V* - V) / |V*|: 1 at the optimum, 0.95 five per cent of |V*| below it (the
    tables' "within 5 %"), V / V* when V* > 0. A value within VALUE_TOL of the optimum is
    optimal (the agents' rule): rounding must not lift a run above the optimum."""
    v = np.asarray(values, dtype=float)
    score = 1.0 - (optimal - v) / abs(optimal)
    return np.where(v >= optimal - VALUE_TOL, 1.0, score)


def profile_taus(scores) -> np.ndarray:
    """The thresholds where a profile of ``scores`` changes (each distinct score), from just
    below them all (and below 0.9, so that the tables' 5 % and 1 % show) to 1: drawn as
    steps, the profile is exact between them."""
    lowest = min(float(np.min(scores)), 0.9)
    return np.unique(np.concatenate([[lowest - 0.05 * (1 - lowest), 1.0], scores]))


def online_profile(t: OnlineTable, taus=None, reps: int = REPS) -> OnlineProfile | None:
    """The performance profile of each row of ``t`` at its last reported step (None when the
    optimum is 0, which no normalisation divides by, or no run has a value there)."""
    step = max(x for kind, x in t.ns if kind == "value")
    optimal = float(t.optimal[("value", step)])
    rows = [r for r in t.methods if t.samples[r][("value", step)].notna().any()]
    if optimal == 0 or not rows:
        return None
    scores = {r: normalised_value(t.samples[r][("value", step)].dropna(), optimal) for r in rows}
    taus = profile_taus(np.concatenate(list(scores.values()))) if taus is None else taus
    taus = np.asarray(taus, dtype=float)
    profile, low, high = {}, {}, {}
    for r in rows:
        key = f"{t.experiment}|{t.run_id}|{t.obs_dim}|profile|{r}"
        profile[r], low[r], high[r] = performance_profile_ci(
            scores[r], taus, reps=reps, seed=seed_of(key)
        )
    return OnlineProfile(
        t.experiment,
        t.run_id,
        t.obs_dim,
        int(step),
        optimal,
        taus,
        rows,
        scores,
        profile,
        low,
        high,
        reps,
    )


def online_aggregates(tables: list, reps: int = REPS) -> list[AggregateTable]:
    """For each online table its IQM and improvement tables, then the cadence table."""
    online = [t for t in tables if isinstance(t, OnlineTable)]
    out = []
    for t in online:
        out.append(iqm_table(t, reps))
        poi = improvement_table(t, reps)
        if poi is not None:
            out.append(poi)
    cad = cadence_table(online, reps)
    return out + ([cad] if cad is not None else [])


__all__ = [
    "AggregateTable",
    "OnlineProfile",
    "cadence_table",
    "improvement_table",
    "iqm_table",
    "normalised_value",
    "online_aggregates",
    "online_profile",
]
