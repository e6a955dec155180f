"""The README's online-learning tables are the ones `make online` wrote."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
REPORT = ROOT / "results" / "online" / "report.md"


def _block() -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- ONLINE[^>]*-->(.*)<!-- /ONLINE -->", text, re.S)
    assert m, "README.md lost its <!-- ONLINE ... --> ... <!-- /ONLINE --> block"
    return m.group(1)


def test_readme_online_tables_are_the_committed_report():
    rows = [ln for ln in _block().splitlines() if ln.startswith("| ")]
    report = {ln for ln in REPORT.read_text(encoding="utf-8").splitlines() if ln.startswith("| ")}
    assert len(rows) >= 8 + 2, "the README should show the online-2d and online-2d-single rows"
    stale = [r for r in rows if r not in report]
    assert not stale, f"README rows not in {REPORT.name} (rerun make online, recopy): {stale}"


def test_readme_online_figure_exists():
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Learning online") : text.index("<!-- RESULTS -->")]
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", section)
    assert images
    for rel in images:
        assert (ROOT / rel).stat().st_size > 5000, rel
