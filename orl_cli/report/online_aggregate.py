"""rliable-style tables of online experiments, beside the mean ± std tables (``online.py``).

For each online table: the interquartile mean of every column with its stratified bootstrap
95 % interval (``aggregate.py``; one world is one task, so the strata are that one task and
its runs are resampled), and the probability of improvement of each method over Single task
with the same strategy, P(X better than Y), ties counting 1/2. Over all of a store's online
tables: how many times fewer interactions each method needs than Single task to stay within
5 % of the optimum, per replanning cadence (``refit_every``) and strategy, because the ratio
depends on it. And for each online table the performance profile of every row
(``online_profile``, drawn by ``figures/online.py``): the fraction of its runs whose normalised
value at the last reported step exceeds tau, with a stratified bootstrap 95 % band.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from orl_cli.online.agent import VALUE_TOL

from .aggregate import (
    REPS,
    iqm,
    percentile_interval,
    performance_profile_ci,
    probability_of_improvement_ci,
    stratified_bootstrap,
)
from .cells import Cell, Table
from .online import DECIMALS, HIGHER, OnlineTable

SINGLE_TASK = "Single task"
SEED = 20211006  # the bootstrap's, with the cell's key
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


def _seed(key: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([SEED, zlib.crc32(key.encode())])


@dataclass
class AggregateTable(Table):
    """A table of point estimates with intervals (cells with ``std`` None)."""

    caption: str = ""
    kind: str = "iqm"
    headers: dict | None = None  # column -> header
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
        return self.label_of(f"online-{self.kind}")

    def column_label(self, col, latex: bool = False) -> str:
        text = self.headers[col]
        return text.replace("%", "\\%") if latex else text


def _headers(t: OnlineTable) -> dict:
    return {c: t.column_label(c) for c in t.ns}


def _cell(value: float, ci, decimals: int) -> Cell:
    c = Cell(value, None, 0, ci=ci)
    c.decimals = decimals
    return c


def iqm_table(t: OnlineTable, reps: int = REPS) -> AggregateTable:
    """Interquartile mean [95 % stratified bootstrap interval] of every column of ``t``."""
    cells = {}
    for r in t.methods:
        for col in t.ns:
            x = t.samples[r][col].dropna().to_numpy()
            if len(x) < 1:
                continue
            key = f"{t.experiment}|{t.run_id}|{t.obs_dim}|iqm|{r}|{col}"
            value, ci = stratified_bootstrap(x, iqm, reps=reps, seed=_seed(key))
            c = _cell(value, ci, DECIMALS[col[0]])
            c.count = len(x)
            cells[(r, col)] = c
    caption = "Online learning, interquartile mean [95 % stratified bootstrap interval] over runs"
    a = AggregateTable(t.experiment, t.run_id, t.obs_dim, "online", None, list(t.methods), [], {})
    a.ns, a.cells, a.ties, a.caption, a.headers = list(t.ns), cells, t.ties, caption, _headers(t)
    a.notes = [
        "IQM: the mean of the middle 50 % of the runs' scores (scipy.stats.trim_mean, 25 % cut "
        "at each end), rliable's aggregate; interval: the percentile interval of "
        f"{reps} stratified bootstrap replicates (the runs resampled within each task; one "
        "world here, so one task). Columns as in the table above.",
    ]
    return a


def improvement_table(t: OnlineTable, reps: int = REPS) -> AggregateTable | None:
    """P(method better than Single task, same strategy) [95 % interval] for every column."""
    rows, cells = [], {}
    for r in t.methods:
        method, _, strategy = r.partition(", ")
        ref = f"{SINGLE_TASK}, {strategy}"
        if method == SINGLE_TASK or ref not in t.samples:
            continue
        rows.append(r)
        for col in t.ns:
            sign = 1.0 if HIGHER[col[0]] else -1.0  # higher scores are better for P(X > Y)
            x = sign * t.samples[r][col].dropna().to_numpy()
            y = sign * t.samples[ref][col].dropna().to_numpy()
            if not len(x) or not len(y):
                continue
            key = f"{t.experiment}|{t.run_id}|{t.obs_dim}|poi|{r}|{col}"
            p, ci = probability_of_improvement_ci(x, y, reps=reps, seed=_seed(key))
            cells[(r, col)] = _cell(p, ci, 2)
    if not rows:
        return None
    a = AggregateTable(t.experiment, t.run_id, t.obs_dim, "online", None, rows, [], {}, kind="poi")
    a.ns, a.cells, a.ties, a.headers = list(t.ns), cells, t.ties, _headers(t)
    a.caption = (
        "Online learning, probability of improvement over Single task with the same strategy, "
        "P(X better than Y) [95 % interval]"
    )
    a.notes = [
        "P(X better than Y): over all pairs (a run of X, a run of Y), 1 if X's is better "
        "(higher value; fewer steps; lower gap or shortfall), 1/2 if tied, 0 otherwise, "
        "averaged (the Mann-Whitney statistic / (n_X n_Y), rliable's probability of "
        "improvement); 0.5: no difference; interval: the percentile interval of "
        f"{reps} replicates resampling X's and Y's runs independently within each task.",
    ]
    return a


def _setting(t: OnlineTable) -> str:
    spec = {k: v for k, v in (t.spec or {}).items() if k not in NOT_SETTING}
    return repr(sorted(spec.items())) + f"|d{t.obs_dim}"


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
    for (setting, every, strategy), slot in sorted(groups.items(), key=lambda kv: kv[0][1:]):
        if SINGLE_TASK not in slot or len(slot) < 2:
            continue
        first = first or next(t for t in tables if _setting(t) == setting)
        row = f"refit every {every}, {strategy}"
        rows.append(row)
        y, y_miss, y_budget, y_exp = slot[SINGLE_TASK]
        cells[(row, SINGLE_TASK)] = _cell(float(y.mean()), None, 0)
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
            rng = np.random.default_rng(_seed(f"cadence|{row}|{method}"))
            reps_ = [
                rng.choice(y, len(y)).mean() / max(rng.choice(x, len(x)).mean(), 1.0)
                for _ in range(reps)
            ]
            cells[(row, method)] = _cell(
                float(y.mean() / max(x.mean(), 1.0)), percentile_interval(reps_), 1
            )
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
    a.sources = tuple(sorted({t.experiment for t in tables if _setting(t) == _setting(first)}))
    a.caption = (
        "Interactions to stay within 5 % of the optimum: Single task's mean steps, and how many "
        "times fewer each method needs, per replanning cadence and strategy"
    )
    a.notes = notes + [
        "x fewer: Single task's mean steps to 5 % / the method's [95 % percentile bootstrap "
        f"interval, {reps} replicates, each method's runs resampled]. It depends on the "
        "cadence: an agent replans every refit_every steps, so Single task, whose model "
        "changes with every sample, gains most from prompt replanning.",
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
            scores[r], taus, reps=reps, seed=_seed(key)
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
