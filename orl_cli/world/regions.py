"""Observed regions (paper section 3.2): disjoint sets of state-action pairs sharing one
observation vector. Pairs in no region are estimated by the single-task estimator alone.

Estimators work on *tasks*: every observed region is a task (ids ``0..n_regions-1``), and every
learnable pair that is in no region is a task of its own (ids from ``n_regions`` on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from orl_cli.errors import OrlError

from .worlds import World


@dataclass(frozen=True, eq=False)
class RegionMap:
    """``region[l, a]``: region id of learnable pair (l, a), or -1 for none."""

    region: np.ndarray
    n_regions: int

    def __post_init__(self):
        r = np.asarray(self.region, dtype=np.int64)
        if r.ndim != 2 or r.shape[1] < 1:
            raise OrlError(f"region map must have shape (n_learnable, n_actions), got {r.shape}")
        if r.size and (r.min() < -1 or r.max() >= self.n_regions):
            raise OrlError(f"region ids must lie in 0..{self.n_regions - 1} (or be empty)")
        object.__setattr__(self, "region", r)

    @classmethod
    def per_state(cls, world: World) -> RegionMap:
        """The default: one region per learnable state holding all its actions."""
        ids = np.arange(world.n_learnable)
        return cls(np.repeat(ids[:, None], world.n_actions, axis=1), world.n_learnable)

    @cached_property
    def tasks(self) -> np.ndarray:
        """(n_learnable, A) task id of every learnable pair."""
        t = self.region.copy()
        free = t.ravel() < 0
        t.ravel()[free] = self.n_regions + np.arange(free.sum())
        return t

    @property
    def n_tasks(self) -> int:
        return self.n_regions + int((self.region < 0).sum())

    def region_class(self, world: World) -> np.ndarray:
        """(n_regions,) observation class of each region: that of most of its pairs' cells.

        The paper's world: 1 where most pairs lie on slippery cells, else 0 (a tie is 0).
        Terrain worlds: the class of the terrains' observation distributions (ties go to the
        class declared first).
        """
        slip = world.observation_class
        cls = np.repeat(slip[:, None].astype(np.int64), self.region.shape[1], axis=1)
        mask = self.region >= 0
        n_cls = max(int(cls.max(initial=0)) + 1, 2)
        hits = np.zeros((self.n_regions, n_cls))
        np.add.at(hits, (self.region[mask], cls[mask]), 1.0)
        return np.argmax(hits, axis=1).astype(np.int64)


REGION_KINDS = ("state", "pair", "block")
REGIONS_HELP = (
    "state (one region per state, its 4 actions: the default), pair (one per state-action "
    "pair), block:K (the states of each KxK block of cells), each optionally with none:F, a "
    "fraction F of the pairs in no region (drawn with the seed), e.g. block:3,none:0.2"
)


@dataclass(frozen=True)
class RegionLayout:
    """How ``orl data`` and specs group the learnable pairs into observed regions (paper
    section 3.2): per state (the default), per state-action pair, or per KxK block of cells,
    and a fraction ``none`` of the pairs in no region (estimated by single task alone)."""

    kind: str = "state"
    block: int = 0
    none: float = 0.0

    @classmethod
    def parse(cls, text: str) -> RegionLayout:
        """``state``, ``pair`` or ``block:K``, optionally followed by ``,none:F``."""
        parts = [p.strip() for p in str(text).strip().lower().split(",")]
        kind, block, none = "state", 0, None
        for i, part in enumerate(parts):
            key, _, value = part.partition(":")
            if key == "none" and none is None and value:
                none = _fraction(value, text)
            elif i == 0 and key in ("state", "pair") and not value:
                kind = key
            elif i == 0 and key == "block" and value.isascii() and value.isdigit():
                kind, block = "block", int(value)
            else:
                raise OrlError(f"regions {text!r}: give {REGIONS_HELP}")
        if kind == "block" and block < 1:
            raise OrlError(f"regions {text!r}: a block is at least 1x1 cell (block:1 or more)")
        if kind == "block" and block == 1:  # the same map: one label for it
            kind, block = "state", 0
        return cls(kind, block, none or 0.0)

    @property
    def label(self) -> str:
        """The canonical text: what ``parse`` reads back, and what a spec stores."""
        head = f"block:{self.block}" if self.kind == "block" else self.kind
        return head if not self.none else f"{head},none:{self.none:g}"

    @property
    def is_default(self) -> bool:
        return self.kind == "state" and not self.none

    def region_map(self, world: World, seed) -> RegionMap:
        """The region map of ``world``; ``seed`` (anything numpy takes) draws the pairs in
        no region, the same ones whatever the observations' dimension."""
        ids = self._ids(world)
        if self.none:
            flat = ids.ravel()
            k = round(self.none * flat.size)
            flat[np.random.default_rng(seed).choice(flat.size, size=k, replace=False)] = -1
        used = np.unique(ids[ids >= 0])  # regions left without a pair are dropped
        out = np.full(ids.shape, -1, dtype=np.int64)
        out[ids >= 0] = np.searchsorted(used, ids[ids >= 0])
        return RegionMap(out, len(used))

    def _ids(self, world: World) -> np.ndarray:
        """(n_learnable, A) region ids before any pair is left out."""
        L, A = world.n_learnable, world.n_actions
        if self.kind == "pair":
            return np.arange(L * A).reshape(L, A)
        if self.kind == "state":
            return np.repeat(np.arange(L)[:, None], A, axis=1)
        if not hasattr(world, "width"):
            raise OrlError(f"regions {self.label}: blocks of cells need a grid world")
        rows, cols = np.divmod(world.learnable_states, world.width)
        per_row = math.ceil(world.width / self.block)
        block = (rows // self.block) * per_row + cols // self.block
        return np.repeat(block[:, None], A, axis=1)


def _fraction(value: str, text: str) -> float:
    try:
        f = float(value)
    except ValueError:
        f = math.nan
    if not value.replace(".", "", 1).isdigit() or not 0 <= f < 1:
        raise OrlError(f"regions {text!r}: none:{value} must be a fraction of pairs in [0, 1)")
    return f
