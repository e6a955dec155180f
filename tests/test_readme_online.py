"""The guide's online-learning tables (docs/online.md) are the ones `make online` wrote."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ONLINE = ROOT / "docs" / "online.md"
REPORT = ROOT / "results" / "online" / "report.md"


def _block() -> str:
    text = ONLINE.read_text(encoding="utf-8")
    m = re.search(r"<!-- ONLINE[^>]*-->(.*)<!-- /ONLINE -->", text, re.S)
    assert m, "docs/online.md lost its <!-- ONLINE ... --> ... <!-- /ONLINE --> block"
    return m.group(1)


def _tables(text: str) -> list[list[str]]:
    out, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            out.append(current)
            current = []
    return out + ([current] if current else [])


def test_online_tables_are_the_committed_report():
    rows = [ln for ln in _block().splitlines() if ln.startswith("| ")]
    report = {ln for ln in REPORT.read_text(encoding="utf-8").splitlines() if ln.startswith("| ")}
    assert len(rows) >= 8 + 2, "docs/online.md should show the online-2d and online-2d-single rows"
    stale = [r for r in rows if r not in report]
    assert not stale, (
        f"docs/online.md rows not in {REPORT.name} (rerun make online, recopy): {stale}"
    )
    sources = _tables(REPORT.read_text(encoding="utf-8"))
    for table in _tables(_block()):
        n = len(table)
        assert any(s[i : i + n] == table for s in sources for i in range(len(s) - n + 1)), (
            f"a table of docs/online.md is not one of the report's: {table}"
        )


def test_online_figure_exists():
    text = ONLINE.read_text(encoding="utf-8")
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert images
    for rel in images:
        assert (ONLINE.parent / rel).stat().st_size > 5000, rel


def test_online_ratios_are_the_reports():
    # every "N×" of the guide is a ratio of the report's cadence table ("x fewer" cells)
    text = ONLINE.read_text(encoding="utf-8")
    claimed = set(re.findall(r"(\d+(?:\.\d+)?)×", text))
    report = REPORT.read_text(encoding="utf-8")
    m = re.search(r"### Interactions to stay within 5 %.*?(?=\n### |\Z)", report, re.S)
    assert m, f"{REPORT.name} has no cadence table (rerun make online)"
    ratios = set(re.findall(r"\| (?:[≥≤] )?(\d+\.\d) \[", m.group(0)))
    assert claimed, "docs/online.md states no interactions ratio"
    assert claimed <= ratios, f"ratios in docs/online.md not in the report: {claimed - ratios}"


def test_online_prose_numbers_are_the_reports():
    """Every decimal number of "What the numbers say" is in the committed report (no number
    from no script, issue 20)."""
    text = ONLINE.read_text(encoding="utf-8")
    prose = text.split("What the numbers say about sharing", 1)[1].split("**Time and", 1)[0]
    numbers = re.findall(r"(?<![\d.])\d+\.\d+(?!\d)", prose)
    assert len(numbers) >= 12, "the paragraphs lost their numbers"
    report = REPORT.read_text(encoding="utf-8")
    assert [x for x in numbers if x not in report] == []
