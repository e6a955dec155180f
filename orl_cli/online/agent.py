"""Observational RL in the loop: an agent that collects its own data, refits and replans.

An episode starts at S and ends at a terminal outcome (or a step cap). Every ``refit_every``
steps the agent refits its transition model on all its transitions so far with one of the
paper's estimators (Comp(M) and Comp(CV) warm-started from the previous fit), plans on it
(policy iteration), and acts with an exploration strategy (``exploration.py``).

What is recorded, at every ``checkpoint_every`` steps (and at step 0 and the last step):

- ``value``: the exact value from S, on the true model, of the greedy policy of the current
  estimate (policy evaluation, no Monte Carlo), the figure of merit of DESIGN.md;
- ``kl``: the estimate's mean KL from the true model (as in the paper's tables);
- ``discounted_return``: the sum over episodes of each episode's discounted return, as
  collected by the acting (exploring) policy;
- ``return_shortfall``: what the acting agent pays, sum over its finished episodes of
  (V* - the episode's discounted return from S), in value x episodes (the episodic regret of
  the RL literature, realised returns);
- ``regret``, the greedy policy's *value gap*: sum over the steps so far of (V* - value of
  the greedy policy in force at that step), exact, in value x steps: the area between the
  optimum and the learning curve. It is not what the agent pays: it stops growing once the
  greedy policy is optimal, while the exploring agent may still fall short;
- ``steps``, ``episodes``, ``refits`` and the chosen hyper-parameters of the last refit.

Sample efficiency (``steps_to_within``): the first checkpoint from which the value stays within
1 % (5 %) of the optimum until the end of the run; None if the last checkpoint is not within.
Before the first refit the model is the smoothing prior (every outcome 1/9), the same for every
method; method ``true`` plugs in the true model (a reference: its value is optimal from step 0).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from orl_cli.datasets.dataset import draw_observations
from orl_cli.errors import OrlError, Terminated
from orl_cli.estimators import parse_method
from orl_cli.estimators.base import SMOOTHING, smooth
from orl_cli.labels import TRUE_MODEL
from orl_cli.planning.metrics import kl_divergence
from orl_cli.planning.solve import check_ties, evaluate_policy, policy_iteration, sparse_model
from orl_cli.utils.caught import recorded_warnings
from orl_cli.utils.limits import check_memory, dataset_bytes
from orl_cli.utils.threads import one_thread
from orl_cli.world.environment import MAX_EPISODE_STEPS, Environment
from orl_cli.world.regions import RegionMap
from orl_cli.world.worlds import World

from .exploration import KNOWN_COUNT, STRATEGIES, EpsilonSchedule, Planner, make_strategy

WITHIN = (0.01, 0.05)  # steps-to-within fractions of |V*| reported
VALUE_TOL = 1e-9  # exact values of one policy agree to rounding
COLD_EVERY = 5


@dataclass(frozen=True)
class AgentConfig:
    """One agent: estimator, exploration strategy and budget.

    Parameters
    ----------
    method : str
        A method name of the paper (``parse_method``) or ``true`` (the true model).
    strategy : {'greedy', 'epsilon-greedy', 'optimistic', 'posterior-sampling'}
        ``posterior-sampling`` is approximate PSRL (exact for Single task only; see
        ``exploration.py``).
    steps : int
        Interaction budget.
    refit_every, checkpoint_every : int
        Steps between refits (and replans) and between recorded checkpoints.
    max_episode_steps : int
        Step cap of an episode (then back to S).
    known_count : float
        R-MAX's m: effective samples that make a pair known (``optimistic``).
    epsilon : EpsilonSchedule
        The schedule of ``epsilon-greedy``.
    warm_start : bool
        EM refits start from the previous fit (Comp(M), Comp(CV)).
    cold_every : int
        With ``warm_start``, every ``cold_every``-th refit is cold (random restarts): a warm
        start cannot revive a component that died while the data was scarce (its gate is
        ~0 everywhere), so early degenerate fits would otherwise stick.
    ties : {'first', 'random'}
        How the agent's plans break near-ties of Q: the lowest action index ("up"), or a tied
        action at random from the agent's tie stream (a fifth child of its seed). Early on
        every unseen pair ties, so the rule steers a greedy agent's first episodes.
    """

    method: str = "Comp(CV)"
    strategy: str = "optimistic"
    steps: int = 5000
    refit_every: int = 100
    checkpoint_every: int = 100
    max_episode_steps: int = MAX_EPISODE_STEPS
    known_count: float = KNOWN_COUNT
    epsilon: EpsilonSchedule = field(default_factory=EpsilonSchedule)
    warm_start: bool = True
    cold_every: int = COLD_EVERY
    ties: str = "first"

    def __post_init__(self):
        check_ties(self.ties)
        if self.strategy not in STRATEGIES:
            raise OrlError(
                f"unknown strategy {self.strategy!r}: use one of {', '.join(STRATEGIES)}"
            )
        for name in ("steps", "refit_every", "checkpoint_every", "max_episode_steps", "cold_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise OrlError(f"{name} = {v!r}: give a positive integer")
        k = self.known_count
        if isinstance(k, bool) or not isinstance(k, int | float) or not k > 0:
            raise OrlError(f"known_count = {k!r}: give a positive number of samples")
        method_label(self.method)  # a one-line error for an unknown method

    @property
    def label(self) -> str:
        return method_label(self.method)


def method_label(method: str) -> str:
    """The canonical label of a method name, ``True model`` for ``true``."""
    if str(method).strip().lower() in ("true", "true model"):
        return TRUE_MODEL
    return parse_method(method).label


@dataclass
class Estimate:
    """A fitted model as the agent uses it."""

    probs: np.ndarray  # (n_learnable, 4, 9)
    shared_tasks: np.ndarray | None  # (n_tasks, 4, 9) shared counts; None for an exact model
    effective: np.ndarray | None  # (n_learnable, 4) effective sample size of each pair
    params: dict
    converged: bool | None = None
    greedy: np.ndarray | None = None  # the planned policy, set by the loop
    value: float = float("nan")  # its exact value from S on the true model
    kl: float = float("nan")


class Learner:
    """Refits one method on the agent's transitions (estimator kept, so EM warm-starts)."""

    def __init__(self, world, observations, regions: RegionMap, method: str, seed, warm_start):
        self.world, self.tasks = world, regions.tasks
        self.pairs = np.column_stack(
            [self.tasks.ravel(), np.tile(np.arange(world.n_actions), world.n_learnable)]
        )
        self.exact = method_label(method) == TRUE_MODEL
        self.est, self.min_n, self.warm_start = None, 1, False
        if not self.exact:
            m = parse_method(method)
            self.est = m.make(observations, n_tasks=regions.n_tasks, seed=seed, world=world)
            self.warm_start = warm_start and "warm_start" in self.est.get_params()
            self.min_n = int(getattr(self.est, "n_folds", 1))  # CV needs a transition a fold

    def prior(self) -> Estimate:
        """Before any refit: the smoothing prior (or the truth for the exact model)."""
        if self.exact:
            return Estimate(self.world.true_outcome_probs, None, None, {})
        A, K = self.world.n_actions, self.world.n_outcomes
        zeros = np.zeros((len(self.tasks), A, K))
        n_tasks = int(self.tasks.max()) + 1
        shared = np.zeros((n_tasks, A, K))
        probs = self.world.merge_outcomes(smooth(zeros, SMOOTHING))
        return Estimate(probs, shared, zeros.sum(axis=-1), {})

    def fit(self, X: np.ndarray, y: np.ndarray, cold: bool = False) -> Estimate | None:
        """The estimate on transitions (X, y) (``cold``: no warm start this time); None if
        there are too few to fit yet."""
        if self.exact or len(X) < self.min_n:
            return None
        if self.warm_start:
            self.est.set_params(warm_start=not cold)
        self.est.fit(X, y)
        shape = (self.world.n_learnable, self.world.n_actions, self.world.n_outcomes)
        probs = self.world.merge_outcomes(self.est.predict_proba(self.pairs).reshape(shape))
        shared = self.est.shared_counts()
        effective = shared[self.tasks, np.arange(self.world.n_actions)].sum(axis=-1)
        converged = getattr(self.est, "converged_", None)
        return Estimate(probs, shared, effective, self.est.chosen_params(), converged)


@dataclass
class Checkpoint:
    step: int
    episodes: int
    value: float
    kl: float
    discounted_return: float
    regret: float  # the greedy policy's value gap, value x steps
    refits: int
    effective_count: float  # mean effective samples per learnable pair (NaN: exact model)
    params: dict
    converged: bool | None
    fit_seconds: float  # cumulative, refits
    plan_seconds: float  # cumulative, planning and exact evaluation
    return_shortfall: float = float("nan")  # sum over finished episodes of V* - return


@dataclass
class AgentRun:
    """The result of one agent: its checkpoints and the summary figures."""

    method: str
    strategy: str
    optimal_value: float
    checkpoints: list[Checkpoint]
    states: np.ndarray  # (steps,) learnable state of every transition
    actions: np.ndarray
    outcomes: np.ndarray  # displacement outcome 0..8
    ended: np.ndarray  # True where the episode ended with that transition
    warnings: list[str] = field(default_factory=list)
    interrupted: bool = False
    terminated: bool = False  # the interruption was SIGTERM (exit 143), not Ctrl-C (130)

    def curve(self, name: str) -> np.ndarray:
        return np.array([getattr(c, name) for c in self.checkpoints], dtype=float)

    def summary(self) -> dict:
        """final_value, optimal_value, steps_to_1pct / 5pct, regret (the greedy policy's
        value gap), return_shortfall (the acting agent's), steps, episodes, ..."""
        last = self.checkpoints[-1]
        steps, values = self.curve("step"), self.curve("value")
        out = {
            "method": self.method,
            "strategy": self.strategy,
            "final_value": last.value,
            "optimal_value": self.optimal_value,
        }
        for frac in WITHIN:
            out[f"steps_to_{round(frac * 100)}pct"] = steps_to_within(
                steps, values, self.optimal_value, frac
            )
        out.update(
            value_gap=last.regret,
            regret=last.regret,  # the value gap's older name, kept for scripts
            return_shortfall=last.return_shortfall,
            discounted_return=last.discounted_return,
            steps=last.step,
            episodes=last.episodes,
            final_kl=last.kl,
            refits=last.refits,
            fit_seconds=last.fit_seconds,
            plan_seconds=last.plan_seconds,
            warnings=self.warnings,
            interrupted=self.interrupted,
        )
        return out


def steps_to_within(steps, values, optimal: float, frac: float) -> int | None:
    """The first checkpoint step from which every value is within ``frac`` of |optimal| of
    the optimum; None when the last checkpoint is not."""
    values = np.asarray(values, dtype=float)
    ok = values >= optimal - frac * abs(optimal) - VALUE_TOL
    if not len(ok) or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(steps[bad[-1] + 1] if len(bad) else steps[0])


class Agent:
    """One agent's state: its learner, planner, strategy, environment and data so far.

    ``run_agent`` makes one and calls ``run``; ``refit``, ``checkpoint`` and ``step`` are its
    parts (``benchmarks/bench_online.py`` times a refit from a saved state).
    """

    def __init__(self, world, config, observations, regions, seeds):
        env_ss, agent_ss, method_seed, tie_ss = seeds
        self.world, self.config = world, config
        self.terminated = False
        self.learner = Learner(
            world, observations, regions, config.method, method_seed, config.warm_start
        )
        ties_rng = np.random.default_rng(tie_ss) if config.ties == "random" else None
        self.planner = Planner(world, config.ties, ties_rng)
        self.true = sparse_model(world, world.true_outcome_probs)
        self.optimal = float(policy_iteration(self.true)[0][self.true.start])
        rng = np.random.default_rng(agent_ss)
        self.strategy = make_strategy(config, world, self.planner, rng, regions.tasks, SMOOTHING)
        self.env = Environment(world, env_ss, config.max_episode_steps)
        self.X = np.zeros((config.steps, 2), dtype=np.int64)
        self.y = np.zeros(config.steps, dtype=np.int64)
        self.states = np.zeros(config.steps, dtype=np.int64)
        self.ended = np.zeros(config.steps, dtype=bool)
        self.regret = self.fit_seconds = self.plan_seconds = 0.0
        self.refits = 0
        self.estimate = self._adopt(self.learner.prior())
        self.checkpoints: list[Checkpoint] = []

    def _adopt(self, est: Estimate) -> Estimate:
        """Plan the greedy policy of an estimate and evaluate it exactly on the truth."""
        t0 = time.perf_counter()
        est.greedy = self.planner.plan(self.planner.model(est.probs), "greedy")
        est.value = float(evaluate_policy(self.true, est.greedy)[self.true.start])
        est.kl = kl_divergence(self.world.true_outcome_probs, est.probs, self.world)
        self.plan_seconds += time.perf_counter() - t0
        return est

    def refit(self, t: int, cold: bool | None = None) -> Estimate | None:
        """Refit on the first t transitions and adopt the fit (None: too few to fit);
        ``cold`` overrides the schedule (every ``cold_every``-th refit, the first included)."""
        t0 = time.perf_counter()
        cold = self.refits % self.config.cold_every == 0 if cold is None else cold
        est = self.learner.fit(self.X[:t], self.y[:t], cold)
        self.fit_seconds += time.perf_counter() - t0
        if est is None:
            return None
        self.refits += 1
        self.estimate = self._adopt(est)
        return self.estimate

    def checkpoint(self, t: int) -> Checkpoint:
        e = self.estimate
        eff = float(np.mean(e.effective)) if e.effective is not None else float("nan")
        cp = Checkpoint(
            step=t,
            episodes=self.env.episodes,
            value=e.value,
            kl=e.kl,
            discounted_return=self.env.discounted_return,
            regret=self.regret,
            refits=self.refits,
            effective_count=eff,
            params=dict(e.params),
            converged=e.converged,
            fit_seconds=self.fit_seconds,
            plan_seconds=self.plan_seconds,
            return_shortfall=self.env.episodes * self.optimal - self.env.finished_return,
        )
        self.checkpoints.append(cp)
        return cp

    def step(self, t: int) -> bool:
        """Act once; True when the episode ended."""
        s = self.env.state
        a = self.strategy.act(s, t)
        step = self.env.step(a)
        self.X[t] = (self.learner.tasks[s, a], a)
        self.states[t], self.ended[t] = s, step.ended
        self.y[t] = step.outcome
        self.regret += self.optimal - self.estimate.value
        return step.ended

    def result(self, messages: list[str], interrupted: bool) -> AgentRun:
        n = self.env.steps
        return AgentRun(
            self.config.label,
            self.config.strategy,
            self.optimal,
            self.checkpoints,
            self.states[:n].copy(),
            self.X[:n, 1].copy(),
            self.y[:n].copy(),
            self.ended[:n].copy(),
            messages,
            interrupted,
            self.terminated,
        )

    def run(self, on_checkpoint=None, until: int | None = None) -> bool:
        """The step loop: refit, checkpoint, act, up to the budget (or ``until``: stop just
        before that step's refit); True if interrupted (Ctrl-C)."""
        config, end = self.config, self.config.steps if until is None else until
        episode_start = True
        try:
            for t in range(self.env.steps, end + 1):
                if t == end and until is not None:
                    break
                fresh = self.refit(t) if t and t % config.refit_every == 0 else None
                if t == 0:
                    fresh = self.estimate
                if t % config.checkpoint_every == 0 or t == config.steps:
                    cp = self.checkpoint(t)
                    if on_checkpoint:
                        on_checkpoint(cp)
                if t == config.steps:
                    break
                if fresh is not None or episode_start:
                    self.strategy.prepare(fresh, episode_start)
                episode_start = self.step(t)
        except KeyboardInterrupt as exc:
            self.terminated = isinstance(exc, Terminated)
            done = self.env.steps
            if not self.checkpoints or self.checkpoints[-1].step != done:
                self.checkpoint(done)
            return True
        return False


def agent_bytes(
    world: World, config: AgentConfig, n_regions: int, n_tasks: int, obs_dim: int, levels: int
) -> int:
    """Peak bytes an agent adds to its process: its observations and ``steps`` transitions
    (sized like a dataset's) and its last, largest refit (none for the true model)."""
    from orl_cli.estimators.memory import fit_bytes

    need = dataset_bytes(config.steps, n_regions, obs_dim)
    if method_label(config.method) != TRUE_MODEL:
        cells = world.n_actions * world.n_outcomes
        fit = parse_method(config.method)
        need += fit_bytes(fit, n_regions, n_tasks, obs_dim, config.steps, levels, cells=cells)
    return need


def check_agent(
    world: World,
    config: AgentConfig,
    obs_dim: int = 2,
    obs_kind: str = "gaussian",
    regions: RegionMap | None = None,
) -> None:
    """Refuse an agent that could not fit in memory, before any of its arrays is allocated
    (``orl learn --steps 1e12`` or ``--obs-dim 1e8``)."""
    regions = regions if regions is not None else RegionMap.per_state(world)
    u, levels = regions.n_regions, 3 if obs_kind == "discrete" else 0
    need = agent_bytes(world, config, u, regions.n_tasks, obs_dim, levels)
    what = f"an agent of {config.steps} steps with {u} regions x {obs_dim} observations"
    if method_label(config.method) != TRUE_MODEL:
        what += f" refitting {config.label}"
    check_memory(need, what)


def make_agent(
    world: World,
    config: AgentConfig,
    seed=0,
    *,
    observations: np.ndarray | None = None,
    regions: RegionMap | None = None,
    obs_dim: int = 2,
    obs_kind: str = "gaussian",
    classes=None,
) -> Agent:
    """A fresh agent (see ``run_agent`` for the seed); ``agent.run()`` runs it.
    ``classes``: the Gaussian observation classes of the paper's world (default: its own)."""
    regions = regions if regions is not None else RegionMap.per_state(world)
    if observations is None:  # given observations exist already: their dimension is theirs
        check_agent(world, config, obs_dim, obs_kind, regions)
    else:
        kind = "discrete" if np.asarray(observations).dtype.kind in "iu" else "gaussian"
        check_agent(world, config, np.asarray(observations).shape[1], kind, regions)
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    # the first four children as before a fifth existed (spawn keys 0-3): the same agents
    obs_ss, env_ss, agent_ss, method_ss, tie_ss = ss.spawn(5)
    if observations is None:
        rng = np.random.default_rng(obs_ss)
        observations = draw_observations(world, regions, obs_dim, obs_kind, rng, classes)
    method_seed = int(method_ss.generate_state(1)[0])
    seeds = (env_ss, agent_ss, method_seed, tie_ss)
    return Agent(world, config, observations, regions, seeds)


def run_agent(
    world: World,
    config: AgentConfig,
    seed=0,
    *,
    on_checkpoint: Callable[[Checkpoint], None] | None = None,
    **where,
) -> AgentRun:
    """Run one agent for ``config.steps`` steps from S; the checkpoints and summary.

    ``seed`` (int or SeedSequence) decides everything: the observations (unless given), the
    environment's outcome streams, the strategy's random choices and the estimator's seed, so
    agents with the same seed and different methods or strategies face the same world.
    ``where``: ``observations``, ``regions``, ``obs_dim``, ``obs_kind``, ``classes``
    (``make_agent``).
    ``on_checkpoint`` is called with each checkpoint as it is recorded (a progress display). A
    KeyboardInterrupt stops the run and returns the checkpoints so far (``interrupted``).
    """
    with one_thread(), recorded_warnings() as caught:
        agent = make_agent(world, config, seed, **where)
        interrupted = agent.run(on_checkpoint)
    return agent.result(sorted({str(w.message) for w in caught}), interrupted)


__all__ = [
    "Agent",
    "AgentConfig",
    "AgentRun",
    "Checkpoint",
    "EpsilonSchedule",
    "TRUE_MODEL",
    "agent_bytes",
    "check_agent",
    "make_agent",
    "method_label",
    "run_agent",
    "steps_to_within",
]
