"""The README is the front door and the user guide (docs/) holds the numbers.

Every table the guide copies from a committed store is the one `make reproduce` (or
`make ties`, `make calibrate`, `make beyond`) wrote; the README is at most 300 lines and links
every page of the guide.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAPER = DOCS / "paper.md"  # Tables 1-4, the ties table, the claims, the calibration, figures
WORLDS = DOCS / "worlds.md"  # the make beyond tables
REPORT = ROOT / "results" / "paper" / "report.md"
TIES_REPORT = ROOT / "results" / "ties" / "report.md"  # make ties: paper-2d, random ties
CALIBRATE_REPORT = ROOT / "results" / "calibrate" / "report.md"
BEYOND_REPORT = ROOT / "results" / "beyond" / "report.md"


def table_rows(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("| ")]


def tables(text: str) -> list[list[str]]:
    """The Markdown tables of a text: each a run of consecutive table lines (header included)."""
    out, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            out.append(current)
            current = []
    return out + ([current] if current else [])


def is_part_of(table: list[str], report: Path) -> bool:
    """Whether the table is a run of consecutive lines of one of the report's tables."""
    n = len(table)
    for source in tables(report.read_text(encoding="utf-8")):
        if any(source[i : i + n] == table for i in range(len(source) - n + 1)):
            return True
    return False


def marked(path: Path, name: str, greedy: bool = False) -> list[str]:
    """The blocks between <!-- NAME ... --> and <!-- /NAME --> of a page."""
    body = "(.*)" if greedy else "(.*?)"
    blocks = re.findall(
        rf"<!-- {name}\b[^>]*-->{body}<!-- /{name} -->", path.read_text("utf-8"), re.S
    )
    assert blocks, f"{path.name} lost its <!-- {name} ... --> ... <!-- /{name} --> block"
    return blocks


def results_block() -> str:
    return marked(PAPER, "RESULTS", greedy=True)[0]


def tables_block() -> str:
    """The guide's copies of the report's tables (one block, or several with text between)."""
    blocks = re.findall(r"<!-- TABLES[^>]*-->(.*?)<!-- /TABLES -->", results_block(), re.S)
    assert blocks, "docs/paper.md lost its <!-- TABLES ... --> ... <!-- /TABLES --> block"
    return "\n".join(blocks)


def test_paper_tables_are_the_committed_report():
    rows = table_rows(tables_block())
    report_rows = set(table_rows(REPORT.read_text(encoding="utf-8")))
    assert len(rows) >= 4 * 6, "docs/paper.md should show Tables 1-4"
    stale = [r for r in rows if r not in report_rows]
    assert not stale, (
        f"docs/paper.md rows not in {REPORT.name} (rerun make reproduce, recopy): {stale}"
    )
    for table in tables(tables_block()):
        assert is_part_of(table, REPORT), (
            f"a table of docs/paper.md is not one of the report's: {table}"
        )


def test_paper_tables_cover_the_four_paper_tables():
    block = tables_block()
    for n in (1, 2, 3, 4):
        assert f"Table {n}:" in block


def test_paper_images_exist():
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", results_block())
    assert len(images) >= 4
    for rel in images:
        path = PAPER.parent / rel
        assert path.is_file() and path.stat().st_size > 1000, rel


def table2_cells(report: Path) -> dict[str, list[str]]:
    """Table 2 of a report: method -> its cells as 'mean ± std' (bold and paper's mean off)."""
    section = report.read_text(encoding="utf-8").split("### Table 2:", 1)[1].split("\n#", 1)[0]
    out = {}
    for row in table_rows(section)[1:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        out[cells[0]] = [re.sub(r"\s*\(paper [^)]*\)", "", c).replace("**", "") for c in cells[1:]]
    return out


def test_paper_ties_table_is_the_two_reports():
    (block,) = re.findall(r"<!-- TIES[^>]*-->(.*)<!-- /TIES -->", results_block(), re.S) or [None]
    assert block, "docs/paper.md lost its <!-- TIES ... --> ... <!-- /TIES --> block"
    reports = {"first": table2_cells(REPORT), "random": table2_cells(TIES_REPORT)}
    rows = table_rows(block)[1:]
    seen = set()
    for row in rows:
        method, rule, *cells = (c.strip() for c in row.strip("|").split("|"))
        assert cells == reports[rule][method], (
            f"docs/paper.md ties row differs from the report: {row}"
        )
        seen.add((method, rule))
    methods = {m for m, _ in seen}
    assert methods == set(reports["first"]) - {"Optimal policy"}
    assert seen == {(m, r) for m in methods for r in reports}


def test_ties_report_says_its_table2_breaks_ties_at_random():
    text = TIES_REPORT.read_text(encoding="utf-8")
    assert "### Table 2: Value from S" in text and "2-D observations, ties: random)" in text


def test_paper_calibration_table_is_the_committed_report():
    (block,) = marked(PAPER, "CALIBRATION")
    found = tables(block)
    assert len(found) == 1 and len(found[0]) >= 2 + 5, "the calibration table, one row per std"
    assert is_part_of(found[0], CALIBRATE_REPORT), f"recopy it from {CALIBRATE_REPORT}: {found[0]}"


def test_paper_claims_table_is_the_reports_claims():
    """Each claim's verdict is the report's, and every number of its evidence is in that claim."""
    (block,) = marked(PAPER, "CLAIMS")
    claims = {}
    for line in REPORT.read_text(encoding="utf-8").splitlines():
        m = re.match(r"- (\d)\. .*?: \*\*(held|NOT held|not testable)\*\*\. (.*)", line)
        if m:
            claims[m.group(1)] = (m.group(2).lower(), m.group(3))
    rows = table_rows(block)[1:]
    assert {r.split("|")[1].strip().split(".")[0] for r in rows} == set(claims) == set("123456")
    for row in rows:
        claim, verdict, evidence = (c.strip() for c in row.strip("|").split("|"))
        held, text = claims[claim.split(".")[0]]
        assert verdict == held, f"claim {claim}: docs/paper.md says {verdict}, the report {held}"
        for number in re.findall(r"[+-]?\d+\.\d+", evidence):
            assert number in text, f"claim {claim}: {number} is not in the report's line: {text}"


def test_worlds_beyond_tables_are_the_committed_report():
    (block,) = marked(WORLDS, "BEYOND")
    found = tables(block)
    assert len(found) == 5, "terrains-3 KL 2-D, KL 10-D, value 2-D; FrozenLake 8x8 KL, value"
    for table in found:
        assert is_part_of(table, BEYOND_REPORT), (
            f"recopy it from {BEYOND_REPORT} (make beyond): {table}"
        )


# ---------------------------------------------------------------- the README as a front door


def test_readme_is_a_front_door():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    first = re.search(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)
    assert first and first.group(2).startswith("make reproduce"), "Two commands come first"
    assert text.index("## Two commands") < first.start()
    for page in sorted(DOCS.glob("*.md")):
        assert f"docs/{page.name}" in text, f"the README links no docs/{page.name}"
