"""The paper's tables from a result store: mean ± std over runs, bold by a t-test, paper beside.

``build_tables(df)`` turns the rows of a result store (``ResultStore(dir).read()``) into one
:class:`Table` per (experiment, run id, observation dimension, metric); ``render.py`` writes
them as plain/rich terminal text, GitHub Markdown, LaTeX (booktabs) or JSON,
``significance.py`` holds the bolding test, ``published.py`` reads the paper's numbers.

Fixed choices (stated under every table):

- Cells are the mean ± the sample standard deviation (ddof = 1) over runs.
- Bold: in each column the best method (lowest KL, highest value; ties go to the earlier row)
  and every method whose difference from it is *not* significant at ``alpha`` (default 0.001,
  the paper's 0.1% level) by a two-sided t-test: ``paired`` (``scipy.stats.ttest_rel`` over
  runs matched by run index; the default, since all methods of a run share one dataset) or
  ``welch`` (``scipy.stats.ttest_ind(equal_var=False)``). Identical samples are not
  significantly different. A method that cannot be tested (fewer than 2 runs, or fewer than 2
  runs shared with the best for the paired test) is not bold; so in a column with one run only
  the best is bold. No correction for multiple comparisons by default (the paper's procedure);
  ``correction="holm"`` compares the column's Holm-Bonferroni adjusted p-values with ``alpha``.
- Optional percentile-bootstrap 95% confidence interval of the mean over runs (2000 resamples,
  seeded per cell, so a cell's interval does not depend on the other cells).
- The paper's experiments (``paper-2d``: Tables 1-2, ``paper-10d``: Tables 3-4) are compared
  with the published numbers (``data/paper/published_tables.csv``): each cell shows the paper's
  mean beside ours, and a summary gives the mean absolute difference of means and whether the
  order of the methods agrees per column.

Everything is sorted, nothing depends on time or on the order of the rows in the store.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
from scipy import stats

from orl_cli.errors import OrlError
from orl_cli.labels import PAPER_ORDER

from .agreement import kendall_tau, mean_abs_diff
from .cells import Cell, Table, fmt_n
from .ordering import order_methods
from .published import METRICS, PAPER_OPTIMAL_VALUE, PAPER_RUNS, load_published
from .render import FORMATS
from .significance import (
    BOOTSTRAP_RESAMPLES,
    GAP_FLAG,
    bootstrap_ci,
    check_alpha,
    check_correction,
    check_test,
    correction_text,
    mark_column,
    sure_level,
    unresolved_bold,
    unresolved_item,
)

TABLE1_ORDER = PAPER_ORDER  # Table 1 lists every method, in the order of the estimators
SHORT_ORDER = ("Comp(CV)", "Sim(CV)", "Comp(1)", "Single task")
# (experiment, metric) -> (paper table, its observation dimension, its rows or None for all)
PAPER_TABLES = {
    ("paper-2d", "kl"): (1, 2, TABLE1_ORDER, False),
    ("paper-2d", "value"): (2, 2, SHORT_ORDER, True),
    ("paper-10d", "kl"): (3, 10, SHORT_ORDER, False),
    ("paper-10d", "value"): (4, 10, SHORT_ORDER, True),
}
HIGHER_IS_BETTER = {"kl": False, "value": True}


def _check_frame(df: pd.DataFrame) -> None:
    need = {"experiment", "run_id", "obs_dim", "n", "run", "method"}
    missing = sorted(need - set(df.columns))
    if missing:
        raise OrlError(f"result rows lack column(s) {', '.join(missing)}: not an orl store")
    if not any(m in df.columns for m in METRICS):
        raise OrlError("result rows have neither a 'kl' nor a 'value' column")
    if df.empty:
        raise OrlError("the result store holds no rows: run 'orl run SPEC' first")


def build_tables(
    df: pd.DataFrame,
    *,
    test: str = "paired",
    alpha: float = 0.001,
    correction: str = "none",
    bootstrap: bool = False,
    paper: pd.DataFrame | None = None,
    all_methods: bool = False,
    paper_std: bool = False,
    paper_like: dict[str, str] | None = None,
    ties: dict[tuple[str, str], str] | None = None,
) -> list[Table]:
    """One table per (experiment, run id, obs_dim, metric) with data, paper tables first.

    ``paper``: the published numbers (``load_published()``) to compare with, or None.
    ``all_methods``: also show the methods the paper leaves out of Tables 2 and 4.
    ``paper_std``: show the paper's standard deviation beside its mean.
    ``paper_like``: experiment -> the paper experiment (paper-2d, paper-10d) whose published
    tables it is held to (a spec's ``compare_with``).
    ``ties``: (experiment, run id) -> the tie rule of its plans where not ``first`` (a spec's
    ``ties``), named in the value tables' captions and labels.
    ``correction``: of the bolding's p-values within a column, ``none`` or ``holm``.
    """
    like = paper_like or {}
    check_test(test)
    check_alpha(alpha)
    check_correction(correction)
    _check_frame(df)
    keys = ["experiment", "run_id", "obs_dim", "n", "run", "method"]
    df = df.copy()
    for col in ("experiment", "run_id", "method"):
        df[col] = df[col].astype(str)
    df = df.sort_values(keys, kind="stable")
    dups = df.duplicated(keys)
    dup_note = {}
    if dups.any():
        for (e, r), g in df[dups].groupby(["experiment", "run_id"], sort=True):
            dup_note[(e, r)] = len(g)
        df = df[~dups]
    tables = []
    for (exp, run_id, obs_dim), g in df.groupby(["experiment", "run_id", "obs_dim"], sort=True):
        for metric in METRICS:
            if metric not in g.columns or g[metric].isna().all():
                continue
            t = _one_table(
                g,
                like.get(str(exp), str(exp)),
                str(exp),
                str(run_id),
                int(obs_dim),
                metric,
                (test, alpha, correction),
                bootstrap,
                paper,
                all_methods,
            )
            t.paper_std_shown = paper_std
            if metric == "value":  # KL does not depend on the plans
                t.ties = (ties or {}).get((str(exp), str(run_id)), "first")
            if (exp, run_id) in dup_note:
                t.notes.append(
                    f"The store holds {dup_note[(exp, run_id)]} duplicate row(s) of this "
                    "experiment (same obs_dim, N, run, method); the first of each was used."
                )
            tables.append(t)
    tables.sort(
        key=lambda t: (
            t.paper_table or 99,
            t.experiment,
            t.run_id != "main",
            t.run_id,
            t.obs_dim,
            METRICS.index(t.metric),
        )
    )
    return tables


def _one_table(g, like, exp, run_id, obs_dim, metric, bolding, bootstrap, paper, all_methods):
    """One table; ``bolding``: (test, alpha, correction) of ``mark_column``."""
    test, alpha, correction = bolding
    spec = PAPER_TABLES.get((like, metric))
    paper_table = spec[0] if spec and spec[1] == obs_dim else None
    preferred = spec[2] if paper_table else TABLE1_ORDER
    restricted = bool(paper_table and spec[3] and not all_methods)
    data = g[g[metric].notna()]
    present = order_methods(data["method"].unique(), preferred)
    methods = [m for m in present if m in preferred] if restricted else present
    hidden = [m for m in present if m not in methods]
    ns = sorted(int(n) for n in data["n"].unique())
    higher = HIGHER_IS_BETTER[metric]
    pub = {}
    if paper is not None and paper_table:
        sel = paper[paper["table"] == paper_table]
        pub = {(r.method, int(r.N)): (float(r.mean), r.std) for r in sel.itertuples()}
    cells: dict[tuple[str, int], Cell] = {}
    single_cols, untested, counts = [], [], {}
    groups = {
        (int(n), str(m)): grp.set_index("run")[metric].astype(float).sort_index()
        for (n, m), grp in data.groupby(["n", "method"], sort=True)
    }
    optimal, optimal_differs = _optimal_by_n(data) if metric == "value" else ({}, False)
    unresolved = []
    for n in ns:
        samples = {m: groups[(n, m)] for m in methods if (n, m) in groups}
        marks = mark_column(samples, higher, test, alpha, correction)
        if test == "paired" and marks.best is not None:
            scale = abs(optimal.get(n, float(samples[marks.best].mean())))
            level = sure_level(marks, alpha, correction)
            unresolved += [(n, *u) for u in unresolved_bold(samples, marks, level, scale)]
        if marks.single_run:
            single_cols.append(n)
        for m, s in samples.items():
            c = Cell(
                mean=float(s.mean()),
                std=float(s.std(ddof=1)) if len(s) > 1 else math.nan,
                count=len(s),
                bold=m in marks.bold,
                best=m == marks.best,
                p_value=marks.p_values.get(m),
                p_adjusted=marks.adjusted.get(m),
                tested=m not in marks.untested,
            )
            if bootstrap:
                c.ci = bootstrap_ci(s, f"{exp}|{run_id}|{obs_dim}|{metric}|{m}|{n}")
            if (m, n) in pub:
                c.paper_mean, ps = pub[(m, n)]
                c.paper_std = None if ps is None or math.isnan(ps) else float(ps)
            cells[(m, n)] = c
            counts[(m, n)] = len(s)
        if not marks.single_run:
            untested += [(m, n) for m in marks.untested]
    table = Table(exp, run_id, obs_dim, metric, paper_table, methods, ns, cells)
    table.correction = correction
    table.samples = {  # for the aggregates (--aggregate): a method's runs, a column per N
        m: pd.DataFrame({n: groups[(n, m)] for n in ns if (n, m) in groups}).reindex(columns=ns)
        for m in methods
    }
    if optimal:
        table.optimal = optimal
        if paper is not None and paper_table:
            table.paper_optimal = PAPER_OPTIMAL_VALUE
        if optimal_differs:
            table.notes.append("The optimal value differs between rows of one N: the mean.")
    table.notes += _notes(bolding, metric, single_cols, untested, counts, bootstrap)
    if unresolved:
        table.notes.append(_unresolved_note(unresolved, metric, alpha, correction))
    if hidden:
        table.notes.append(
            f"Rows as in the paper; also in the store, not shown: {', '.join(hidden)} "
            "(show them with --all-methods)."
        )
    conv = _convergence_note(data, methods)
    if conv:
        table.notes.append(conv)
    if pub:
        table.summary = _paper_summary(table, higher)
    return table


def _notes(bolding, metric, single_cols, untested, counts, bootstrap) -> list[str]:
    test, alpha, correction = bolding
    notes = ["Cells: mean ± sample standard deviation (ddof = 1) over runs."]
    what = "lowest KL" if metric == "kl" else "highest value"
    if test == "paired":
        how = (
            "a two-sided paired t-test over runs matched by run index "
            "(scipy.stats.ttest_rel; every method of a run sees the same dataset)"
        )
    else:
        how = "a two-sided Welch t-test (scipy.stats.ttest_ind, equal_var=False)"
    notes.append(
        f"Bold: the best method in each column ({what}) and every method whose difference "
        f"from it is not significant at alpha = {alpha:g} by {how}; identical samples count as "
        f"not different; {correction_text(correction)}."
    )
    if single_cols:
        cols = ", ".join(fmt_n(n) for n in single_cols)
        notes.append(f"{cols}: one run, no test possible: only the best is bold.")
    if untested:
        items = ", ".join(f"{m} at {fmt_n(n)}" for m, n in untested)
        notes.append(f"Too few runs to test against the best (not bold): {items}.")
    vals = sorted(set(counts.values()))
    few = _few_runs_note(vals, alpha, test)
    if few:
        notes.append(few)
    if len(vals) == 1:
        notes.append(f"Runs per cell: {vals[0]} (the paper: {PAPER_RUNS}).")
    elif vals:
        top = vals[-1]
        fewer = ", ".join(
            f"{m} at {fmt_n(n)} ({c})"
            for (m, n), c in sorted(counts.items(), key=lambda kv: (kv[0][1], kv[0][0]))
            if c < top
        )
        notes.append(
            f"Runs per cell: {vals[0]}-{top} (the paper: {PAPER_RUNS}); fewer than {top}: {fewer}."
        )
    if bootstrap:
        notes.append(
            f"[lo, hi]: percentile bootstrap 95% confidence interval of the mean over runs "
            f"({BOOTSTRAP_RESAMPLES} resamples, seeded; none with one run)."
        )
    return notes


def _optimal_by_n(data: pd.DataFrame) -> tuple[dict[int, float], bool]:
    """N -> the optimal value of its rows (their mean where they differ), and whether any N's
    rows differ."""
    if "optimal_value" not in data.columns:
        return {}, False
    opt = data.groupby("n")["optimal_value"].agg(["mean", "min", "max"])
    opt = opt[opt["mean"].notna()]
    by_n = {
        int(n): float(r["min"] if r["max"] == r["min"] else r["mean"]) for n, r in opt.iterrows()
    }
    return by_n, bool(((opt["max"] - opt["min"]).abs() > 1e-12).any())


def _unresolved_note(unresolved: list, metric: str, alpha: float, correction: str) -> str:
    """Columns whose bold rows lie more than GAP_FLAG from the best (of the optimum for
    values, of the best for KL): bold there means "not resolved with these runs", not "as
    good"; with the smallest difference the test could have detected."""
    by_n: dict = {}
    for n, r, gap, d in unresolved:
        by_n.setdefault(n, []).append((r, gap, d))
    items = []
    for n, flagged in by_n.items():
        items.append(f"{fmt_n(n)} ({unresolved_item(flagged, 3)})")
    of = "of the optimal value" if metric == "value" else "of the best's KL"
    holm = ", at alpha / m with the Holm correction" if correction == "holm" else ""
    return (
        f"Not resolved at alpha = {alpha:g} with these runs{holm} (bold, yet farther from the "
        f"best than {GAP_FLAG:.0%} {of}): {'; '.join(items)}."
    )


FEW_RUNS_T = 5.0  # a critical |t| above this: the test separates only gross differences


def _few_runs_note(run_counts: list[int], alpha: float, test: str) -> str | None:
    """Say when the runs are too few for the bolding test at ``alpha`` to separate much: with
    n runs a paired difference is significant only when |t| exceeds the critical value of a
    t distribution with n - 1 degrees of freedom (12.9 for 3 runs, 8.6 for 5 at 0.001)."""
    n = min((c for c in run_counts if c > 1), default=None)
    if n is None:
        return None
    df = n - 1 if test == "paired" else 2 * n - 2
    crit = float(stats.t.ppf(1 - alpha / 2, df))
    if crit <= FEW_RUNS_T:
        return None
    return (
        f"Warning: with {n} runs a difference is significant at alpha = {alpha:g} only when "
        f"|t| > {crit:.1f}, so bold marks little more than the best: add runs (--runs) or "
        "raise --alpha."
    )


def _convergence_note(data: pd.DataFrame, methods) -> str | None:
    if "converged" not in data.columns:
        return None
    d = data[data["method"].isin(methods)]
    bad = d[d["converged"].astype(object).eq(False)]
    if bad.empty:
        return None
    per = bad.groupby("method").size()
    tot = d[d["converged"].notna()].groupby("method").size()
    items = ", ".join(f"{m} {per[m]}/{tot[m]}" for m in order_methods(per.index))
    return f"EM stopped before convergence in some fits (not converged/fits): {items}."


def _paper_summary(t: Table, higher: bool) -> list[str]:
    diffs = []
    for (m, n), c in sorted(t.cells.items(), key=lambda kv: (kv[0][1], t.methods.index(kv[0][0]))):
        if c.paper_mean is not None:
            diffs.append((abs(c.mean - c.paper_mean), m, n))
    if not diffs:
        return [f"No cell of this table is in the published Table {t.paper_table}."]
    mad = mean_abs_diff((t.cells[(m, n)].mean, t.cells[(m, n)].paper_mean) for _, m, n in diffs)
    worst = max(diffs, key=lambda x: x[0])
    lines = [
        f"Against the paper (Table {t.paper_table}, {PAPER_RUNS} runs): mean absolute "
        f"difference of means {mad:.3f} over the {len(diffs)} cells present in both "
        f"(largest {worst[0]:.3f}: {worst[1]} at {fmt_n(worst[2])})."
    ]
    agree, differ, taus = [], [], []
    sign = -1.0 if higher else 1.0
    for n in t.ns:
        ms = [m for m in t.methods if (m, n) in t.cells and t.cells[(m, n)].paper_mean is not None]
        if len(ms) < 2:
            continue
        ours = {m: t.cells[(m, n)].mean for m in ms}
        theirs = {m: t.cells[(m, n)].paper_mean for m in ms}
        discordant = [
            (a, b)
            for i, a in enumerate(ms)
            for b in ms[i + 1 :]
            if (ours[a] - ours[b]) * (theirs[a] - theirs[b]) < 0
        ]
        tau = kendall_tau([ours[m] for m in ms], [theirs[m] for m in ms])
        taus.append(f"{fmt_n(n)} {'n/a' if math.isnan(tau) else f'{tau:.2f}'}")
        if discordant:
            rank = " < " if not higher else " > "
            o = rank.join(sorted(ms, key=lambda m: (sign * ours[m], ms.index(m))))
            p = rank.join(sorted(ms, key=lambda m: (sign * theirs[m], ms.index(m))))
            differ.append(f"{fmt_n(n)} (ours: {o}; paper: {p})")
        else:
            agree.append(fmt_n(n))
    if agree or differ:
        lines.append(
            "Order of the methods by mean (exact-order comparison; pairs tied in the paper's "
            "3-decimal figures are not counted): "
            + (f"agrees in {', '.join(agree)}" if agree else "agrees in no column")
            + (f"; differs in {'; '.join(differ)}" if differ else "")
            + f". Kendall tau-b per column: {', '.join(taus)}."
        )
    return lines


# --- the whole report ----------------------------------------------------------------------
def report(store_dir: str | Path, **options) -> list[Table]:
    """Tables of a result store directory; ``options`` as ``report_bundle``'s."""
    return report_bundle(store_dir, **options)[0]


def report_bundle(
    store_dir: str | Path,
    *,
    fmt: str = "terminal",
    test: str = "paired",
    alpha: float = 0.001,
    correction: str = "none",
    bootstrap: bool = False,
    paper: str | Path | None | bool = None,
    all_methods: bool = False,
    paper_std: bool = False,
    aggregate: bool = False,
):
    """(tables, the store's rows, its manifest, the published numbers or None).

    ``paper``: the published tables' CSV path, None (the shipped one) or False (none).
    ``correction``: of the bolding's p-values in a column (``none``, the paper's, or ``holm``).
    ``aggregate``: follow each offline table with its rliable tables (IQM, probability of
    improvement over the column's best); the online tables always have theirs.
    """
    from orl_cli.store.results import ResultStore

    if fmt not in FORMATS:
        raise OrlError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")
    check_test(test)
    check_alpha(alpha)
    check_correction(correction)
    from .online import online_tables

    published = None if paper is False else load_published(paper)
    store = ResultStore(store_dir)
    bolding = dict(test=test, alpha=alpha, correction=correction)
    online = online_tables(store, bootstrap=bootstrap, **bolding)
    df = store.read(empty_ok=bool(online))  # a store of online experiments only is fine
    manifest = store.manifest()
    options = dict(bootstrap=bootstrap, all_methods=all_methods, **bolding)
    options.update(paper_like=paper_like(manifest), ties=tie_rules(manifest))
    tables = build_tables(df, paper=published, paper_std=paper_std, **options) if len(df) else []
    if aggregate:  # each offline table, then its aggregates
        from .aggregate_tables import offline_aggregates

        tables = [x for t in tables for x in (t, *offline_aggregates(t))]
    from .online_aggregate import online_aggregates

    return tables + online + online_aggregates(online), df, manifest, published


def tie_rules(manifest: dict) -> dict[tuple[str, str], str]:
    """(experiment, run id) -> the tie rule of its spec, where not the default ``first``."""
    out = {}
    for key, entry in manifest.get("experiments", {}).items():
        spec = entry.get("spec") if isinstance(entry, dict) else None
        rule = spec.get("ties", "first") if isinstance(spec, dict) else "first"
        if rule != "first" and "/" in key:
            experiment, run_id = key.rsplit("/", 1)
            out[(experiment, run_id)] = str(rule)
    return out


def paper_like(manifest: dict) -> dict[str, str]:
    """experiment -> the paper experiment its spec is compared with (``compare_with``)."""
    out = {}
    for entry in manifest.get("experiments", {}).values():
        spec = entry.get("spec") if isinstance(entry, dict) else None
        if isinstance(spec, dict) and spec.get("compare_with") and spec.get("name"):
            out[str(spec["name"])] = str(spec["compare_with"])
    return out


__all__ = ["Cell", "Table", "build_tables", "report", "report_bundle"]
