"""Exploration strategies of the online agent (``agent.py``): how it acts on a fit.

- ``greedy``: the policy planned on the current estimate.
- ``epsilon-greedy``: that policy, or with probability epsilon(t) a uniformly random action
  (a linear schedule from ``start`` to ``end`` over ``decay_steps`` steps).
- ``optimistic`` (R-MAX, Brafman and Tennenholtz 2002): a pair backed by fewer than m
  *effective* samples is unknown and promises the largest value the world can pay; the agent
  plans on that optimistic model. With ORL the effective count includes what is shared
  through similarity or the component mixture (``shared_counts()`` of the estimators), so a
  region never visited can be known already: that is where sharing saves interactions.
- ``posterior-sampling`` (after PSRL, Osband et al. 2013, *approximate*): a model drawn from
  Dir(c + lambda) per task and action, c the estimator's shared counts, and the policy
  planned on it; a new draw at the start of every episode and after every refit. This is
  exact PSRL only for Single task. With sharing it is not a draw from the model's
  posterior: the regions of one component draw independent models (the posterior has one
  Dirichlet per component, and the memberships are uncertain too), and Sim's kernel-weighted
  counts count each transition in many regions (an over-confident posterior). Read it as
  Thompson-style exploration with a Dirichlet per region around the shared counts.

Every strategy plans with policy iteration, warm-started from its own previous plan, with the
agent's tie rule (``ties``: near-ties to the lowest action index, or, ``random``, to a tied
action drawn from the agent's own tie stream, one draw per plan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from orl_cli.errors import OrlError
from orl_cli.planning.solve import SparseModel, policy_iteration, sparse_model
from orl_cli.world.worlds import World

STRATEGIES = ("greedy", "epsilon-greedy", "optimistic", "posterior-sampling")
KNOWN_COUNT = 5.0  # R-MAX's m


@dataclass(frozen=True)
class EpsilonSchedule:
    """epsilon(t) falls linearly from ``start`` to ``end`` over ``decay_steps``, then stays."""

    start: float = 0.3
    end: float = 0.02
    decay_steps: int = 2000

    def __post_init__(self):
        for name in ("start", "end"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or isinstance(v, bool) or not 0.0 <= v <= 1.0:
                raise OrlError(f"epsilon {name} = {v!r} is not a probability: give one in [0, 1]")
        if not isinstance(self.decay_steps, int | np.integer) or self.decay_steps < 0:
            raise OrlError(f"epsilon decay_steps = {self.decay_steps!r}: give an integer >= 0")

    def __call__(self, t: int) -> float:
        if t >= self.decay_steps:
            return float(self.end)
        return float(self.start + (self.end - self.start) * t / self.decay_steps)


class Planner:
    """Policy iteration on models of one world, each kind warm-started from its last plan;
    near-ties broken by ``ties`` (``planning.tie_priority``; ``rng``, a Generator, for
    ``random``)."""

    def __init__(self, world: World, ties: str = "first", rng: np.random.Generator | None = None):
        self.world, self.ties, self.rng = world, ties, rng
        self._last: dict[str, np.ndarray] = {}

    def model(self, probs: np.ndarray) -> SparseModel:
        return sparse_model(self.world, probs)

    def plan(self, model: SparseModel, kind: str) -> np.ndarray:
        start = self._last.get(kind)
        _, policy = policy_iteration(model, start=start, ties=self.ties, rng=self.rng)
        self._last[kind] = policy
        return policy


def value_bound(world: World) -> float:
    """An upper bound on any policy's value: the largest outcome reward if every positive
    reward ends the episode (it is then collected at most once), else R_max / (1 - gamma)."""
    r = np.asarray(world.outcome_rewards, dtype=float)
    r_max = max(float(r.max()), 0.0)
    ends = np.broadcast_to(np.asarray(world.outcome_terminal)[:, None, :], r.shape)
    if (ends | (r <= 0)).all():
        return r_max
    return r_max / (1.0 - world.gamma)


def optimistic_model(world: World, probs: np.ndarray, known: np.ndarray, vmax: float):
    """The R-MAX model: known pairs as estimated; an unknown pair pays ``vmax`` and ends."""
    base = sparse_model(world, probs)
    keep = known.reshape(-1).astype(float)
    P = (sp.diags(keep) @ base.P).tocsr()
    r = np.where(keep > 0, base.r, vmax)
    return SparseModel(P, r, base.gamma, base.start, n_actions=base.n_actions)


def posterior_sample(shared: np.ndarray, lam: float, rng: np.random.Generator) -> np.ndarray:
    """One draw of Dir(shared + lam) along the last axis (normalised Gamma variates): the
    posterior of a single task's counts, an approximation of the model's posterior for
    shared counts (module docstring)."""
    g = rng.standard_gamma(np.asarray(shared, dtype=float) + lam)
    tot = g.sum(axis=-1, keepdims=True)
    # a row of Gammas that all underflowed (shape lam ~ 0.25, no data): the prior mean
    return np.where(tot > 0, g / np.where(tot > 0, tot, 1.0), 1.0 / g.shape[-1])


class Strategy:
    """Base: act with ``self.policy``; ``prepare`` is called after a refit (``estimate``)
    and/or at the start of an episode, before the next action."""

    def __init__(self, world: World, planner: Planner, rng: np.random.Generator):
        self.world, self.planner, self.rng = world, planner, rng
        self.policy: list[int] = []

    def prepare(self, estimate, episode_start: bool) -> None:
        if estimate is not None:
            self.policy = estimate.greedy.tolist()

    def act(self, state: int, t: int) -> int:
        return self.policy[state]


class Greedy(Strategy):
    name = "greedy"


class EpsilonGreedy(Strategy):
    name = "epsilon-greedy"

    def __init__(self, world, planner, rng, schedule: EpsilonSchedule):
        super().__init__(world, planner, rng)
        self.schedule = schedule

    def act(self, state, t):
        if self.rng.random() < self.schedule(t):
            return int(self.rng.integers(self.world.n_actions))
        return self.policy[state]


class Optimistic(Strategy):
    name = "optimistic"

    def __init__(self, world, planner, rng, known_count: float):
        super().__init__(world, planner, rng)
        self.m, self.vmax = float(known_count), value_bound(world)

    def prepare(self, estimate, episode_start):
        if estimate is None:
            return
        if estimate.effective is None:  # an exact model: everything is known
            self.policy = estimate.greedy.tolist()
            return
        known = estimate.effective >= self.m
        model = optimistic_model(self.world, estimate.probs, known, self.vmax)
        self.policy = self.planner.plan(model, "optimistic").tolist()


class PosteriorSampling(Strategy):
    """Approximate posterior sampling: one Dirichlet per region around its shared counts
    (not the model's posterior when regions share, see the module docstring)."""

    name = "posterior-sampling"

    def __init__(self, world, planner, rng, tasks: np.ndarray, smoothing: float):
        super().__init__(world, planner, rng)
        self.tasks, self.lam = tasks, smoothing
        self.estimate = None

    def prepare(self, estimate, episode_start):
        if estimate is not None:
            self.estimate = estimate
        est = self.estimate
        if est.shared_tasks is None:  # an exact model: nothing to sample
            self.policy = est.greedy.tolist()
            return
        draw = posterior_sample(est.shared_tasks, self.lam, self.rng)
        probs = draw[self.tasks, np.arange(self.world.n_actions)]  # (n_learnable, A, K)
        self.policy = self.planner.plan(self.planner.model(probs), "sample").tolist()


def make_strategy(config, world, planner, rng, tasks, smoothing) -> Strategy:
    """The strategy ``config.strategy`` names, with its parameters from ``config``."""
    name = config.strategy
    if name == "greedy":
        return Greedy(world, planner, rng)
    if name == "epsilon-greedy":
        return EpsilonGreedy(world, planner, rng, config.epsilon)
    if name == "optimistic":
        return Optimistic(world, planner, rng, config.known_count)
    if name == "posterior-sampling":
        return PosteriorSampling(world, planner, rng, tasks, smoothing)
    raise OrlError(f"unknown strategy {name!r}: use one of {', '.join(STRATEGIES)}")


__all__ = [
    "STRATEGIES",
    "EpsilonSchedule",
    "Planner",
    "make_strategy",
    "optimistic_model",
    "posterior_sample",
    "value_bound",
]
