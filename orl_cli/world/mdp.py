"""Any discrete MDP as an orl world: S states, A actions, K outcome classes shared across
states, the map (s, k) -> s' of where each outcome leads, and per outcome its reward and end.

Outcome classes are what the paper's sharing needs (section 3.1's "mapping"): *what happens*,
relative to where you are, so that regions with similar observations can share one model of
it. A grid world is the instance A = 4, K = 9 (``worlds.World``); Taxi's classes come from its
decoded state (``gym/importer.py``); where a source has no such structure, the next state
itself is the outcome (K = S). ``TabularWorld`` offers the outcome interface every room reads
(``n_actions``, ``n_outcomes``, ``outcome_next_state``, ``true_outcome_probs``,
``outcome_rewards``, ``outcome_terminal``, ``learnable_*``, ``start``, ``gamma``), so
planning, data, estimators, model files, exports and online agents take it as they take a
grid world.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from orl_cli.errors import OrlError

from .outcomes import merge_onto

MDP_SCHEMA_VERSION = 3  # world.json of a tabular MDP ("kind": "mdp")


@dataclass(frozen=True, eq=False)
class TabularWorld:
    """A discrete MDP given by tables over its learnable (non-terminal) states.

    Parameters
    ----------
    n_states : int
        S; state ids are 0..S-1.
    learnable : ndarray of int, shape (L,)
        The states an agent acts in, ascending; the others end the episode when entered.
    next_state : ndarray of int, shape (L, K)
        Where outcome k leads from learnable state l.
    probs : ndarray, shape (L, A, K)
        The true outcome distribution of every pair (rows sum to 1).
    rewards : ndarray, shape (L, A, K)
        The expected reward of each outcome of each pair.
    ends : ndarray of bool, shape (L, K)
        True where an outcome ends the episode.
    start : int
        The start state (a learnable state).
    gamma : float
        Discount factor.
    action_names, outcome_names : tuple of str
        Names of the A actions and K outcome classes.
    obs_class : ndarray of int, shape (L,), optional
        The observation class of each learnable state (default: all 0, uninformative).
    """

    n_states: int
    learnable: np.ndarray
    next_state: np.ndarray
    probs: np.ndarray
    rewards: np.ndarray
    ends: np.ndarray
    start: int
    gamma: float = 0.99
    action_names: tuple[str, ...] = ()
    outcome_names: tuple[str, ...] = ()
    obs_class: np.ndarray | None = None
    name: str = ""
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        set_ = object.__setattr__
        L = len(np.asarray(self.learnable))
        set_(self, "learnable", np.asarray(self.learnable, dtype=np.int64))
        set_(self, "next_state", np.asarray(self.next_state, dtype=np.int64))
        set_(self, "probs", np.asarray(self.probs, dtype=float))
        set_(self, "rewards", np.asarray(self.rewards, dtype=float))
        set_(self, "ends", np.asarray(self.ends, dtype=bool))
        obs = np.zeros(L, np.int64) if self.obs_class is None else self.obs_class
        set_(self, "obs_class", np.asarray(obs, dtype=np.int64))
        A = self.probs.shape[1] if self.probs.ndim == 3 else 0
        K = self.next_state.shape[1] if self.next_state.ndim == 2 else 0
        if not self.action_names:
            set_(self, "action_names", tuple(str(a) for a in range(A)))
        if not self.outcome_names:
            set_(self, "outcome_names", tuple(str(k) for k in range(K)))
        self._check(L, A, K)

    def _check(self, L: int, A: int, K: int) -> None:
        S = int(self.n_states)
        if L == 0 or A == 0 or K == 0:
            raise OrlError("an MDP needs at least one learnable state, action and outcome")
        shapes = {
            "next_state": (self.next_state.shape, (L, K)),
            "probs": (self.probs.shape, (L, A, K)),
            "rewards": (self.rewards.shape, (L, A, K)),
            "ends": (self.ends.shape, (L, K)),
            "obs_class": (self.obs_class.shape, (L,)),
        }
        for key, (got, want) in shapes.items():
            if got != want:
                raise OrlError(f"MDP table {key!r} has shape {got}, expected {want}")
        if len(self.action_names) != A or len(self.outcome_names) != K:
            raise OrlError(f"an MDP with {A} actions and {K} outcomes needs as many names")
        if (np.diff(self.learnable) <= 0).any() or self.learnable.min() < 0:
            raise OrlError("learnable states must be distinct ids, ascending")
        if self.learnable.max() >= S or (self.next_state < 0).any() or (self.next_state >= S).any():
            raise OrlError(f"state ids must lie in 0..{S - 1}")
        if not (np.isfinite(self.probs).all() and np.isfinite(self.rewards).all()):
            raise OrlError("MDP probabilities and rewards must be finite numbers")
        if (self.probs < 0).any() or not np.allclose(self.probs.sum(axis=2), 1.0, atol=1e-9):
            raise OrlError("every (state, action) row of probabilities must sum to 1")
        if int(self.start) not in set(self.learnable.tolist()):
            raise OrlError(f"the start state {self.start} must be a learnable state")
        if not 0.0 <= float(self.gamma) < 1.0:
            raise OrlError(f"gamma {self.gamma} must be in [0, 1)")

    # --- the outcome interface ----------------------------------------------------------------
    n_learnable = property(lambda self: len(self.learnable))
    n_actions = property(lambda self: self.probs.shape[1])
    n_outcomes = property(lambda self: self.probs.shape[2])
    learnable_states = property(lambda self: self.learnable)
    outcome_next_state = property(lambda self: self.next_state)
    outcome_terminal = property(lambda self: self.ends)
    observation_class = property(lambda self: self.obs_class)
    is_terrain_world = False

    @cached_property
    def learnable_index(self) -> np.ndarray:
        """(S,) index of each state among the learnable ones, -1 for the others."""
        idx = np.full(self.n_states, -1, dtype=np.int64)
        idx[self.learnable] = np.arange(self.n_learnable)
        return idx

    @cached_property
    def terminal(self) -> np.ndarray:
        """(S,) True for the states that are not learnable."""
        return self.learnable_index < 0

    @cached_property
    def canonical_outcomes(self) -> np.ndarray:
        """(L, K): the outcome class that stands for each class's next state (what data can
        tell apart is the next state): the first that can happen there, else the first."""
        possible = (self.probs > 0).any(axis=1)  # (L, K)
        # a class that cannot happen sorts after every class that can: rank, then pick
        rank = np.where(possible, 0, 1) * self.n_outcomes + np.arange(self.n_outcomes)
        same = self.next_state[:, :, None] == self.next_state[:, None, :]
        best = np.where(same, rank[:, None, :], np.iinfo(np.int64).max).argmin(axis=2)
        return best

    @cached_property
    def outcome_rewards(self) -> np.ndarray:
        """(L, A, K) reward of each observable outcome: for merged classes the probability-
        weighted mean of the rewards of the classes they stand for."""
        if self.outcomes_distinct:
            return self.rewards
        num = merge_onto(self.probs * self.rewards, self.canonical_outcomes)
        den = merge_onto(self.probs, self.canonical_outcomes)
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), self.rewards)

    @cached_property
    def outcomes_distinct(self) -> bool:
        return bool((self.canonical_outcomes == np.arange(self.n_outcomes)).all())

    def merge_outcomes(self, probs: np.ndarray) -> np.ndarray:
        """``probs`` as a distribution over next states (``worlds.World.merge_outcomes``)."""
        if self.outcomes_distinct:
            return probs
        return merge_onto(np.asarray(probs, dtype=float), self.canonical_outcomes)

    @cached_property
    def true_outcome_probs(self) -> np.ndarray:
        return self.merge_outcomes(self.probs).copy()

    def outcome_of(self, state: np.ndarray, next_state: np.ndarray) -> np.ndarray:
        """Observable outcome class of each transition; -1 where ``next_state`` cannot follow
        ``state`` in one step (or ``state`` is not learnable)."""
        state, next_state = np.broadcast_arrays(np.asarray(state), np.asarray(next_state))
        ok = (state >= 0) & (state < self.n_states)
        li = self.learnable_index[np.where(ok, state, 0)]
        ok &= li >= 0
        dest = self.next_state[np.maximum(li, 0)]
        hit = dest == next_state[..., None]
        pick = np.argmax(hit, axis=-1)
        canon = np.take_along_axis(self.canonical_outcomes[np.maximum(li, 0)], pick[..., None], -1)
        return np.where(ok & hit.any(axis=-1), canon[..., 0], -1)

    # --- identity and files -----------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "schema_version": MDP_SCHEMA_VERSION,
            "kind": "mdp",
            "name": self.name,
            "source": self.source,
            "gamma": float(self.gamma),
            "n_states": int(self.n_states),
            "start": int(self.start),
            "actions": list(self.action_names),
            "outcomes": list(self.outcome_names),
            "learnable": self.learnable.tolist(),
            "next_state": self.next_state.tolist(),
            "probs": self.probs.tolist(),
            "rewards": self.rewards.tolist(),
            "ends": self.ends.astype(int).tolist(),
            "obs_class": self.obs_class.tolist(),
            "meta": self.meta,
        }

    @cached_property
    def fingerprint(self) -> str:
        d = self.to_dict()
        d.pop("name"), d.pop("meta")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def mdp_from_dict(d: dict, source: str = "world.json") -> TabularWorld:
    """A ``TabularWorld`` from its ``to_dict`` form, or a one-line OrlError naming the key."""
    keys = ("n_states", "start", "learnable", "next_state", "probs", "rewards", "ends")
    missing = [k for k in keys if k not in d]
    if missing:
        raise OrlError(f"{source}: an MDP world needs the key(s) {', '.join(missing)}")
    try:
        return TabularWorld(
            n_states=int(d["n_states"]),
            learnable=np.asarray(d["learnable"], dtype=np.int64),
            next_state=np.asarray(d["next_state"], dtype=np.int64),
            probs=np.asarray(d["probs"], dtype=float),
            rewards=np.asarray(d["rewards"], dtype=float),
            ends=np.asarray(d["ends"], dtype=bool),
            start=int(d["start"]),
            gamma=float(d.get("gamma", 0.99)),
            action_names=tuple(str(a) for a in d.get("actions", ())),
            outcome_names=tuple(str(k) for k in d.get("outcomes", ())),
            obs_class=d.get("obs_class"),
            name=str(d.get("name", "")),
            source=str(d.get("source", "")),
            meta=dict(d.get("meta") or {}),
        )
    except (TypeError, ValueError) as exc:
        raise OrlError(
            f"{source}: an MDP table is not numbers of the right shape ({exc})"
        ) from None
    except OrlError as exc:
        raise OrlError(f"{source}: {exc}") from None
