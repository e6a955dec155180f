"""Layouts: the text of a grid world, one character per cell (``#`` edge, ``.`` normal, ``~``
slippery, ``S`` start, ``G`` goal, or a terrain world's own characters), read, validated
(rows, S and G, G reachable from S) and drawn at random."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.limits import check_layout_file, check_seed, check_world

from .terrains import ACTION_DELTAS


def _check_row_length(row: str, i: int, layout, source: str) -> None:
    if len(row) != len(layout[0]):
        raise OrlError(
            f"{source}: row {i + 1} has {len(row)} cells, row 1 has {len(layout[0])}: "
            "all rows must have the same length"
        )


def validate_terrain_layout(layout, terrains, source: str = "layout") -> None:
    """Raise OrlError naming the first problem of a terrain world's layout."""
    if not layout or not layout[0]:
        raise OrlError(f"{source}: the layout has no cells")
    chars = {t.char: t for t in terrains}
    for i, row in enumerate(layout):
        _check_row_length(row, i, layout, source)
        bad = sorted(set(row) - set(chars))
        if bad:
            raise OrlError(
                f"{source}: row {i + 1} has character(s) {''.join(bad)!r} that no terrain "
                f"declares (terrains: {''.join(chars)})"
            )
    text = "".join(layout)
    starts = [t.char for t in terrains if t.start]
    if sum(text.count(c) for c in starts) != 1:
        raise OrlError(f"{source}: the start terrain {starts[0]!r} must be on exactly one cell")
    for t in terrains:
        if t.teleport is not None:
            if text.count(t.teleport) != 1:
                raise OrlError(
                    f"{source}: terrain {t.name!r} teleports to {t.teleport!r}, which must be "
                    f"on exactly one cell (found {text.count(t.teleport)})"
                )
            if not chars[t.teleport].standable:
                raise OrlError(
                    f"{source}: terrain {t.name!r} teleports onto a cell nobody stands on"
                )


def validate_layout(
    layout: tuple[str, ...] | list[str], source: str = "layout", echo: bool = True
) -> None:
    """Raise OrlError naming the first problem of a layout (and how to fix it).

    With ``echo`` off (a file that may not be a layout at all, e.g. ``layout = "/etc/passwd"``
    in a spec), a bad character is named by its place, never quoted.
    """
    if len(layout) < 3:
        raise OrlError(f"{source}: needs at least 3 rows (an edge ring around the interior)")
    width = len(layout[0])
    for i, row in enumerate(layout):
        _check_row_length(row, i, layout, source)
        bad = sorted(set(row) - set(CELL_CHARS))
        if bad and not echo:
            col = next(j for j, ch in enumerate(row) if ch not in CELL_CHARS)
            raise OrlError(
                f"{source}: not a layout: row {i + 1}, column {col + 1} is not a cell "
                "character (use # edge, . normal, ~ slippery, S start, G goal)"
            )
        if bad:
            raise OrlError(
                f"{source}: row {i + 1} has unknown character(s) {''.join(bad)!r}: "
                "use # edge, . normal, ~ slippery, S start, G goal"
            )
    if width < 3:
        raise OrlError(f"{source}: needs at least 3 columns (an edge ring around the interior)")
    text = "".join(layout)
    for ch, label in (("S", "start"), ("G", "goal")):
        if text.count(ch) != 1:
            raise OrlError(
                f"{source}: found {text.count(ch)} {label} cells ({ch!r}), need exactly one"
            )
    ring = layout[0] + layout[-1] + "".join(r[0] + r[-1] for r in layout)
    if set(ring) != {"#"}:
        raise OrlError(f"{source}: the outer ring must be all edge cells '#'")
    _check_reachable(layout, source)


def _check_reachable(layout, source: str) -> None:
    """Breadth-first search over non-terminal cells from S; G must be entered."""
    h, w = len(layout), len(layout[0])
    start = next((r, c) for r in range(h) for c in range(w) if layout[r][c] == "S")
    seen, queue = {start}, deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ACTION_DELTAS:
            nr, nc = r + dr, c + dc
            if layout[nr][nc] == "G":
                return
            if layout[nr][nc] in ".~S" and (nr, nc) not in seen:
                seen.add((nr, nc))
                queue.append((nr, nc))
    raise OrlError(f"{source}: the goal G cannot be reached from S without crossing an edge cell")


def read_text(path: Path, what: str) -> str:
    """A world's text file, its size checked before it is read; one-line errors."""
    try:
        if path.exists() and not path.is_file():  # a FIFO's read would block for ever
            raise OrlError(f"cannot read {what} {path}: not a regular file; give a file")
        check_layout_file(path.stat().st_size, f"{what} {path}")
        return path.read_text()
    except OSError as exc:
        raise OrlError(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise OrlError(f"cannot read {what} {path}: not a UTF-8 text file") from None


def read_layout(path: str | Path) -> tuple[str, ...]:
    """Read a layout text file (blank lines and lines starting with ';' are ignored)."""
    path = Path(path)
    text = read_text(path, "layout file")
    rows = [ln.rstrip("\n").rstrip() for ln in text.splitlines()]
    rows = tuple(r for r in rows if r and not r.startswith(";"))
    validate_layout(rows, source=str(path), echo=False)
    return rows


def random_layout(size: int, seed: int, slippery_fraction: float = 0.3) -> tuple[str, ...]:
    """A seeded random square layout: S bottom-left, G in the top-right quarter, slippery blobs.

    Slippery cells are grown as random-walk patches until ``slippery_fraction`` of the interior
    is covered; S and G stay non-slippery.
    """
    if size < 5:
        raise OrlError(f"random layout size {size} is too small: use a size of at least 5")
    if not 0.0 <= slippery_fraction < 1.0:
        raise OrlError(f"slippery fraction {slippery_fraction} must be in [0, 1)")
    check_world(size, size, "the random world")  # before the grid is allocated
    rng = np.random.default_rng(check_seed(seed, "layout seed", maximum=None))
    n = size - 2
    grid = np.full((size, size), "#")
    grid[1:-1, 1:-1] = "."
    start = (size - 2, 1)
    lo = 1 + n // 2
    goal = (int(rng.integers(1, max(2, lo))), int(rng.integers(lo, size - 1)))
    target = min(int(round(slippery_fraction * n * n)), n * n - 2)  # S and G stay normal
    placed = 0
    while placed < target:
        r, c = (int(x) for x in rng.integers(1, size - 1, size=2))
        for _ in range(int(rng.integers(3, 3 + n))):
            if placed >= target:
                break
            if grid[r, c] == "." and (r, c) not in (start, goal):
                grid[r, c] = "~"
                placed += 1
            dr, dc = ACTION_DELTAS[int(rng.integers(4))]
            r, c = min(max(r + dr, 1), size - 2), min(max(c + dc, 1), size - 2)
    grid[start] = "S"
    grid[goal] = "G"
    return tuple("".join(row) for row in grid)


CELL_CHARS = {"#": "edge", ".": "normal", "~": "slippery", "S": "start", "G": "goal"}
