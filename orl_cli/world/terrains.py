"""Terrains: the cell types of a grid world, each with its own dynamics, reward, end flag and
observation distribution (DESIGN.md "Terrain worlds"; file format in docs/formats.md).

A terrain's dynamics are, per action, a distribution over the 9 displacement outcomes of the
paper's "mapping" parameterization (section 3.1): the fail-to-stay moves of the paper's world,
FrozenLake's sideways slips, drift or wind. Where a displacement would leave the grid or enter a
*blocking* terrain (a wall) the agent stays in place; entering a *teleport* terrain puts it on
the one cell of the terrain named by ``teleport`` (CliffWalking's cliff sends it to the start).

The paper's two-kind world is the terrain set of ``paper_terrains``: its true model and its
observations are the same numbers as before terrains existed (a test holds them).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.plaintext import is_utf8, printable

ACTIONS = ("up", "down", "left", "right")
ACTION_DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1))
N_ACTIONS = 4
N_OUTCOMES = 9
STAY = 4

# displacement names: compass (absolute) and relative to the action's direction
COMPASS = {
    "n": (-1, 0),
    "s": (1, 0),
    "w": (0, -1),
    "e": (0, 1),
    "nw": (-1, -1),
    "ne": (-1, 1),
    "sw": (1, -1),
    "se": (1, 1),
    "stay": (0, 0),
}
RELATIVE = (
    "forward",
    "back",
    "left",
    "right",
    "stay",
    "forward-left",
    "forward-right",
    "back-left",
    "back-right",
)
DEFAULT_MEAN = (1.0, 1.0)
DEFAULT_STD = 0.5
DEFAULT_LEVELS = (0.7, 0.2, 0.1)
PROB_TOL = 1e-9


def outcome_index(dr: int, dc: int) -> int:
    """Index of the displacement (dr, dc) among the 9 outcomes: (dr + 1) * 3 + (dc + 1)."""
    return (dr + 1) * 3 + (dc + 1)


def _relative_delta(name: str, forward: tuple[int, int]) -> tuple[int, int]:
    dr, dc = forward
    left, right, back = (-dc, dr), (dc, -dr), (-dr, -dc)
    parts = {"forward": forward, "back": back, "left": left, "right": right, "stay": (0, 0)}
    r = c = 0
    for part in name.split("-"):
        r, c = r + parts[part][0], c + parts[part][1]
    return r, c


@dataclass(frozen=True)
class Terrain:
    """One cell type.

    Parameters
    ----------
    name, char : str
        The terrain's name and its one-character symbol in the layout.
    terminal : bool
        Entering it ends the episode.
    reward : float
        Reward on entering a cell of this terrain (also for staying on it, e.g. after a bounce).
    blocking : bool
        A wall: a move into it leaves the agent in place.
    teleport : str or None
        Entering it puts the agent on the (single) cell of this character instead.
    start : bool
        The episode starts on the (single) cell of this terrain.
    moves : tuple of 4 tuples of 9 floats, or None
        Per action (up, down, left, right), the distribution over the 9 displacements; only
        for terrains an agent can stand on (not terminal, blocking or teleport).
    obs_mean, obs_std, obs_levels
        The observation distribution of regions of this terrain: Gaussian mean and std of the
        informative dimensions; for discrete observations, the distribution over levels of each
        informative dimension.
    colour : str or None
        Colour in pictures and in ``orl world show``: #rrggbb (names of ``COLOUR_NAMES`` are
        read as their hex).
    """

    name: str
    char: str
    terminal: bool = False
    reward: float = 0.0
    blocking: bool = False
    teleport: str | None = None
    start: bool = False
    moves: tuple[tuple[float, ...], ...] | None = None
    obs_mean: tuple[float, ...] = DEFAULT_MEAN
    obs_std: tuple[float, ...] = (DEFAULT_STD, DEFAULT_STD)
    obs_levels: tuple[float, ...] = DEFAULT_LEVELS
    colour: str | None = None

    @property
    def standable(self) -> bool:
        """An agent can stand on it (and so learn its moves)."""
        return not (self.terminal or self.blocking or self.teleport)

    @property
    def observation_key(self) -> tuple:
        return (self.obs_mean, self.obs_std, self.obs_levels)

    def to_dict(self) -> dict:
        d = {"name": self.name, "char": self.char}
        for key in ("terminal", "blocking", "start"):
            if getattr(self, key):
                d[key] = True
        if self.reward:
            d["reward"] = self.reward
        if self.teleport:
            d["teleport"] = self.teleport
        if self.moves is not None:
            d["actions"] = {
                a: {_compass_name(o): p for o, p in enumerate(row) if p}
                for a, row in zip(ACTIONS, self.moves, strict=True)
            }
        if self.standable:
            d["observation"] = {
                "mean": list(self.obs_mean),
                "std": list(self.obs_std),
                "levels": list(self.obs_levels),
            }
        if self.colour:
            d["colour"] = self.colour
        return d


def _compass_name(o: int) -> str:
    dr, dc = divmod(o, 3)
    return next(k for k, v in COMPASS.items() if v == (dr - 1, dc - 1))


def relative_moves(moves) -> dict[str, float]:
    """The moves of action "up" named relative to it (forward, left, ...): how a terrain
    reads; absolute-only dynamics (wind) show as compass names when they are not symmetric."""
    up = np.asarray(moves[0])
    names = {outcome_index(*_relative_delta(k, ACTION_DELTAS[0])): k for k in RELATIVE}
    return {names[o]: float(p) for o, p in enumerate(up) if p > 0}


def fail_to_stay(fail: float) -> tuple[tuple[float, ...], ...]:
    """The paper's dynamics: the move succeeds with probability 1 - fail, else stay."""
    rows = []
    for dr, dc in ACTION_DELTAS:
        row = [0.0] * N_OUTCOMES
        row[STAY] = fail
        row[outcome_index(dr, dc)] = 1.0 - fail
        rows.append(tuple(row))
    return tuple(rows)


def paper_terrains(fail_slippery: float, fail_normal: float) -> tuple[Terrain, ...]:
    """The paper's world (section 5.1): edge, normal, slippery, start and goal cells."""
    return (
        Terrain("edge", "#", terminal=True, reward=-1.0, colour="#5a5a5a"),
        Terrain("normal", ".", moves=fail_to_stay(fail_normal), colour="#ffffff"),
        Terrain(
            "slippery",
            "~",
            moves=fail_to_stay(fail_slippery),
            obs_mean=(4.0, 4.0),
            obs_levels=(0.1, 0.2, 0.7),
            colour="#7fd6e8",
        ),
        Terrain("start", "S", start=True, moves=fail_to_stay(fail_normal), colour="#8fd18f"),
        Terrain("goal", "G", terminal=True, reward=1.0, colour="#f3d36b"),
    )


# --- parsing (world TOML / JSON) --------------------------------------------------------------
def _prob_table(d, where: str) -> list[float]:
    """A {displacement name: probability} table of one action as 9 probabilities."""
    if not isinstance(d, dict) or not d:
        raise OrlError(f"{where}: give a table of displacement = probability")
    row = [0.0] * N_OUTCOMES
    for key, p in d.items():
        if key not in COMPASS:
            raise OrlError(f"{where}: unknown displacement {key!r}; use {', '.join(COMPASS)}")
        row[outcome_index(*COMPASS[key])] += _probability(p, f"{where}.{key}")
    return row


def _probability(p, where: str) -> float:
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0 <= p <= 1:
        raise OrlError(f"{where} = {p!r} is not a probability: give a number in [0, 1]")
    return float(p)


def parse_moves(d: dict, where: str) -> tuple[tuple[float, ...], ...]:
    if ("moves" in d) == ("actions" in d):
        raise OrlError(
            f"{where}: give its dynamics as 'moves' (relative to the action: forward = 0.8, "
            "stay = 0.2) or as 'actions' (per action, compass: up = {{n = 0.8, stay = 0.2}}), "
            "exactly one of them"
        )
    if "moves" in d:
        rel = d["moves"]
        if not isinstance(rel, dict) or not rel:
            raise OrlError(f"{where}.moves: give a table such as {{forward = 0.8, stay = 0.2}}")
        rows = []
        for forward in ACTION_DELTAS:
            row = [0.0] * N_OUTCOMES
            for key, p in rel.items():
                if key not in RELATIVE:
                    raise OrlError(
                        f"{where}.moves: unknown move {key!r}; use {', '.join(RELATIVE)}"
                    )
                o = outcome_index(*_relative_delta(key, forward))
                row[o] += _probability(p, f"{where}.moves.{key}")
            rows.append(row)
    else:
        acts = d["actions"]
        if not isinstance(acts, dict) or sorted(acts) != sorted(ACTIONS):
            raise OrlError(f"{where}.actions: give a table for each of {', '.join(ACTIONS)}")
        rows = [_prob_table(acts[a], f"{where}.actions.{a}") for a in ACTIONS]
    for a, row in zip(ACTIONS, rows, strict=True):
        if abs(math.fsum(row) - 1.0) > PROB_TOL:
            raise OrlError(
                f"{where}: the probabilities of action {a} sum to {math.fsum(row):g}, not 1"
            )
    return tuple(tuple(r) for r in rows)


def _floats(v, where: str, positive: bool = False) -> tuple[float, ...]:
    vals = v if isinstance(v, list) else [v]
    ok = vals and all(not isinstance(x, bool) and isinstance(x, int | float) for x in vals)
    ok = ok and all(math.isfinite(x) and (x > 0 if positive else True) for x in vals)
    if not ok:
        kind = "positive numbers" if positive else "finite numbers"
        raise OrlError(f"{where} must be a number or a list of {kind}, not {v!r}")
    return tuple(float(x) for x in vals)


def _observation(d, where: str) -> dict:
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise OrlError(f"{where}: give a table with mean, std and/or levels")
    unknown = sorted(set(d) - {"mean", "std", "levels"})
    if unknown:
        raise OrlError(f"{where}: unknown key(s) {', '.join(unknown)}; use mean, std, levels")
    out = {}
    mean = _floats(d.get("mean", list(DEFAULT_MEAN)), f"{where}.mean")
    std = _floats(d.get("std", DEFAULT_STD), f"{where}.std", positive=True)
    if len(std) == 1:
        std = std * len(mean)
    if len(std) != len(mean):
        raise OrlError(f"{where}: std has {len(std)} values, mean {len(mean)}: give one per mean")
    out["obs_mean"], out["obs_std"] = mean, std
    if "levels" in d:
        levels = _floats(d["levels"], f"{where}.levels")
        if len(levels) < 2 or min(levels) < 0 or abs(math.fsum(levels) - 1) > PROB_TOL:
            raise OrlError(f"{where}.levels must be two or more probabilities summing to 1")
        out["obs_levels"] = levels
    return out


TERRAIN_KEYS = {
    "name",
    "char",
    "terminal",
    "reward",
    "blocking",
    "teleport",
    "start",
    "moves",
    "actions",
    "observation",
    "colour",
    "like",
}


def parse_terrains(table, source: str) -> tuple[Terrain, ...]:
    """Terrains from a world file's ``terrains`` table ({name: {...}}) or list (JSON form)."""
    if isinstance(table, dict):
        items = [(name, d) for name, d in table.items()]
    elif isinstance(table, list):
        items = [(d.get("name") if isinstance(d, dict) else None, d) for d in table]
    else:
        raise OrlError(f"{source}: 'terrains' must be a table of terrains")
    if not items:
        raise OrlError(f"{source}: 'terrains' declares no terrain")
    raw = {}
    for name, d in items:
        where = f"{source}: terrain {name!r}"
        if not isinstance(name, str) or not name or not isinstance(d, dict):
            raise OrlError(f"{source}: every terrain needs a name and a table of keys")
        if not is_utf8(name):  # a lone surrogate (JSON "\ud800"): no file or terminal takes it
            raise OrlError(f"{source}: terrain {printable(name)!r}: the name is not valid Unicode")
        unknown = sorted(set(d) - TERRAIN_KEYS)
        if unknown:
            raise OrlError(f"{where}: unknown key(s) {', '.join(unknown)}")
        raw[name] = d
    terrains = [_terrain(name, _resolve_like(name, raw, source), source) for name in raw]
    _check_terrain_set(terrains, source)
    return tuple(terrains)


def _resolve_like(name: str, raw: dict, source: str) -> dict:
    """A terrain's keys, with those it does not give taken from the terrain it is ``like``."""
    d, seen = dict(raw[name]), [name]
    while "like" in d:
        base = d.pop("like")
        if not isinstance(base, str):
            raise OrlError(
                f"{source}: terrain {name!r}: 'like' must be the name of one other terrain, "
                f"not {printable(repr(base))[:60]}"
            )
        if base in seen:
            cycle = " -> ".join(repr(n) for n in [*seen, base])
            raise OrlError(f"{source}: terrain {name!r}: 'like' makes a cycle ({cycle}): break it")
        if base not in raw:
            raise OrlError(f"{source}: terrain {name!r}: 'like' names {base!r}, no other terrain")
        seen.append(base)
        inherited = {k: v for k, v in raw[base].items() if k not in ("char", "start", "name")}
        if "moves" in d or "actions" in d:
            inherited.pop("moves", None)
            inherited.pop("actions", None)
        d = {**inherited, **d}
    return d


# colour names that rich (world show) and matplotlib (figures) both read, as the hex both
# are given: the terminal and the figure show the same colour
COLOUR_NAMES = {
    "black": "#000000",
    "white": "#ffffff",
    "grey": "#808080",
    "gray": "#808080",
    "red": "#ff0000",
    "green": "#008000",
    "blue": "#0000ff",
    "yellow": "#ffff00",
    "cyan": "#00ffff",
    "magenta": "#ff00ff",
    "orange": "#ffa500",
    "purple": "#800080",
    "brown": "#a52a2a",
    "pink": "#ffc0cb",
}
HEX_COLOUR = re.compile(r"#[0-9a-fA-F]{6}")


def _colour(colour, where: str) -> str | None:
    """A terrain's colour as #rrggbb (None: the palette's); refused unless both the terminal
    and the figures can show it."""
    if colour is None:
        return None
    if isinstance(colour, str) and HEX_COLOUR.fullmatch(colour):
        return colour.lower()
    if isinstance(colour, str) and colour.lower() in COLOUR_NAMES:
        return COLOUR_NAMES[colour.lower()]
    shown = printable(repr(colour))[:40]
    raise OrlError(
        f"{where}: 'colour' {shown} is no colour orl shows: give #rrggbb (e.g. #7fd6e8) or "
        f"one of {', '.join(COLOUR_NAMES)}"
    )


def _terrain(name: str, d: dict, source: str) -> Terrain:
    where = f"{source}: terrain {name!r}"
    char = d.get("char")
    if (
        not isinstance(char, str)
        or len(char) != 1
        or char.isspace()
        or char == ";"
        or not is_utf8(char)
        or not char.isprintable()
    ):
        raise OrlError(f"{where}: 'char' must be one printable character (not ';' or a space)")
    flags = {}
    for key in ("terminal", "blocking", "start"):
        v = d.get(key, False)
        if not isinstance(v, bool):
            raise OrlError(f"{where}: '{key}' must be true or false, not {v!r}")
        flags[key] = v
    reward = d.get("reward", 0.0)
    if isinstance(reward, bool) or not isinstance(reward, int | float) or not math.isfinite(reward):
        raise OrlError(f"{where}: 'reward' must be a finite number, not {reward!r}")
    teleport = d.get("teleport")
    if teleport is not None and (
        not isinstance(teleport, str) or len(teleport) != 1 or not is_utf8(teleport)
    ):
        raise OrlError(f"{where}: 'teleport' must be the character of the destination cell")
    colour = _colour(d.get("colour"), where)
    standable = not (flags["terminal"] or flags["blocking"] or teleport)
    if sum((flags["terminal"], flags["blocking"], teleport is not None)) > 1:
        raise OrlError(f"{where}: a terrain is at most one of terminal, blocking, teleport")
    if flags["start"] and not standable:
        raise OrlError(f"{where}: the start terrain must be one an agent can stand on")
    moves = parse_moves(d, where) if standable else None
    if not standable and ("moves" in d or "actions" in d):
        raise OrlError(f"{where}: a terminal, blocking or teleport terrain has no moves")
    obs = _observation(d.get("observation"), f"{where}.observation")
    return Terrain(
        name=name,
        char=char,
        reward=float(reward),
        teleport=teleport,
        moves=moves,
        colour=colour,
        **flags,
        **obs,
    )


def _check_terrain_set(terrains: list[Terrain], source: str) -> None:
    chars = [t.char for t in terrains]
    dup = sorted({c for c in chars if chars.count(c) > 1})
    if dup:
        raise OrlError(f"{source}: character {dup[0]!r} names two terrains")
    if sum(t.start for t in terrains) != 1:
        raise OrlError(f"{source}: exactly one terrain must have start = true")
    lengths = {len(t.obs_mean) for t in terrains if t.standable}
    if len(lengths) > 1:
        raise OrlError(f"{source}: every terrain's observation mean must have the same length")
    levels = {len(t.obs_levels) for t in terrains if t.standable}
    if len(levels) > 1:
        raise OrlError(f"{source}: every terrain's observation levels must have the same length")
    for t in terrains:
        if t.teleport is not None and t.teleport not in chars:
            raise OrlError(f"{source}: terrain {t.name!r} teleports to {t.teleport!r}, no terrain")


# --- tables ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TerrainTables:
    """Per-terrain arrays, indexed by terrain number (the order of declaration)."""

    moves: np.ndarray  # (T, 4, 9), zeros for terrains nobody stands on
    reward: np.ndarray  # (T,)
    terminal: np.ndarray  # (T,) bool
    blocking: np.ndarray  # (T,) bool
    teleport: np.ndarray  # (T,) bool
    standable: np.ndarray  # (T,) bool
    obs_class: np.ndarray  # (T,) observation class of each terrain (-1 where none)
    obs_mean: np.ndarray  # (C, k) per observation class
    obs_std: np.ndarray  # (C, k)
    obs_levels: np.ndarray  # (C, L)


def terrain_tables(terrains: tuple[Terrain, ...]) -> TerrainTables:
    zero = ((0.0,) * N_OUTCOMES,) * N_ACTIONS
    keys: list[tuple] = []
    obs_class = []
    for t in terrains:
        if not t.standable:
            obs_class.append(-1)
            continue
        if t.observation_key not in keys:
            keys.append(t.observation_key)
        obs_class.append(keys.index(t.observation_key))
    if not keys:  # no standable terrain: nothing to observe (the world check refuses it)
        keys = [(DEFAULT_MEAN, (DEFAULT_STD, DEFAULT_STD), DEFAULT_LEVELS)]
    return TerrainTables(
        moves=np.array([t.moves if t.moves is not None else zero for t in terrains]),
        reward=np.array([t.reward for t in terrains], dtype=float),
        terminal=np.array([t.terminal for t in terrains]),
        blocking=np.array([t.blocking for t in terrains]),
        teleport=np.array([t.teleport is not None for t in terrains]),
        standable=np.array([t.standable for t in terrains]),
        obs_class=np.array(obs_class, dtype=np.int64),
        obs_mean=np.array([k[0] for k in keys], dtype=float),
        obs_std=np.array([k[1] for k in keys], dtype=float),
        obs_levels=np.array([k[2] for k in keys], dtype=float),
    )
