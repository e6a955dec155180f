"""Grid worlds: the slippery world of the paper's section 5.1 and terrain worlds.

The paper's layout is one character per cell: ``#`` edge (terminal, reward -1 on entry), ``.``
normal, ``~`` slippery, ``S`` start, ``G`` goal (terminal, reward +1 on entry). A terrain world
(a world TOML file, orl_cli/terrains.py) declares its own cell types. State ids are row-major
cell indices ``r * width + c`` of the full grid. The transition model is kept in the common
"mapping" parameterization of the paper's section 3.1: the next state is a displacement
``o`` in {-1, 0, 1}^2 (9 outcomes, index ``(dr + 1) * 3 + (dc + 1)``; 4 is "stay").
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from collections import deque
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import OrlError
from .limits import check_layout_file, check_seed, check_world
from .resources import data_path
from .terrains import (  # noqa: F401  (the names callers import from worlds)
    ACTION_DELTAS,
    ACTIONS,
    N_ACTIONS,
    N_OUTCOMES,
    STAY,
    Terrain,
    outcome_index,
    paper_terrains,
    parse_terrains,
    terrain_tables,
)

CELL_CHARS = {"#": "edge", ".": "normal", "~": "slippery", "S": "start", "G": "goal"}
DEFAULT_LAYOUT = data_path("worlds", "default.txt")
OUTCOME_DELTAS = np.array([(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
WORLD_SCHEMA_VERSION = 2  # 1: the paper's two-kind world; 2: terrain worlds
OUTCOME_CHUNK = 2**16  # transitions at a time in World.outcome_of


@dataclass(frozen=True)
class World:
    """A grid world: layout plus dynamics.

    Parameters
    ----------
    layout : tuple of str
        Rows of the map, one character per cell.
    gamma : float
        Discount factor, 0 <= gamma < 1.
    fail_slippery, fail_normal : float
        The paper's world (``terrains`` None): probability that a move fails (the robot
        stays) on slippery / normal cells.
    terrains : tuple of Terrain, optional
        A terrain world: the cell types of the layout (orl_cli/terrains.py); the failure
        probabilities are then unused.
    source : str
        Provenance of an imported world (JSON text, e.g. the Gymnasium environment it came
        from); part of the world's identity.
    """

    layout: tuple[str, ...]
    gamma: float = 0.99
    fail_slippery: float = 0.8
    fail_normal: float = 0.15
    name: str = field(default="", compare=False)
    terrains: tuple[Terrain, ...] | None = None
    source: str = ""

    def __post_init__(self):
        object.__setattr__(self, "layout", tuple(self.layout))
        if self.layout:  # its arrays and planning must fit before anything is built
            check_world(len(self.layout), max(len(r) for r in self.layout))
        if self.terrains is None:
            validate_layout(self.layout)
        else:
            object.__setattr__(self, "terrains", tuple(self.terrains))
            validate_terrain_layout(self.layout, self.terrains)
        for label, p in (("fail_slippery", self.fail_slippery), ("fail_normal", self.fail_normal)):
            if not 0.0 <= p <= 1.0:
                raise OrlError(f"{label} = {p} is not a probability: give a value in [0, 1]")
        if not 0.0 <= self.gamma < 1.0:
            raise OrlError(f"gamma = {self.gamma} must satisfy 0 <= gamma < 1")

    @property
    def is_terrain_world(self) -> bool:
        return self.terrains is not None

    @cached_property
    def terrain_set(self) -> tuple[Terrain, ...]:
        """The cell types (for the paper's world: edge, normal, slippery, start, goal)."""
        if self.terrains is not None:
            return self.terrains
        return paper_terrains(self.fail_slippery, self.fail_normal)

    @cached_property
    def tables(self):
        return terrain_tables(self.terrain_set)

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
    def terrain_of(self) -> np.ndarray:
        """(n_states,) terrain number of every cell."""
        index = {t.char: i for i, t in enumerate(self.terrain_set)}
        return np.array([index[ch] for ch in self.cells.tolist()], dtype=np.int64)

    @cached_property
    def start(self) -> int:
        return int(np.flatnonzero(self.tables.standable[self.terrain_of] & self._start_cells)[0])

    @cached_property
    def _start_cells(self) -> np.ndarray:
        starts = np.array([t.start for t in self.terrain_set])
        return starts[self.terrain_of]

    @cached_property
    def goal(self) -> int:
        """The goal cell of the paper's world (terrain worlds: the first best-rewarded end)."""
        ends = np.flatnonzero(self.terminal)
        if not len(ends):
            return -1
        return int(ends[np.argmax(self.rewards[ends])])

    @cached_property
    def terminal(self) -> np.ndarray:
        return self.tables.terminal[self.terrain_of]

    @cached_property
    def slippery(self) -> np.ndarray:
        return self.cells == "~" if self.terrains is None else np.zeros(self.n_states, bool)

    @cached_property
    def learnable_states(self) -> np.ndarray:
        """Cells an agent can stand on, ascending; every one of them x 4 actions is learnable."""
        return np.flatnonzero(self.tables.standable[self.terrain_of])

    @cached_property
    def learnable_index(self) -> np.ndarray:
        """Map state id -> position in ``learnable_states`` (-1 for other cells)."""
        idx = np.full(self.n_states, -1, dtype=np.int64)
        idx[self.learnable_states] = np.arange(len(self.learnable_states))
        return idx

    @property
    def n_learnable(self) -> int:
        return len(self.learnable_states)

    @cached_property
    def rewards(self) -> np.ndarray:
        """Reward for entering each cell (the paper's world: +1 goal, -1 edge, 0 otherwise)."""
        return self.tables.reward[self.terrain_of]

    # --- outcomes: where each of the 9 displacements of each learnable pair leads -----------
    @cached_property
    def _raw_outcomes(self):
        """Per learnable state and displacement: (destination, reward, ends episode)."""
        rows, cols = np.divmod(self.learnable_states, self.width)
        nr = rows[:, None] + OUTCOME_DELTAS[None, :, 0]
        nc = cols[:, None] + OUTCOME_DELTAS[None, :, 1]
        inside = (nr >= 0) & (nr < self.height) & (nc >= 0) & (nc < self.width)
        target = np.where(inside, nr * self.width + nc, self.learnable_states[:, None])
        tt = self.terrain_of[target]
        tab = self.tables
        blocked = ~inside | tab.blocking[tt]
        here = self.learnable_states[:, None]
        tele = ~blocked & tab.teleport[tt]
        dest = np.where(blocked, here, np.where(tele, self._teleport_dest[tt], target))
        reward = np.where(blocked, self.rewards[here], tab.reward[tt])
        ends = ~blocked & ~tele & tab.terminal[tt]
        return dest, reward, ends

    @cached_property
    def _teleport_dest(self) -> np.ndarray:
        """(T,) the cell each teleport terrain leads to (-1 for other terrains)."""
        dest = np.full(len(self.terrain_set), -1, dtype=np.int64)
        for i, t in enumerate(self.terrain_set):
            if t.teleport is not None:
                dest[i] = int(np.flatnonzero(self.cells == t.teleport)[0])
        return dest

    @cached_property
    def _canonical(self) -> np.ndarray:
        """(n_learnable, 9) the outcome that stands for each displacement in the data.

        Displacements that lead to the same cell (a bounce and "stay"; two moves into a
        teleport) are one observable outcome: the one whose displacement is the cell's own
        geometric offset when that leads there, else the first. Identity in the paper's world.
        """
        dest = self._raw_outcomes[0]
        here = self.learnable_states[:, None]
        geo = _geometric_outcome(here, dest, self.width)
        rows = np.arange(len(dest))[:, None]
        ok = (geo >= 0) & (dest[rows, np.maximum(geo, 0)] == dest)
        first = np.argmax(dest[:, :, None] == dest[:, None, :], axis=2)
        return np.where(ok, geo, first)

    @cached_property
    def outcome_next_state(self) -> np.ndarray:
        """(n_learnable, 9) next-state id of each displacement from each learnable state."""
        return self._raw_outcomes[0]

    @cached_property
    def outcome_terminal(self) -> np.ndarray:
        """(n_learnable, 9) True where an outcome ends the episode."""
        return self._raw_outcomes[2]

    @cached_property
    def _raw_probs(self) -> np.ndarray:
        return self.tables.moves[self.terrain_of[self.learnable_states]]

    @cached_property
    def true_outcome_probs(self) -> np.ndarray:
        """(n_learnable, 4, 9) true distribution of the observable outcome of every pair."""
        raw, canon = self._raw_probs, self._canonical
        if (canon == np.arange(N_OUTCOMES)).all():
            return raw.copy()
        probs = np.zeros_like(raw)
        rows = np.arange(len(raw))[:, None]
        for o in range(N_OUTCOMES):
            np.add.at(probs, (rows[:, 0], slice(None), canon[:, o]), raw[:, :, o])
        return probs

    @cached_property
    def outcome_rewards(self) -> np.ndarray:
        """(n_learnable, 4, 9) expected reward of each outcome of each pair (for merged
        outcomes the probability-weighted mean of the displacements they stand for)."""
        reward = np.broadcast_to(self._raw_outcomes[1][:, None, :], self._raw_probs.shape)
        canon = self._canonical
        if (canon == np.arange(N_OUTCOMES)).all():
            return reward
        raw, n = self._raw_probs, len(canon)
        num, den = np.zeros_like(raw), np.zeros_like(raw)
        for o in range(N_OUTCOMES):
            np.add.at(num, (np.arange(n), slice(None), canon[:, o]), raw[:, :, o] * reward[:, :, o])
            np.add.at(den, (np.arange(n), slice(None), canon[:, o]), raw[:, :, o])
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), reward)

    def outcome_of(self, state: np.ndarray, next_state: np.ndarray) -> np.ndarray:
        """Observable outcome index of each transition; -1 where ``next_state`` cannot follow
        ``state`` in one step (or ``state`` is not learnable)."""
        state, next_state = np.broadcast_arrays(np.asarray(state), np.asarray(next_state))
        if state.ndim != 1 or len(state) <= OUTCOME_CHUNK:
            return self._outcome_of(state, next_state)
        # in chunks: the (n, 9) candidates take ~170 B per transition
        out = np.empty(len(state), dtype=np.int64)
        for lo in range(0, len(state), OUTCOME_CHUNK):
            part = slice(lo, lo + OUTCOME_CHUNK)
            out[part] = self._outcome_of(state[part], next_state[part])
        return out

    def _outcome_of(self, state: np.ndarray, next_state: np.ndarray) -> np.ndarray:
        ok = (state >= 0) & (state < self.n_states)
        li = self.learnable_index[np.where(ok, state, 0)]
        ok &= li >= 0
        dest = self.outcome_next_state[np.maximum(li, 0)]
        canon = self._canonical[np.maximum(li, 0)]
        hit = dest == np.asarray(next_state)[..., None]
        pick = np.argmax(hit, axis=-1)
        o = np.take_along_axis(canon, pick[..., None], axis=-1)[..., 0]
        return np.where(ok & hit.any(axis=-1), o, -1)

    @property
    def slippery_fraction(self) -> float:
        """Fraction of interior cells that are slippery (the paper's world)."""
        interior = [row[1:-1] for row in self.layout[1:-1]]
        n = sum(len(r) for r in interior)
        return sum(r.count("~") for r in interior) / n if n else 0.0

    def terrain_counts(self) -> dict[str, int]:
        """Number of cells of each terrain, by name."""
        counts = np.bincount(self.terrain_of, minlength=len(self.terrain_set))
        return {t.name: int(c) for t, c in zip(self.terrain_set, counts, strict=True)}

    # --- identity and files -----------------------------------------------------------------
    def to_dict(self) -> dict:
        if self.terrains is None:
            return {
                "schema_version": 1,
                "layout": list(self.layout),
                "gamma": self.gamma,
                "fail_slippery": self.fail_slippery,
                "fail_normal": self.fail_normal,
            }
        d = {
            "schema_version": WORLD_SCHEMA_VERSION,
            "layout": list(self.layout),
            "gamma": self.gamma,
            "terrains": [t.to_dict() for t in self.terrains],
        }
        if self.source:
            d["source"] = json.loads(self.source)
        return d

    @cached_property
    def fingerprint(self) -> str:
        """Short hash of the layout and dynamics: identifies the world in model files."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def render_rows(self) -> list[str]:
        return list(self.layout)


def _geometric_outcome(state: np.ndarray, dest: np.ndarray, width: int) -> np.ndarray:
    """The displacement index from ``state`` to ``dest`` where they are neighbours, else -1."""
    dr = dest // width - state // width
    dc = dest % width - state % width
    ok = (np.abs(dr) <= 1) & (np.abs(dc) <= 1)
    return np.where(ok, (dr + 1) * 3 + (dc + 1), -1)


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


def _read_text(path: Path, what: str) -> str:
    """A world's text file, its size checked before it is read; one-line errors."""
    try:
        check_layout_file(path.stat().st_size, f"{what} {path}")
        return path.read_text()
    except OSError as exc:
        raise OrlError(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise OrlError(f"cannot read {what} {path}: not a UTF-8 text file") from None


def read_layout(path: str | Path) -> tuple[str, ...]:
    """Read a layout text file (blank lines and lines starting with ';' are ignored)."""
    path = Path(path)
    text = _read_text(path, "layout file")
    rows = [ln.rstrip("\n").rstrip() for ln in text.splitlines()]
    rows = tuple(r for r in rows if r and not r.startswith(";"))
    validate_layout(rows, source=str(path), echo=False)
    return rows


def load_world(
    path: str | Path | None = None,
    gamma: float | None = None,
    fail_slippery: float | None = None,
    fail_normal: float | None = None,
) -> World:
    """World from a layout, world TOML or ``world.json`` file (default: the paper-like map).

    ``gamma`` (and for the paper's two-kind worlds the failure probabilities) override the
    file's; None keeps them (layouts: 0.99, 0.8, 0.15).
    """
    path = Path(path) if path is not None else DEFAULT_LAYOUT
    if is_world_file(path):
        world = read_world_file(path)
        if world.is_terrain_world:
            if fail_slippery is not None or fail_normal is not None:
                raise OrlError(
                    f"{path}: failure probabilities are for the paper's two-kind layouts; a "
                    "terrain world's moves are set in its file"
                )
            if gamma is None:
                return world
            return _world(str(path), world.layout, **_with_gamma(world, gamma))
        return replace(
            world,
            gamma=world.gamma if gamma is None else gamma,
            fail_slippery=world.fail_slippery if fail_slippery is None else fail_slippery,
            fail_normal=world.fail_normal if fail_normal is None else fail_normal,
        )
    return World(
        read_layout(path),
        0.99 if gamma is None else gamma,
        0.8 if fail_slippery is None else fail_slippery,
        0.15 if fail_normal is None else fail_normal,
        name=path.stem,
    )


def _with_gamma(world: World, gamma: float) -> dict:
    return {"gamma": gamma, "terrains": world.terrains, "source": world.source, "name": world.name}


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


# "dataset_id": a dataset's world.json names its dataset (datasets.py); not the world's
WORLD_KEYS = {
    *("schema_version", "name", "layout", "gamma", "terrains", "source", "description"),
    "dataset_id",
}
LEGACY_KEYS = {"schema_version", "layout", "gamma", "fail_slippery", "fail_normal", "dataset_id"}


def world_from_dict(d: dict, source: str = "world.json", text_layout: bool = False) -> World:
    """World from the JSON form written by ``World.to_dict`` (or a world TOML's table, whose
    layout may be one multi-line string: ``text_layout``)."""
    if not isinstance(d, dict) or "layout" not in d:
        raise OrlError(f"{source}: missing key 'layout' (a list of row strings)")
    version = d.get("schema_version", 1)
    if not _is_int(version) or not 1 <= version <= WORLD_SCHEMA_VERSION:
        raise OrlError(
            f"{source}: schema_version {version!r} is not one this orl reads "
            f"(1..{WORLD_SCHEMA_VERSION}): upgrade orl"
        )
    layout = d["layout"]
    if text_layout and isinstance(layout, str):  # a TOML multi-line string
        layout = [r.strip() for r in layout.splitlines() if r.strip()]
    if not isinstance(layout, list) or not all(isinstance(r, str) for r in layout):
        raise OrlError(f"{source}: 'layout' must be a list of row strings")
    if "terrains" not in d:
        unknown = sorted(set(d) - LEGACY_KEYS)
        if unknown:
            raise OrlError(f"{source}: unknown key(s) {', '.join(unknown)}")
        validate_layout(layout, source=source)
        return _world(
            source, tuple(layout), **_numbers(d, source, ("fail_slippery", "fail_normal"))
        )
    unknown = sorted(set(d) - WORLD_KEYS)
    if unknown:
        raise OrlError(
            f"{source}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(WORLD_KEYS)}"
        )
    terrains = parse_terrains(d["terrains"], source)
    validate_terrain_layout(layout, terrains, source=source)
    origin = d.get("source")
    if origin is not None and not isinstance(origin, dict):
        raise OrlError(f"{source}: 'source' must be a table")
    name = d.get("name", "")
    if not isinstance(name, str):
        raise OrlError(f"{source}: 'name' must be a string")
    return _world(
        source,
        tuple(layout),
        terrains=terrains,
        source=json.dumps(origin, sort_keys=True) if origin else "",
        name=name,
        **_numbers(d, source, ()),
    )


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _numbers(d: dict, source: str, keys: tuple[str, ...]) -> dict:
    defaults = {"gamma": 0.99, "fail_slippery": 0.8, "fail_normal": 0.15}
    out = {}
    for key in ("gamma", *keys):
        v = d.get(key, defaults[key])
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise OrlError(f"{source}: '{key}' must be a number, not {v!r}")
        out[key] = float(v)
    return out


def _world(where: str, layout, **kwargs) -> World:
    try:
        return World(layout, **kwargs)
    except OrlError as exc:
        raise OrlError(f"{where}: {exc}") from None


def read_world_file(path: str | Path) -> World:
    """A world TOML (terrains) or JSON (``world.json``) file."""
    path = Path(path)
    if path.is_dir():
        raise OrlError(f"{path} is a directory: give a world file (.toml, .json or a layout)")
    text = _read_text(path, "world file")
    if path.suffix.lower() == ".toml":
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise OrlError(f"{path}: not valid TOML ({exc})") from None
    else:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise OrlError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
        except RecursionError:
            raise OrlError(f"{path}: JSON nested too deeply to be a world file") from None
    world = world_from_dict(d, source=str(path), text_layout=path.suffix.lower() == ".toml")
    return replace(world, name=world.name or path.stem)


def is_world_file(path: str | Path) -> bool:
    """A TOML or JSON world (anything else is read as a layout text file)."""
    return Path(path).suffix.lower() in (".toml", ".json")


# --- writing world TOML ---------------------------------------------------------------------
def world_to_toml(world: World) -> str:
    """The world as a world TOML file (docs/formats.md), read back by ``load_world``."""
    d = world.to_dict()
    lines = [f"schema_version = {d['schema_version']}"]
    if world.name:
        lines.append(f"name = {_toml_value(world.name)}")
    lines.append(f"gamma = {_toml_value(world.gamma)}")
    lines.append('layout = """\n' + "\n".join(world.layout) + '\n"""')
    for key in ("fail_slippery", "fail_normal"):
        if key in d:
            lines.append(f"{key} = {_toml_value(d[key])}")
    if "source" in d:
        lines += ["", "[source]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d["source"].items()]
    for t in d.get("terrains", []):
        lines += ["", f"[terrains.{_toml_key(t['name'])}]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in t.items() if k != "name"]
    return "\n".join(lines) + "\n"


def _toml_key(k: str) -> str:
    bare = k.replace("-", "").replace("_", "")
    return k if bare.isascii() and bare.isalnum() else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not np.isfinite(v):
            raise OrlError(f"cannot write {v} to a world file: TOML worlds hold finite numbers")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        items = [f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    raise OrlError(f"cannot write {v!r} to a world file")
