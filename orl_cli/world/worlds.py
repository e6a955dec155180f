"""Grid worlds: the slippery world of the paper's section 5.1 and terrain worlds.

The paper's layout is one character per cell: ``#`` edge (terminal, reward -1 on entry), ``.``
normal, ``~`` slippery, ``S`` start, ``G`` goal (terminal, reward +1 on entry). A terrain world
(a world TOML file, ``terrains.py``) declares its own cell types. State ids are row-major
cell indices ``r * width + c`` of the full grid. The transition model is kept in the common
"mapping" parameterization of the paper's section 3.1: the next state is a displacement
``o`` in {-1, 0, 1}^2 (9 outcomes, index ``(dr + 1) * 3 + (dc + 1)``; 4 is "stay").
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.limits import check_gamma, check_magnitude, check_world

from .layouts import validate_layout, validate_terrain_layout
from .outcomes import first_of_same, merge_onto
from .terrains import (
    ACTIONS,
    N_ACTIONS,
    N_OUTCOMES,
    Terrain,
    paper_terrains,
    terrain_tables,
)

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
        Discount factor, 0 <= gamma <= ``utils.limits.gamma_bound`` (0.999999 for rewards
        of magnitude 1 or more).
    fail_slippery, fail_normal : float
        The paper's world (``terrains`` None): probability that a move fails (the robot
        stays) on slippery / normal cells.
    terrains : tuple of Terrain, optional
        A terrain world: the cell types of the layout (``terrains.py``); the failure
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
        for t in self.terrain_set:  # what float64 cannot compute with is refused here
            check_magnitude(t.reward, f"terrain {t.name!r}: reward", "scale the rewards down")
            for x in (*t.obs_mean, *t.obs_std):
                check_magnitude(x, f"terrain {t.name!r}: observation", "scale it down")
        check_gamma(self.gamma, max((abs(t.reward) for t in self.terrain_set), default=0.0))
        if self.terrains is not None and self.layout:
            self._check_goal_reachable()

    def _check_goal_reachable(self) -> None:
        """A terrain world, as a layout: an end cell of the best reward (its goal) can be
        entered from S under its dynamics; else every plan's value is 0."""
        if not self.terminal.any():
            raise OrlError(
                "no cell of the map is terminal, so episodes never end: give the "
                "goal's terrain 'terminal = true'"
            )
        possible = self._raw_probs.sum(axis=1) > 0  # (n_learnable, outcomes), any action
        nxt, ends = self.outcome_next_state, self.outcome_terminal
        best = self.rewards[self.terminal].max()
        seen = np.zeros(self.n_states, dtype=bool)
        seen[self.start] = True
        frontier = np.array([self.learnable_index[self.start]])
        while frontier.size:
            go = possible[frontier]
            entered = nxt[frontier][go & ends[frontier]]
            if (self.rewards[entered] == best).any():
                return
            step = nxt[frontier][go & ~ends[frontier]]
            step = np.unique(step[~seen[step]])
            seen[step] = True
            frontier = self.learnable_index[step]
        raise OrlError(
            f"no end cell of the best reward ({best:g}, the goal) can be reached from "
            "the start: open a way to it"
        )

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
    def observation_class(self) -> np.ndarray:
        """(n_learnable,) observation class of each learnable state: slippery (1) or not (0)
        in the paper's world, the class of its terrain's observation distribution else."""
        if not self.is_terrain_world:
            return self.slippery[self.learnable_states].astype(np.int64)
        return self.tables.obs_class[self.terrain_of[self.learnable_states]].astype(np.int64)

    # --- the MDP's sizes: a grid world is the instance A = 4 actions, K = 9 displacements ---
    n_actions = N_ACTIONS
    n_outcomes = N_OUTCOMES
    action_names = ACTIONS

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
    def canonical_outcomes(self) -> np.ndarray:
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
        first = first_of_same(dest)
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
        return self.merge_outcomes(self._raw_probs).copy()

    @cached_property
    def outcomes_distinct(self) -> bool:
        """True where every displacement of every pair leads to a cell of its own (the
        paper's world): then outcomes and next states are one and the same."""
        return bool((self.canonical_outcomes == np.arange(N_OUTCOMES)).all())

    def merge_outcomes(self, probs: np.ndarray) -> np.ndarray:
        """``probs`` (n_learnable, A, 9) with the mass of every displacement moved onto the
        observable outcome that stands for its next state (``canonical_outcomes``): a distribution
        over next states. A model's KL, its file and its plan are all of this form, so that
        outcomes no data can tell apart (a bounce and "stay") count once. ``probs`` itself
        where outcomes are distinct."""
        if self.outcomes_distinct:
            return probs
        return merge_onto(np.asarray(probs, dtype=float), self.canonical_outcomes)

    @cached_property
    def outcome_rewards(self) -> np.ndarray:
        """(n_learnable, 4, 9) expected reward of each outcome of each pair (for merged
        outcomes the probability-weighted mean of the displacements they stand for)."""
        reward = np.broadcast_to(self._raw_outcomes[1][:, None, :], self._raw_probs.shape)
        canon = self.canonical_outcomes
        if self.outcomes_distinct:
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
        canon = self.canonical_outcomes[np.maximum(li, 0)]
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
