"""Observed regions (paper section 3.2): disjoint sets of state-action pairs sharing one
observation vector. Pairs in no region are estimated by the single-task estimator alone.

Estimators work on *tasks*: every observed region is a task (ids ``0..n_regions-1``), and every
learnable pair that is in no region is a task of its own (ids from ``n_regions`` on).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import OrlError
from .worlds import N_ACTIONS, World


@dataclass(frozen=True, eq=False)
class RegionMap:
    """``region[l, a]``: region id of learnable pair (l, a), or -1 for none."""

    region: np.ndarray
    n_regions: int

    def __post_init__(self):
        r = np.asarray(self.region, dtype=np.int64)
        if r.ndim != 2 or r.shape[1] != N_ACTIONS:
            raise OrlError(f"region map must have shape (n_learnable, {N_ACTIONS}), got {r.shape}")
        if r.size and (r.min() < -1 or r.max() >= self.n_regions):
            raise OrlError(f"region ids must lie in 0..{self.n_regions - 1} (or be empty)")
        object.__setattr__(self, "region", r)

    @classmethod
    def per_state(cls, world: World) -> RegionMap:
        """The default: one region per learnable state holding its 4 actions."""
        ids = np.arange(world.n_learnable)
        return cls(np.repeat(ids[:, None], N_ACTIONS, axis=1), world.n_learnable)

    @cached_property
    def tasks(self) -> np.ndarray:
        """(n_learnable, 4) task id of every learnable pair."""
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
        if not world.is_terrain_world:
            slip = world.slippery[world.learnable_states]
        else:
            slip = world.tables.obs_class[world.terrain_of[world.learnable_states]]
        cls = np.repeat(slip[:, None].astype(np.int64), N_ACTIONS, axis=1)
        mask = self.region >= 0
        n_cls = max(int(cls.max(initial=0)) + 1, 2)
        hits = np.zeros((self.n_regions, n_cls))
        np.add.at(hits, (self.region[mask], cls[mask]), 1.0)
        return np.argmax(hits, axis=1).astype(np.int64)
