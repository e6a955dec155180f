"""The README shows the committed results: its tables are the ones `make reproduce` wrote."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
REPORT = ROOT / "results" / "paper" / "report.md"


def table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("| ")]


def results_block() -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- RESULTS -->(.*)<!-- /RESULTS -->", text, re.S)
    assert m, "README.md lost its <!-- RESULTS --> ... <!-- /RESULTS --> block"
    return m.group(1)


def tables_block() -> str:
    m = re.search(r"<!-- TABLES[^>]*-->(.*)<!-- /TABLES -->", results_block(), re.S)
    assert m, "README.md lost its <!-- TABLES ... --> ... <!-- /TABLES --> block"
    return m.group(1)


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
