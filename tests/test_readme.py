"""The README is the front door and the user guide (docs/) holds the numbers.

Every table the guide copies from a committed store is the one `make reproduce` (or
`make ties`, `make calibrate`, `make beyond`) wrote; the README's tour runs verbatim in a fresh
copy of the checkout; every relative link in README.md and docs/*.md points to an existing file
and heading.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAPER = DOCS / "paper.md"  # Tables 1-4, the ties table, the claims, the calibration, figures
WORLDS = DOCS / "worlds.md"  # the make beyond tables
REPORT = ROOT / "results" / "paper" / "report.md"
TIES_REPORT = ROOT / "results" / "ties" / "report.md"  # make ties: paper-2d, random ties
CALIBRATE_REPORT = ROOT / "results" / "calibrate" / "report.md"
HELDOUT_REPORT = ROOT / "results" / "calibrate-heldout" / "report.md"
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


def test_paper_heldout_calibration_is_the_committed_report():
    """The held-out calibration (issue 20): the pooled table, the criterion line and the choice
    as the committed report gives them, on seeds disjoint from the reporting seed."""
    (block,) = marked(PAPER, "HELDOUT")
    found = tables(block)
    assert len(found) == 1 and len(found[0]) == 2 + 5, "the pooled table, one row per std"
    assert is_part_of(found[0], HELDOUT_REPORT), f"recopy it from {HELDOUT_REPORT}: {found[0]}"
    (line,) = [x for x in block.splitlines() if x.startswith("Criterion")]
    assert line in HELDOUT_REPORT.read_text(encoding="utf-8")
    assert "disjoint from the reporting seed 20140101" in line
    chosen = re.search(r"Chosen: obs_std=([0-9.]+)\.", line).group(1)
    assert f"chooses **{chosen}**" in PAPER.read_text(encoding="utf-8")


def test_paper_claims_table_is_the_reports_claims():
    """Each claim's verdict is the report's, and every number of its evidence is in that claim."""
    (block,) = marked(PAPER, "CLAIMS")
    claims = {}
    for line in REPORT.read_text(encoding="utf-8").splitlines():
        m = re.match(r"- (\d)\. .*?: \*\*(held|NOT held|not testable)\*\*\. (.*)", line)
        if m:
            claims[m.group(1)] = (m.group(2).lower(), m.group(3))
    rows = table_rows(block)[1:]
    assert {r.split("|")[1].strip().split(".")[0] for r in rows} == set(claims) == set("1234567")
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


def test_worlds_taxi_and_minigrid_tables_and_prose_are_the_committed_report():
    (block,) = marked(WORLDS, "TABULAR")
    found = tables(block)
    assert len(found) == 4, "MiniGrid KL, value; Taxi KL, value"
    for table in found:
        assert is_part_of(table, BEYOND_REPORT), f"recopy it from {BEYOND_REPORT}: {table}"
    text = WORLDS.read_text(encoding="utf-8")
    section = text.split("## Beyond grids: Taxi-v4 and slippery MiniGrid", 1)[1]
    prose = section.split("<!-- /TABULAR -->", 1)[1].split("\n## ", 1)[0]
    numbers = re.findall(r"-?(?<![\d.])\d+\.\d{3}(?!\d)", prose)
    assert len(numbers) >= 8, "the paragraph lost its numbers"
    cells = BEYOND_REPORT.read_text(encoding="utf-8")
    assert [x for x in numbers if x not in cells] == []


# ---------------------------------------------------------------- the README as a front door


def test_readme_is_a_front_door():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    first = re.search(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)
    assert first and first.group(2).startswith("make reproduce"), "Two commands come first"
    assert text.index("## Two commands") < first.start()
    for page in sorted(DOCS.glob("*.md")):
        assert f"docs/{page.name}" in text, f"the README links no docs/{page.name}"


def tour_commands() -> list[str]:
    """The shell commands of the README's tour (its first ```sh block), as a user types them."""
    section = README.read_text(encoding="utf-8").split("## A short tour", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "the README's tour lost its ```sh block"
    commands, current = [], ""
    for line in block.group(1).splitlines():
        current += line
        if current.endswith("\\"):
            current = current[:-1] + " "
            continue
        if current.strip() and not current.lstrip().startswith("#"):
            commands.append(current)
        current = ""
    return commands


def fresh_clone(dest: Path) -> Path:
    """A copy of what a clone of this checkout holds: every file git tracks, as it is now."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no way to tell what a fresh clone holds")
    for name in filter(None, listed.decode().split("\0")):
        src, dst = ROOT / name, dest / name
        if not src.is_symlink() and not src.is_file():
            continue  # deleted in the working tree, not committed yet
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
    return dest


@pytest.mark.slow  # > 30 s under load (make test-slow, test-all)
def test_readme_tour_runs_verbatim_in_a_fresh_clone(tmp_path):
    """Each command of the tour, as written, exits 0 from the top of a fresh clone.

    `orl` is this interpreter's: its venv's console script, else `python -m orl_cli`.
    """
    commands = tour_commands()
    assert 10 <= len(commands) <= 20, "about 15 lines"
    clone = fresh_clone(tmp_path / "orl")
    assert not (clone / "runs").exists()
    bin_dir = Path(sys.executable).parent
    if not (bin_dir / "orl").is_file():
        bin_dir = tmp_path / "bin"
        bin_dir.mkdir()
        shim = bin_dir / "orl"
        shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m orl_cli "$@"\n')
        shim.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if not k.startswith("ORL_")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    shell = shutil.which("bash") or "sh"
    for command in commands:
        done = subprocess.run(
            [shell, "-c", command], cwd=clone, env=env, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, (command, done.stdout[-2000:], done.stderr[-2000:])


def test_readme_library_example_runs():
    """The README's Python example, verbatim (it uses the names orl_cli lifts)."""
    import orl_cli

    if not hasattr(orl_cli, "load_world"):
        pytest.skip("orl_cli does not lift load_world & co. yet (issue 18, the public surface)")
    text = README.read_text(encoding="utf-8").split("## As a library", 1)[1]
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    exec(compile(code, "README.md", "exec"), {})


# ---------------------------------------------------------------- links

LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(([^)\s]+)\)")


def prose_lines(path: Path) -> list[str]:
    """The lines of a Markdown page outside fenced code blocks."""
    out, fence = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        elif not fence:
            out.append(line)
    return out


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    count: dict[str, int] = {}
    out = set()
    for line in prose_lines(path):
        m = re.match(r"#{1,6}\s+(.*?)\s*$", line)
        if m:
            s = slug(m.group(1))
            n = count.get(s, 0)
            out.add(s if n == 0 else f"{s}-{n}")  # GitHub numbers a repeated heading
            count[s] = n + 1
    return out


def test_slug_is_githubs():
    assert slug("Tie rule (`--ties`, spec key `ties`)") == "tie-rule---ties-spec-key-ties"
    assert slug("Online task files (`d<obs_dim>-m<i>-s<j>-r<run>.parquet`)") == (
        "online-task-files-dobs_dim-mi-sj-rrunparquet"
    )
    assert slug("Scale: 200×200 worlds") == "scale-200200-worlds"


def test_every_relative_link_and_anchor_exists():
    pages = [README, *sorted(DOCS.glob("*.md"))]
    assert len(pages) >= 10
    bad = []
    for page in pages:
        for line in prose_lines(page):
            for target in LINK.findall(re.sub(r"`[^`]*`", "", line)):
                if re.match(r"[a-z][a-z0-9+.-]*:", target):
                    continue  # https:, mailto:
                path, _, anchor = target.partition("#")
                dest = (page.parent / path) if path else page
                if not dest.exists():
                    bad.append(f"{page.relative_to(ROOT)}: {target}: no such file")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    bad.append(f"{page.relative_to(ROOT)}: {target}: no such heading")
    assert not bad, "\n".join(bad)


def code_references(text: str):
    """The package's files, imports and dotted names a page of prose names."""
    for path in re.findall(r"orl_cli/[\w/]+\.py", text):
        yield "file", path
    for module, names in re.findall(r"from (orl_cli[\w.]*) import ([\w, ]+)", text):
        for name in filter(None, (n.strip() for n in names.split(","))):
            yield "name", f"{module}.{name}"
    for dotted in re.findall(r"`(orl_cli(?:\.\w+)+)`", text):
        yield "name", dotted


def resolves(dotted: str) -> bool:
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_module_and_name_the_docs_give_exists():
    pages = [README, *sorted(DOCS.glob("*.md"))]
    refs = [(p.name, kind, ref) for p in pages for kind, ref in code_references(p.read_text())]
    assert len(refs) > 30  # the paper-to-module map alone names more
    stale = [
        (page, ref)
        for page, kind, ref in refs
        if not ((ROOT / ref).is_file() if kind == "file" else resolves(ref))
    ]
    assert stale == []


def test_worlds_beyond_prose_numbers_are_the_reports():
    """Every three-decimal number said of make beyond's results is in its report (those of the
    paragraph on the old, per-outcome KL in the report of that code)."""
    text = WORLDS.read_text(encoding="utf-8")
    section = text.split("## Beyond the paper: terrains-3 and FrozenLake 8x8", 1)[1]
    prose = [line for line in section.split("\n## ", 1)[0].splitlines() if line[:1] != "|"]
    section = "\n".join(prose)
    now, before = section.split("Before, sweeps compared", 1)
    old_report = BEYOND_REPORT.with_name("report-per-outcome-kl.md")
    for prose, report in ((now, BEYOND_REPORT), (before, old_report)):
        numbers = re.findall(r"(?<![\d.])\d\.\d{3}(?!\d)", prose)
        assert numbers, "the paragraph lost its numbers"
        cells = report.read_text(encoding="utf-8")
        missing = [x for x in numbers if x not in cells]
        assert missing == [], f"{missing} are not in {report.name}"


def test_paper_prose_numbers_are_the_reports():
    """Every three-decimal number said of the paper's tables after them (random ties, where we
    differ) is in the committed paper or ties report (issue 20: no number from no script)."""
    text = PAPER.read_text(encoding="utf-8")
    prose = text.split("<!-- /TIES -->", 1)[1].split("### Which of the paper's claims hold", 1)[0]
    prose = re.sub(r"<!-- TABLES.*?<!-- /TABLES -->", "", prose, flags=re.S)
    numbers = re.findall(r"(?<![\d.])\d\.\d{3}(?!\d)", prose)
    assert len(numbers) >= 10, "the paragraphs lost their numbers"
    cells = REPORT.read_text(encoding="utf-8") + TIES_REPORT.read_text(encoding="utf-8")
    assert [x for x in numbers if x not in cells] == []


def test_readme_states_the_fitted_settings_as_the_code_has_them():
    from orl_cli.estimators.base import SMOOTHING
    from orl_cli.report.calibration import REPORTING_SEED
    from orl_cli.report.fitted import calibration_seeds
    from orl_cli.world.observations import GAUSS_MEANS, GAUSS_STD

    text = README.read_text(encoding="utf-8").split("### What the numbers rest on", 1)[1]
    rows = {r.split("|")[1].strip(): r for r in table_rows(text.split("\n## ", 1)[0])[1:]}
    std = rows["observation std of the two classes"]
    assert f"| {GAUSS_STD:g} |" in std and f"reporting seed {REPORTING_SEED}" in std
    seeds = calibration_seeds()
    assert f"base seeds {seeds[0]} and {seeds[1]}" in std and len(seeds) == 2
    means = " and ".join("(" + ", ".join(f"{x:g}" for x in m) + ")" for m in GAUSS_MEANS)
    assert f"| {means} |" in rows["observation means of the two classes"]
    assert f"| {SMOOTHING:g} |" in rows["smoothing λ per outcome, 9-outcome coding"]
