"""``orl run``, ``results``, ``report`` and ``figures``: experiment sweeps, their store and
what is made of it (registered on ``app.app``)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import typer
from rich.text import Text

from orl_cli.errors import OrlError
from orl_cli.utils.limits import check_seed
from orl_cli.utils.plaintext import printable

from .app import app, err, out, progress_bar, tick, user_errors, warn, write_text
from .io import json_text
from .ties import tie_rule


@app.command("run")
@user_errors
def run(
    specs: list[str] = typer.Argument(
        None,
        help="Spec files or shipped names (see --list), run one after another.",
        metavar="[SPEC]...",
    ),
    results: Path = typer.Option(Path("results/paper"), help="Result store directory."),
    runs: int | None = typer.Option(None, help="Override the spec's run count (quick looks)."),
    ties: str | None = typer.Option(
        None,
        "--ties",
        metavar="first|random",
        help="Override the spec's tie rule of the planned policies ('ties' key): first or "
        "random (seeded per run). Another rule is another fingerprint: give another --results.",
    ),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Parallel workers."),
    backend: str = typer.Option("loky", help="loky (local joblib) or dask."),
    scheduler: str | None = typer.Option(
        None,
        help="Dask scheduler tcp://HOST:PORT, or tls://HOST:PORT with TLS set in dask's config "
        "(needs --backend dask; default: a local cluster on 127.0.0.1, one for all the specs; "
        "with a scheduler its workers set the parallelism, not --jobs).",
    ),
    run_id: str = typer.Option("main", help="Keep results of a changed spec apart."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    list_specs: bool = typer.Option(False, "--list", help="List the shipped specs and exit."),
    as_json: bool = typer.Option(
        False, "--json", help="Print what each sweep did (or, with --list, the specs) as JSON."
    ),
):
    """Run experiment sweeps into a resumable Parquet result store.

    One task = (obs_dim, N, run): one dataset, every method fitted and evaluated. Finished
    tasks are never recomputed: rerun the same command to resume after Ctrl-C. Several specs
    run one after another in one process (the workers stay warm between them; with
    --backend dask, one cluster serves them all).

    \b
    Example: orl run paper-2d paper-10d fig3a fig3b --results results/paper --jobs 2
    """
    from orl_cli.experiments.keys import shipped_specs
    from orl_cli.experiments.specs import load_specs
    from orl_cli.experiments.sweep import Terminated, stop_workers
    from orl_cli.utils.signals import sigterm_raises

    if list_specs and as_json:
        rows = [
            {"file": str(p), "experiments": [v.name for v in load_specs(p)]}
            | {"tasks": sum(len(v.tasks()) for v in load_specs(p))}
            for p in shipped_specs()
        ]
        print(json_text(rows))
        return
    if list_specs:
        for path in shipped_specs():
            variants = load_specs(path)
            s, tasks = variants[0], sum(len(v.tasks()) for v in variants)
            kinds = f", {len(variants)} variants" if len(variants) > 1 else ""
            out.print(
                f"{path.stem:10s} {tasks:4d} tasks, {len(s.methods)} methods{kinds}  "
                f"{s.description}  ({path})",
                highlight=False,
                markup=False,
            )
        return
    if not specs:
        raise OrlError("give a spec (file or shipped name), or --list to see them")
    options = dict(run_id=run_id, jobs=jobs, backend=backend, scheduler=scheduler)
    try:
        with sigterm_raises():  # SIGTERM as Ctrl-C, from here on
            # all valid before any runs
            if ties is not None:
                tie_rule(ties, None)  # a bad value: the --ties error, before any spec is read
            sweeps = [s.with_runs(runs).with_ties(ties) for name in specs for s in load_specs(name)]
            done = _run_specs(sweeps, results, quiet or as_json, options)
            stop_workers()  # now, not at exit: an exit with no worker left is over at once
        if as_json:
            print(json.dumps({"results": str(results), "sweeps": done}, indent=2))
    except KeyboardInterrupt as exc:  # outside a sweep (which reports its own)
        err.print(
            f"interrupted: the finished tasks are stored in {results}; run the same command "
            "again to resume",
            markup=False,
            soft_wrap=True,
        )
        raise typer.Exit(143 if isinstance(exc, Terminated) else 130) from None


def _run_specs(sweeps, results, quiet, options):
    """Every spec checked (options, sizes, store) before the first one runs, then each."""
    from orl_cli.experiments.cluster import cluster_for
    from orl_cli.experiments.sweep import check_sweeps
    from orl_cli.store.results import ResultStore

    check_sweeps(sweeps, options["jobs"], options["backend"], options["scheduler"])
    store = ResultStore(results)
    for sp in sweeps:  # a store problem of a later spec must not wait for the earlier sweeps
        store.check(sp, options["run_id"])
    # one dask cluster for all the specs, started by the first with work, closed once
    with cluster_for(options["backend"], options["jobs"], options["scheduler"]) as cluster:
        if cluster is not None and options["scheduler"]:
            cluster.connect(1)  # an unreachable scheduler refused before the store is written
        return [_run_one(sp, store, results, quiet, cluster=cluster, **options) for sp in sweeps]


def _run_one(sp, store, results, quiet, **options):
    """One spec's sweep with its progress bar; Ctrl-C exits 130 saying how to resume."""
    from orl_cli.experiments.sweep import SweepInterrupted, run_sweep

    progress, bar = progress_bar(quiet, sp.name)
    t0 = time.perf_counter()
    try:
        with progress:
            rep = run_sweep(
                sp,
                store,
                on_start=lambda total, skipped: progress.update(
                    bar, total=total, completed=skipped
                ),
                on_task=lambda key: tick(progress, bar, t0),
                **options,
            )
    except SweepInterrupted as exc:
        r = exc.report
        err.print(
            f"interrupted: {r.skipped + r.computed + r.by_others}/{r.total} tasks of {sp.name} "
            f"are stored in {results}; run the same command again to resume",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(128 + int(r.signal)) from None  # 130 after Ctrl-C, 143 after SIGTERM
    seconds = time.perf_counter() - t0
    others = f", {rep.by_others} by another orl run" if rep.by_others else ""
    grown = f" ({rep.grown} stored ones given new methods)" if rep.grown else ""
    err.print(
        f"{sp.name}: {rep.computed} tasks computed{grown}, {rep.skipped} already stored{others} "
        f"(of {rep.total}) in {seconds:.1f} s -> {results}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return {
        "experiment": sp.name,
        "total": rep.total,
        "computed": rep.computed,
        "grown": rep.grown,
        "rows": rep.rows,
        "skipped": rep.skipped,
        "by_others": rep.by_others,
        "seconds": seconds,
    }


@app.command("results")
@user_errors
def results_summary(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    verify: bool = typer.Option(
        False, "--verify", help="Read every task file whole, not only its footer (slower)."
    ),
):
    """Summarise a result store: experiments, tasks done/total, methods.

    A task counts as done if its file's footer reads; --verify also reads its data, so a file
    with damaged data pages is listed as unusable.

    \b
    Example: orl results results/paper --verify
    """
    from orl_cli.store.results import ResultStore

    store = ResultStore(results)
    if not store.manifest_path.exists():
        raise OrlError(f"{results} is not a result store (no manifest.json): run 'orl run' first")
    rows = store.summary(verify=verify)
    for message in (m for r in rows for m in r["unusable"]):  # not counted as done
        warn(message)
    if as_json:
        print(json_text(rows))
        return
    from rich.table import Table

    table = Table(title=f"result store {results}")
    for col in ("experiment", "run id", "tasks", "methods"):
        table.add_column(col)
    for r in rows:  # data from the manifest: plain text, never markup
        cells = (r["experiment"], r["run_id"], f"{r['done']}/{r['total']}", ", ".join(r["methods"]))
        table.add_row(*(Text(printable(c)) for c in cells))
    out.print(table)


@app.command("report")
@user_errors
def report_cmd(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    fmt: str | None = typer.Option(
        None,
        "--format",
        help="terminal, md or latex (default: each --out file's by its suffix, .md or .tex).",
    ),
    out_files: list[Path] = typer.Option(
        [], "--out", help="Write the report to this file; repeat for several files."
    ),
    paper: Path | None = typer.Option(
        None, help="Published tables CSV (default: data/paper/published_tables.csv)."
    ),
    no_paper: bool = typer.Option(False, "--no-paper", help="Do not compare with the paper."),
    test: str = typer.Option("paired", help="Bolding test: paired (over runs) or welch."),
    alpha: float = typer.Option(0.001, help="Significance level of the bolding test."),
    correction: str = typer.Option(
        "none",
        metavar="none|holm",
        help="Multiple-comparison correction of the bolding: none (the paper's) or holm "
        "(a column's p-values against its best Holm-Bonferroni adjusted). Claims keep none.",
    ),
    bootstrap: bool = typer.Option(False, help="Add percentile bootstrap 95% CIs of the mean."),
    aggregate: bool = typer.Option(
        False,
        "--aggregate",
        help="Follow each offline table with rliable's: interquartile mean with stratified "
        "bootstrap 95% CIs, probability of improvement over the column's best (online "
        "tables always have theirs).",
    ),
    all_methods: bool = typer.Option(
        False, "--all-methods", help="Also show methods the paper leaves out of Tables 2 and 4."
    ),
    paper_std: bool = typer.Option(
        False, "--paper-std", help="Show the paper's std beside its mean: (paper 0.375 ± 0.065)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the tables and claims as JSON."),
    show: bool = typer.Option(
        False, "--show", help="With --out: print the report to the terminal as well."
    ),
):
    """Tables 1-4 of the paper (and one per other experiment and metric) from a result store.

    Cells are mean ± std over runs; bold marks the best method of each column and those not
    significantly different from it; the paper's figures are shown beside ours.

    \b
    Example: orl report results/paper --out tables.md --out tables.tex
    Example: orl report results/paper --correction holm --aggregate --format md
    """
    from orl_cli.report.render import FORMATS, format_of, render, terminal_renderables
    from orl_cli.report.section import claims_section
    from orl_cli.report.tables import report_bundle

    if fmt is not None and fmt not in FORMATS:
        raise OrlError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")
    if no_paper and paper is not None:
        raise OrlError("give either --paper CSV or --no-paper, not both")
    tables, df, manifest, published = report_bundle(
        results,
        test=test,
        alpha=alpha,
        correction=correction,
        bootstrap=bootstrap,
        paper=False if no_paper else paper,
        all_methods=all_methods,
        paper_std=paper_std,
        aggregate=aggregate,
    )

    if as_json:
        from orl_cli.report.render import tables_json
        from orl_cli.report.section import claims_json

        blob = {"tables": tables_json(tables), **claims_json(df, manifest, published, alpha, test)}
        print(json_text(blob))
        return

    section = claims_section(df, manifest, published, alpha, test)  # tested once

    def extra(f: str) -> str:
        text = section(f)
        return "\n" + text if text else ""

    for out_file in out_files:
        f = fmt or format_of(out_file)
        write_text(out_file, render(tables, f) + extra(f))
        err.print(f"wrote {len(tables)} tables to {out_file}", highlight=False)
    if out_files and not show:
        return
    fmt = None if out_files else fmt  # --show prints for the terminal, whatever the files
    if fmt in (None, "terminal") and not out.is_terminal:  # piped: full width, no wrapping
        sys.stdout.write(render(tables, "terminal") + extra("terminal"))
    elif fmt in (None, "terminal"):
        for r in terminal_renderables(tables, marker=out.color_system is None):
            out.print(r)
        text = extra("terminal")
        if text:
            out.print(Text(text))
    else:
        sys.stdout.write(render(tables, fmt) + extra(fmt))


@app.command("figures")
@user_errors
def figures_cmd(
    results: Path = typer.Argument(..., help="Result store directory.", metavar="STORE"),
    out_dir: Path = typer.Option(..., "--out", help="Directory to write the figures into."),
    fmt: str = typer.Option("png", "--format", help="png or pdf."),
    seed: int = typer.Option(0, help="Seed of the observations drawn for figure 2."),
):
    """Figures 1, 2, 3(a) and 3(b) of the paper; 3(a)/3(b) need the fig3a/fig3b experiments.

    Also each offline experiment's KL and value against N, and each online experiment's
    learning, value-gap and shortfall curves and performance profile (EXPERIMENT_profile).

    \b
    Example: orl figures results/paper --out figures --format pdf
    """
    from orl_cli.figures.paper import make_figures

    check_seed(seed, "--seed")
    rep = make_figures(results, out_dir, fmt=fmt, seed=seed)
    for note in rep.notes:
        err.print(f"note: {printable(note)}", highlight=False, soft_wrap=True)
    for path in rep.written:
        out.print(f"wrote {path}", highlight=False, soft_wrap=True)
