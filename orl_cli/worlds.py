"""The slippery grid world of the paper's section 5.1 (fixed choices in DESIGN.md).

A layout is one character per cell: ``#`` edge (terminal, reward -1 on entry), ``.`` normal,
``~`` slippery, ``S`` start, ``G`` goal (terminal, reward +1 on entry). State ids are row-major
cell indices ``r * width + c`` of the full grid. The transition model is kept in the common
"mapping" parameterization of the paper's section 3.1: the next state is a displacement
``o`` in {-1, 0, 1}^2 (9 outcomes, index ``(dr + 1) * 3 + (dc + 1)``; 4 is "stay").
"""

from __future__ import annotations

import hashlib
import json
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import OrlError
from .resources import data_path

ACTIONS = ("up", "down", "left", "right")
ACTION_DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))
N_ACTIONS = 4
N_OUTCOMES = 9
STAY = 4
CELL_CHARS = {"#": "edge", ".": "normal", "~": "slippery", "S": "start", "G": "goal"}
DEFAULT_LAYOUT = data_path("worlds", "default.txt")


def outcome_index(dr: int, dc: int) -> int:
    """Index of the displacement (dr, dc) among the 9 outcomes."""
    return (dr + 1) * 3 + (dc + 1)


OUTCOME_DELTAS = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])


@dataclass(frozen=True)
class World:
    """A grid world: layout plus dynamics parameters.

    Parameters
    ----------
    layout : tuple of str
        Rows of the map, one character per cell (see module docstring).
    gamma : float
        Discount factor, 0 <= gamma < 1.
    fail_slippery, fail_normal : float
        Probability that a move fails (the robot stays) on slippery / normal cells.
    """

    layout: tuple[str, ...]
    gamma: float = 0.99
    fail_slippery: float = 0.8
    fail_normal: float = 0.15
    name: str = field(default="", compare=False)

    def __post_init__(self):
        object.__setattr__(self, "layout", tuple(self.layout))
        validate_layout(self.layout)
        for label, p in (("fail_slippery", self.fail_slippery), ("fail_normal", self.fail_normal)):
            if not 0.0 <= p <= 1.0:
                raise OrlError(f"{label} = {p} is not a probability: give a value in [0, 1]")
        if not 0.0 <= self.gamma < 1.0:
            raise OrlError(f"gamma = {self.gamma} must satisfy 0 <= gamma < 1")

    # --- geometry ---------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return len(self.layout)

    @property
    def width(self) -> int:
        return len(self.layout[0])

    @property
    def n_states(self) -> int:
        return self.height * self.width

    @cached_property
    def cells(self) -> np.ndarray:
        """Characters of the map, flattened row-major (index = state id)."""
        return np.array([ch for row in self.layout for ch in row])

    @cached_property
    def start(self) -> int:
        return int(np.flatnonzero(self.cells == "S")[0])

    @cached_property
    def goal(self) -> int:
        return int(np.flatnonzero(self.cells == "G")[0])

    @cached_property
    def terminal(self) -> np.ndarray:
        return (self.cells == "#") | (self.cells == "G")

    @cached_property
    def slippery(self) -> np.ndarray:
        return self.cells == "~"

    @cached_property
    def learnable_states(self) -> np.ndarray:
        """Non-terminal cells, ascending; every one of them x 4 actions is learnable."""
        return np.flatnonzero(~self.terminal)

    @cached_property
    def learnable_index(self) -> np.ndarray:
        """Map state id -> position in ``learnable_states`` (-1 for terminal cells)."""
        idx = np.full(self.n_states, -1, dtype=np.int64)
        idx[self.learnable_states] = np.arange(len(self.learnable_states))
        return idx

    @property
    def n_learnable(self) -> int:
        return len(self.learnable_states)

    @cached_property
    def rewards(self) -> np.ndarray:
        """Reward for entering each state: +1 goal, -1 edge, 0 otherwise."""
        r = np.zeros(self.n_states)
        r[self.cells == "G"] = 1.0
        r[self.cells == "#"] = -1.0
        return r

    @cached_property
    def outcome_next_state(self) -> np.ndarray:
        """(n_learnable, 9) next-state id of each displacement from each learnable state."""
        rows, cols = np.divmod(self.learnable_states, self.width)
        nr = rows[:, None] + OUTCOME_DELTAS[None, :, 0]
        nc = cols[:, None] + OUTCOME_DELTAS[None, :, 1]
        return nr * self.width + nc

    @cached_property
    def outcome_rewards(self) -> np.ndarray:
        """(n_learnable, 4, 9) reward of each displacement outcome of each learnable pair."""
        r = self.rewards[self.outcome_next_state]
        return np.broadcast_to(r[:, None, :], (self.n_learnable, N_ACTIONS, N_OUTCOMES))

    @cached_property
    def outcome_terminal(self) -> np.ndarray:
        """(n_learnable, 9) True where an outcome ends the episode."""
        return self.terminal[self.outcome_next_state]

    def outcome_of(self, state: np.ndarray, next_state: np.ndarray) -> np.ndarray:
        """Displacement index of each transition; -1 where it is not a one-cell step."""
        state, next_state = np.asarray(state), np.asarray(next_state)
        dr = next_state // self.width - state // self.width
        dc = next_state % self.width - state % self.width
        ok = (np.abs(dr) <= 1) & (np.abs(dc) <= 1)
        return np.where(ok, (dr + 1) * 3 + (dc + 1), -1)

    # --- the true model ---------------------------------------------------------------------
    @cached_property
    def true_outcome_probs(self) -> np.ndarray:
        """(n_learnable, 4, 9) true displacement distribution of every learnable pair."""
        fail = np.where(self.slippery[self.learnable_states], self.fail_slippery, self.fail_normal)
        probs = np.zeros((self.n_learnable, N_ACTIONS, N_OUTCOMES))
        for a, (dr, dc) in enumerate(ACTION_DELTAS):
            probs[:, a, STAY] = fail
            probs[:, a, outcome_index(dr, dc)] = 1.0 - fail
        return probs

    @property
    def slippery_fraction(self) -> float:
        """Fraction of interior cells that are slippery."""
        interior = [row[1:-1] for row in self.layout[1:-1]]
        n = sum(len(r) for r in interior)
        return sum(r.count("~") for r in interior) / n

    # --- identity and files -----------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "schema_version": 1,
            "layout": list(self.layout),
            "gamma": self.gamma,
            "fail_slippery": self.fail_slippery,
            "fail_normal": self.fail_normal,
        }

    @cached_property
    def fingerprint(self) -> str:
        """Short hash of the layout and dynamics: identifies the world in model files."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def render_rows(self) -> list[str]:
        return list(self.layout)


def validate_layout(layout: tuple[str, ...] | list[str], source: str = "layout") -> None:
    """Raise OrlError naming the first problem of a layout (and how to fix it)."""
    if len(layout) < 3:
        raise OrlError(f"{source}: needs at least 3 rows (an edge ring around the interior)")
    width = len(layout[0])
    for i, row in enumerate(layout):
        if len(row) != width:
            raise OrlError(
                f"{source}: row {i + 1} has {len(row)} cells, row 1 has {width}: "
                "all rows must have the same length"
            )
        bad = sorted(set(row) - set(CELL_CHARS))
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


def read_layout(path: str | Path) -> tuple[str, ...]:
    """Read a layout text file (blank lines and lines starting with ';' are ignored)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise OrlError(f"cannot read layout file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise OrlError(f"cannot read layout file {path}: not a UTF-8 text file") from None
    rows = [ln.rstrip("\n").rstrip() for ln in text.splitlines()]
    rows = tuple(r for r in rows if r and not r.startswith(";"))
    validate_layout(rows, source=str(path))
    return rows


def load_world(
    path: str | Path | None = None,
    gamma: float = 0.99,
    fail_slippery: float = 0.8,
    fail_normal: float = 0.15,
) -> World:
    """World from a layout file (default: the committed paper-like map)."""
    path = Path(path) if path is not None else DEFAULT_LAYOUT
    return World(read_layout(path), gamma, fail_slippery, fail_normal, name=path.stem)


def random_layout(size: int, seed: int, slippery_fraction: float = 0.3) -> tuple[str, ...]:
    """A seeded random square layout: S bottom-left, G in the top-right quarter, slippery blobs.

    Slippery cells are grown as random-walk patches until ``slippery_fraction`` of the interior
    is covered; S and G stay non-slippery.
    """
    if size < 5:
        raise OrlError(f"random layout size {size} is too small: use a size of at least 5")
    if not 0.0 <= slippery_fraction < 1.0:
        raise OrlError(f"slippery fraction {slippery_fraction} must be in [0, 1)")
    rng = np.random.default_rng(seed)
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


def world_from_dict(d: dict, source: str = "world.json") -> World:
    """World from the JSON form written by ``World.to_dict``."""
    if not isinstance(d, dict) or "layout" not in d:
        raise OrlError(f"{source}: missing key 'layout' (a list of row strings)")
    layout = d["layout"]
    if not isinstance(layout, list) or not all(isinstance(r, str) for r in layout):
        raise OrlError(f"{source}: 'layout' must be a list of row strings")
    validate_layout(layout, source=source)
    try:
        return World(
            tuple(layout),
            gamma=float(d.get("gamma", 0.99)),
            fail_slippery=float(d.get("fail_slippery", 0.8)),
            fail_normal=float(d.get("fail_normal", 0.15)),
        )
    except (TypeError, ValueError) as exc:
        if isinstance(exc, OrlError):
            raise OrlError(f"{source}: {exc}") from None
        raise OrlError(f"{source}: gamma and failure probabilities must be numbers") from None
