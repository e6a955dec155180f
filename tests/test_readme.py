"""The README shows the committed results: its tables are the ones `make reproduce` wrote."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
REPORT = ROOT / "results" / "paper" / "report.md"
TIES_REPORT = ROOT / "results" / "ties" / "report.md"  # make ties: paper-2d, random ties


def table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("| ")]


def results_block() -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- RESULTS -->(.*)<!-- /RESULTS -->", text, re.S)
    assert m, "README.md lost its <!-- RESULTS --> ... <!-- /RESULTS --> block"
    return m.group(1)


def tables_block() -> str:
    """The README's copies of the report's tables (one block, or several with text between)."""
    blocks = re.findall(r"<!-- TABLES[^>]*-->(.*?)<!-- /TABLES -->", results_block(), re.S)
    assert blocks, "README.md lost its <!-- TABLES ... --> ... <!-- /TABLES --> block"
    return "\n".join(blocks)


def test_readme_tables_are_the_committed_report():
    rows = table_rows(tables_block())
    report_rows = set(table_rows(REPORT.read_text(encoding="utf-8")))
    assert len(rows) >= 4 * 6, "the README should show Tables 1-4"
    stale = [r for r in rows if r not in report_rows]
    assert not stale, f"README rows not in {REPORT.name} (rerun make reproduce, recopy): {stale}"


def test_readme_tables_cover_the_four_paper_tables():
    block = tables_block()
    for n in (1, 2, 3, 4):
        assert f"Table {n}:" in block


def test_readme_images_exist():
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", results_block())
    assert len(images) >= 4
    for rel in images:
        path = ROOT / rel
        assert path.is_file() and path.stat().st_size > 1000, rel


def table2_cells(report: Path) -> dict[str, list[str]]:
    """Table 2 of a report: method -> its cells as 'mean ± std' (bold and paper's mean off)."""
    section = report.read_text(encoding="utf-8").split("### Table 2:", 1)[1].split("\n#", 1)[0]
    out = {}
    for row in table_rows(section)[1:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        out[cells[0]] = [re.sub(r"\s*\(paper [^)]*\)", "", c).replace("**", "") for c in cells[1:]]
    return out


def test_readme_ties_table_is_the_two_reports():
    m = re.search(r"<!-- TIES[^>]*-->(.*)<!-- /TIES -->", results_block(), re.S)
    assert m, "README.md lost its <!-- TIES ... --> ... <!-- /TIES --> block"
    reports = {"first": table2_cells(REPORT), "random": table2_cells(TIES_REPORT)}
    rows = table_rows(m.group(1))[1:]
    seen = set()
    for row in rows:
        method, rule, *cells = (c.strip() for c in row.strip("|").split("|"))
        assert cells == reports[rule][method], f"README ties row differs from the report: {row}"
        seen.add((method, rule))
    methods = {m for m, _ in seen}
    assert methods == set(reports["first"]) - {"Optimal policy"}
    assert seen == {(m, r) for m in methods for r in reports}


def test_ties_report_says_its_table2_breaks_ties_at_random():
    text = TIES_REPORT.read_text(encoding="utf-8")
    assert "### Table 2: Value from S" in text and "2-D observations, ties: random)" in text
