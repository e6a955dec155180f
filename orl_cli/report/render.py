"""Rendering the report's tables: plain or rich terminal text, GitHub Markdown, LaTeX
(booktabs) and JSON. The tables themselves (``cells.Table``) are built in ``tables.py``."""

from __future__ import annotations

import math
from io import StringIO
from pathlib import Path
from typing import TYPE_CHECKING

from orl_cli.errors import OrlError

if TYPE_CHECKING:
    from .cells import Cell, Table

FORMATS = ("terminal", "md", "latex")
SUFFIX_FORMATS = {".md": "md", ".markdown": "md", ".tex": "latex"}  # anything else: terminal
OPTIMAL_LABEL = "Optimal policy"


def _num(x: float | None, decimals: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    s = f"{x:.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s  # no '-0.000


def _cell_parts(c: Cell, paper_std: bool = False) -> tuple[str, str, str]:
    """(mean ± std, ' [lo, hi]' or '', ' (paper x)', ' (paper x ± s)' or '')."""
    if c.text is not None:
        return c.text, "", ""
    d = c.decimals
    main = _num(c.mean, d) if c.std is None else f"{_num(c.mean, d)} ± {_num(c.std, d)}"
    main = c.prefix + main
    ci = f" [{_num(c.ci[0], d)}, {_num(c.ci[1], d)}]" if c.ci else ""
    pap = f" (paper {_paper_text(c, paper_std)})" if c.paper_mean is not None else ""
    return main, ci, pap


def _paper_text(c: Cell, paper_std: bool, pm: str = " ± ") -> str:
    shown = paper_std and c.paper_std is not None
    return _num(c.paper_mean) + (f"{pm}{_num(c.paper_std)}" if shown else "")


def _opt_text(t: Table, n: int) -> str:
    v = t.optimal.get(n) if t.optimal else None
    if v is None:
        return "–"
    return _num(v) + (f" (paper {_num(t.paper_optimal)})" if t.paper_optimal is not None else "")


def _finite(x):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def tables_json(tables: list[Table]) -> list[dict]:
    """The tables as plain JSON-ready dicts (``orl report --json``): one entry per cell.

    A cell's ``p_value`` is the test's against its column's best, ``p_adjusted`` the one the
    bolding compared with alpha (Holm's with the table's ``correction`` ``holm``, else the
    same); ``aggregate`` names an rliable table's kind (``iqm``, ``poi``, ``cadence``), else
    null."""
    out = []
    for t in tables:
        cells = [
            {
                "method": m,
                "n": n,
                "mean": _finite(c.mean),
                "std": _finite(c.std),
                "runs": c.count,
                "bold": c.bold,
                "best": c.best,
                "p_value": _finite(c.p_value),
                "p_adjusted": _finite(c.p_adjusted),
                "ci": list(c.ci) if c.ci else None,
                "paper_mean": c.paper_mean,
                "paper_std": c.paper_std,
                **({"bound": c.prefix.strip()} if c.prefix else {}),
                **({"text": c.text} if c.text is not None else {}),
            }
            for (m, n), c in sorted(t.cells.items(), key=lambda kv: (kv[0][1], kv[0][0]))
        ]
        out.append(
            {
                "title": t.title,
                "experiment": t.experiment,
                "run_id": t.run_id,
                "obs_dim": t.obs_dim,
                "metric": t.metric,
                "aggregate": getattr(t, "kind", None),
                "paper_table": t.paper_table,
                "correction": None if getattr(t, "kind", None) else t.correction,
                "methods": list(t.methods),
                "ns": list(t.ns),
                "cells": cells,
                "optimal": {str(k): v for k, v in (t.optimal or {}).items()},
                "notes": list(t.notes),
                "summary": list(t.summary),
            }
        )
    return out


def format_of(path: str | Path) -> str:
    """The report format a file name asks for: md for .md, latex for .tex, else terminal."""
    return SUFFIX_FORMATS.get(Path(path).suffix.lower(), "terminal")


def render(tables: list[Table], fmt: str = "terminal", width: int = 200) -> str:
    """All tables as one string ('terminal' is plain text, bold cells marked with *)."""
    if fmt not in FORMATS:
        raise OrlError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")
    if not tables:
        raise OrlError("no tables to report: the store has no kl or value results")
    if fmt == "md":
        return "\n".join(render_markdown(t) for t in tables)
    if fmt == "latex":
        return "\n".join(render_latex(t) for t in tables)
    from rich.console import Console

    buf = StringIO()
    console = Console(file=buf, width=width, color_system=None, force_terminal=False)
    for r in terminal_renderables(tables, marker=True):
        console.print(r)
    return "\n".join(line.rstrip() for line in buf.getvalue().splitlines()) + "\n"


def terminal_renderables(tables: list[Table], marker: bool = False) -> list:
    """rich renderables; bold via style (and a trailing * when ``marker``, for plain text)."""
    from rich import box
    from rich.table import Table as RichTable
    from rich.text import Text

    out = []
    for t in tables:
        out.append(Text(t.title, style="bold"))
        rt = RichTable(box=box.SIMPLE_HEAD)
        rt.add_column(getattr(t, "row_header", "Method"))
        for n in t.ns:
            rt.add_column(t.column_label(n), justify="right")
        for m in t.methods:
            row = [Text(m)]
            for n in t.ns:
                c = t.cells.get((m, n))
                if c is None:
                    row.append(Text("–"))
                    continue
                main, ci, pap = _cell_parts(c, t.paper_std_shown)
                txt = Text()
                txt.append(main + ("*" if marker and c.bold else ""), "bold" if c.bold else "")
                txt.append(ci)
                txt.append(pap, "dim")
                row.append(txt)
            rt.add_row(*row)
        if t.optimal:
            rt.add_section()
            rt.add_row(OPTIMAL_LABEL, *[_opt_text(t, n) for n in t.ns])
        out.append(rt)
        notes = list(t.notes)
        if marker:  # found by content: other notes (optimal value) may come before it
            notes = [_star_bold_note(n) for n in notes]
        out.append(Text("\n".join(notes + t.summary) + "\n", style="dim"))
    return out


def _star_bold_note(note: str) -> str:
    return note.replace("Bold:", "Bold (and *):", 1) if note.startswith("Bold:") else note


def _md_escape(text: str) -> str:
    for ch in ("\\", "|", "*", "_", "`"):
        text = text.replace(ch, "\\" + ch)
    return text


def render_markdown(t: Table) -> str:
    header = [getattr(t, "row_header", "Method")] + [t.column_label(n) for n in t.ns]
    lines = [f"### {_md_escape(t.title)}", ""]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join([":---"] + ["---:"] * len(t.ns)) + "|")
    for m in t.methods:
        cells = [_md_escape(m)]
        for n in t.ns:
            c = t.cells.get((m, n))
            if c is None:
                cells.append("–")
                continue
            main, ci, pap = _cell_parts(c, t.paper_std_shown)
            cells.append((f"**{main}**" if c.bold else main) + ci + pap)
        lines.append("| " + " | ".join(cells) + " |")
    if t.optimal:
        lines.append("| " + " | ".join([OPTIMAL_LABEL] + [_opt_text(t, n) for n in t.ns]) + " |")
    lines.append("")
    lines += [f"- {_md_escape(s)}" for s in t.notes + t.summary]
    lines.append("")
    return "\n".join(lines)


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}
_LATEX_UNICODE = {
    "±": r"$\pm$",
    "–": "--",
    "τ": r"$\tau$",
    "α": r"$\alpha$",
    "<": r"$<$",
    "≤": r"$\leq$",
    "≥": r"$\geq$",
    ">": r"$>$",
}


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters (and the few non-ASCII ones the notes use)."""
    out = "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text).replace("--", "-{}-")
    for k, v in _LATEX_UNICODE.items():
        out = out.replace(k, v)
    return out


def _latex_cell(c: Cell | None, paper_std: bool = False) -> str:
    if c is None:
        return "--"
    if c.text is not None:
        return latex_escape(c.text)
    d = c.decimals
    mean = _num(c.mean, d)
    bf = (lambda x: rf"\mathbf{{{x}}}") if c.bold else (lambda x: x)
    s = f"${bf(mean)}$" if c.std is None else rf"${bf(mean)} \pm {bf(_num(c.std, d))}$"
    s = latex_escape(c.prefix) + s
    if c.ci:
        s += rf" {{\scriptsize $[{_num(c.ci[0], d)}, {_num(c.ci[1], d)}]$}}"
    if c.paper_mean is not None:
        paper = _paper_text(c, paper_std, pm=r" \pm ")
        s += rf" {{\scriptsize (paper ${paper}$)}}"
    return s


def render_latex(t: Table) -> str:
    """A booktabs table environment (needs \\usepackage{booktabs})."""
    caption = t.description
    if t.paper_table:
        caption += f"; the paper's Table {t.paper_table}"
    lines = [
        f"% orl report: {latex_escape(t.title)}".replace("\n", " "),
        r"% needs \usepackage{booktabs}",
        r"\begin{table}[htbp]",
        r"\centering",
        rf"\caption{{{latex_escape(caption)}}}",
        rf"\label{{{t.label}}}",
        r"\begin{tabular}{l" + "c" * len(t.ns) + "}",
        r"\toprule",
        latex_escape(getattr(t, "row_header", "Method"))
        + " & "
        + " & ".join(t.column_label(n, latex=True) for n in t.ns)
        + r" \\",
        r"\midrule",
    ]
    for m in t.methods:
        cells = [latex_escape(m)]
        cells += [_latex_cell(t.cells.get((m, n)), t.paper_std_shown) for n in t.ns]
        lines.append(" & ".join(cells) + r" \\")
    if t.optimal:
        lines.append(r"\midrule")
        opt = []
        for n in t.ns:
            v = t.optimal.get(n)
            s = "--" if v is None else f"${_num(v)}$"
            if v is not None and t.paper_optimal is not None:
                s += rf" {{\scriptsize (paper ${_num(t.paper_optimal)}$)}}"
            opt.append(s)
        lines.append(" & ".join([OPTIMAL_LABEL] + opt) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", "", r"\smallskip", r"{\footnotesize"]
    lines += [latex_escape(s) + r"\par" for s in t.notes + t.summary]
    lines += ["}", r"\end{table}", ""]
    return "\n".join(lines)
