"""Planning on a (true or estimated) model: value iteration, policy iteration, exact evaluation.

The model of a world is kept sparse: ``P`` has one row per learnable pair (state-major,
``l * 4 + a``) and one column per learnable state; probability mass that enters a terminal cell
leaves the chain (the episode ends there), and its reward is folded into the expected reward
``r[l * 4 + a] = sum_s' P(s'|s,a) R(s')``. Terminal values are 0.

Speed (``benchmarks/scale.py``): a Bellman sweep works on the rows of ``P`` reordered
action-major, so that the maximum over actions is one maximum along the leading axis of an
(A, n_states) array, row against whole row (not a reduction over an axis of length 4); each
row's product, hence every value, is the same as with the state-major rows. Policy iteration
starts from the greedy policy of a few Bellman sweeps on small worlds (the paper's 15x15) and
of value iteration to ``START_TOL`` on larger ones, where a fixed number of sweeps leaves the
far side of the grid unplanned and costs about one exact solve per cell of distance (145
solves, 7 s on a 200x200 world; 1-3 from the value-iteration start). On large worlds the exact
solve eliminates the cells in nested dissection order (``dissection.py``).

Small worlds (up to ``PADDED_MAX_STATES`` = 1000 learnable states; at 33x33, 960 states, the
padded path still plans and evaluates 2.5 times as fast) take the padded path (``padded.py``).
A plan of the paper's world is little arithmetic: what it cost was SciPy's overhead around it
(a model's COO-to-CSR conversion, fancy row indexing of ``P`` for the action-major rows and for
every policy's rows, SuperLU's set-up). Such a model keeps its rows as K slots per pair (next
state, probability) on a layout its world's models share, and builds ``P`` only when asked; the
sweeps' action-major CSR comes from the layout's structure with one gather, and the exact solve
assembles I - gamma P_pi in LAPACK's banded layout and runs gbsv (a grid world's states are
row-major, so its band is about a grid row: 14 on either side at 15x15). The sweeps stay CSR
products, which measured fastest at 168 states (per product 4-6 us, against 13-20 us for a
dense matrix-vector product and 15-25 us for a gather over the padded slots). Measured on this
project's 2-core AMD EPYC (CPU time, one BLAS thread, old and new interleaved): one exact solve
0.08-0.10 ms against SuperLU's 0.34-0.55; ``metrics.policy_value`` of one of the paper's
estimated models (plan + exact evaluation on the truth) 1.46 ms (1.01-2.50) against 4.42
(3.42-5.68); the paper-2d sweep's evaluation time (its rows' eval_seconds, 1400 rows, summed)
8.0-8.1 s against 16.9-18.1 s in two runs each (``benchmarks/small_world_planning.py``,
``docs/performance.md``). Policies are the sparse path's; values differ in the last bits (at
most 1.1e-15 on the paper-2d sweep), the LU being another. A world whose band is wider than
``padded.BAND_MAX`` (Taxi's 80 + 80: gbsv 20 ms, SuperLU 0.6 ms) solves by SuperLU.

Ties: actions whose Q is within ``TIE_TOL`` of a state's best are tied. ``ties="first"`` (the
default, and the rule of every stored result) takes the lowest action index ("up");
``ties="random"`` takes one of them uniformly at random, deterministically given a seed. Unseen
pairs of a sparse dataset all have the same estimate, hence exactly tied Q, so the rule decides
much of such a policy (the Single task row of Table 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.limits import format_bytes, memory_limit
from orl_cli.world.terrains import N_ACTIONS
from orl_cli.world.worlds import World

from .dissection import nested_dissection
from .padded import Layout, Padded, action_major_csr, padded_of, solve_banded

if TYPE_CHECKING:  # SciPy is imported where a plan is built (~0.2 s a command needs only then)
    import scipy.sparse as sp

TIE_TOL = 1e-9
WARM_SWEEPS = 50  # the start of policy iteration on small worlds
SMALL_WORLD_STATES = 1000  # up to this many learnable states a world is small (15x15: 168)
# up to this many, plans take the padded path (0: never): still 2.5x the sparse path's speed
# at 33x33 (960 states); the worlds above are large (nested dissection, bands over BAND_MAX)
PADDED_MAX_STATES = SMALL_WORLD_STATES
START_TOL = 1e-3  # value iteration's sup-norm change at the start of PI on larger worlds
TIE_RULES = ("first", "random")


class SparseModel:
    """Sub-stochastic transition matrix among learnable states and expected rewards.

    ``P`` is (n_learnable * A, n_learnable) CSR, rows state-major (``l * A + a``); ``r`` is
    (n_learnable * A,); ``start`` the index of S among learnable states; ``order`` the
    elimination order of exact evaluation (large worlds). A small world's model
    (``sparse_model``) is built from its padded rows instead (``padded``, ``padded.py``) and
    builds ``P`` the first time it is asked for, entry for entry as a large world's; a model
    built from ``P`` gets its padded rows from it when a small world's plan needs them.
    """

    def __init__(
        self,
        P: sp.csr_matrix | None,
        r: np.ndarray,
        gamma: float,
        start: int,
        order: np.ndarray | None = None,
        n_actions: int = N_ACTIONS,
        padded: Padded | None = None,
    ):
        if P is None and padded is None:
            raise ValueError("a SparseModel needs its transition matrix P or its padded rows")
        if P is not None:  # what the cached properties below would build from the other
            self.__dict__["P"] = P
        if padded is not None:
            self.__dict__["padded"] = padded
        self.r, self.gamma, self.start = r, gamma, start
        self.order, self.n_actions = order, n_actions

    @property
    def n_states(self) -> int:
        return len(self.r) // self.n_actions

    @property
    def small(self) -> bool:
        """Whether this model's plans take the padded path (up to PADDED_MAX_STATES)."""
        return self.order is None and self.n_states <= PADDED_MAX_STATES

    @cached_property
    def P(self) -> sp.csr_matrix:
        return self.padded.state_major_csr()

    @cached_property
    def padded(self) -> Padded:
        return padded_of(self.P, self.n_actions)

    @cached_property
    def by_action(self) -> tuple[sp.csr_matrix, np.ndarray]:
        """``P`` and ``r`` with their rows action-major (``a * n_states + l``)."""
        order = np.arange(len(self.r)).reshape(-1, self.n_actions).T.ravel()
        if "padded" in self.__dict__:  # straight from the slots, no CSR of P needed
            return action_major_csr(self.padded), self.r[order]
        return self.P[order], self.r[order]


def sparse_model(
    world: World, outcome_probs: np.ndarray, rewards: np.ndarray | None = None
) -> SparseModel:
    """Build the sparse model from (n_learnable, A, K) outcome probabilities and the
    rewards of the outcomes (default: the world's, known rewards; else an estimate of the
    same shape, ``rewards.py``). A small world's model keeps its padded rows (``padded.py``)
    and builds ``P`` only when it is asked for."""
    n, A = world.n_learnable, world.n_actions
    probs = np.asarray(outcome_probs, dtype=float).reshape(n * A, -1)
    rew = world.outcome_rewards if rewards is None else np.asarray(rewards, dtype=float)
    r = (probs * rew.reshape(n * A, -1)).sum(axis=1)
    start = int(world.learnable_index[world.start])
    if n <= PADDED_MAX_STATES:
        return SparseModel(None, r, world.gamma, start, None, A, padded_rows(world, probs))
    nxt = np.repeat(world.outcome_next_state, A, axis=0)  # (n*A, K)
    col = np.where(np.repeat(world.outcome_terminal, A, axis=0), -1, world.learnable_index[nxt])
    keep = (col >= 0) & (probs > 0)
    rows = np.broadcast_to(np.arange(n * A)[:, None], probs.shape)
    import scipy.sparse as sp

    P = sp.csr_matrix((probs[keep], (rows[keep], col[keep])), shape=(n * A, n))
    order = elimination_order(world) if n > SMALL_WORLD_STATES else None
    return SparseModel(P, r, world.gamma, start, order, A)


def padded_rows(world: World, probs: np.ndarray) -> Padded:
    """The padded rows of (n_learnable * A, K) outcome probabilities on the world's layout:
    each row's outcomes by ascending next state, those that end the episode at 0."""
    slots = world_slots(world)
    if slots.sort is not None:
        n, A = world.n_learnable, world.n_actions
        probs = np.take_along_axis(probs.reshape(n, A, -1), slots.sort[:, None], axis=2)
    return Padded(
        slots.layout,
        np.where(slots.layout.next >= 0, probs.reshape(len(slots.layout.next), -1), 0.0),
    )


@dataclass(frozen=True)
class Slots:
    """Where a small world's outcomes lead: ``sort``, the outcomes of each learnable state
    by ascending next state (None where those that do not end the episode are in that order
    already, as in the paper's world); ``layout``, the padded rows' slots in that order."""

    sort: np.ndarray | None
    layout: Layout


_SLOTS: dict[str, Slots] = {}


def world_slots(world: World) -> Slots:
    """The world's ``Slots``, kept per world: its models share them, and with them the CSR
    structure and the band of the layout, each computed once."""
    key = world.fingerprint
    if key not in _SLOTS:
        if len(_SLOTS) >= 8:
            _SLOTS.clear()
        nxt = np.where(world.outcome_terminal, -1, world.learnable_index[world.outcome_next_state])
        seen = np.maximum.accumulate(nxt, axis=1)  # the ends (-1) may be anywhere
        sort = None
        if not ((nxt[:, 1:] >= seen[:, :-1]) | (nxt[:, 1:] < 0)).all():
            sort = np.argsort(nxt, axis=1, kind="stable")  # the ends first
            nxt = np.take_along_axis(nxt, sort, axis=1)
        _SLOTS[key] = Slots(sort, Layout(np.repeat(nxt, world.n_actions, axis=0), world.n_actions))
    return _SLOTS[key]


_ORDERS: dict[str, np.ndarray] = {}


def elimination_order(world: World) -> np.ndarray | None:
    """Nested dissection of the world's learnable cells (``dissection.py``), kept per world."""
    if not hasattr(world, "width"):  # no grid to dissect: SuperLU's own ordering
        return None
    key = world.fingerprint
    if key not in _ORDERS:
        if len(_ORDERS) >= 8:
            _ORDERS.clear()
        _ORDERS[key] = nested_dissection(*np.divmod(world.learnable_states, world.width))
    return _ORDERS[key]


def q_values(model: SparseModel, V: np.ndarray) -> np.ndarray:
    """(n_states, A) action values of V (on a small world from the sweeps' action-major rows,
    which need no CSR of ``P``: each row's product, hence every value, is the same)."""
    if model.small:
        P, r = model.by_action
        return (r + model.gamma * (P @ V)).reshape(model.n_actions, -1).T
    return (model.r + model.gamma * (model.P @ V)).reshape(-1, model.n_actions)


def check_ties(ties: str) -> str:
    """``ties`` if it is a tie rule, else a one-line OrlError naming the valid ones."""
    if ties not in TIE_RULES:
        raise OrlError(
            f"unknown tie rule {ties!r}: use first (the lowest action index) or random "
            "(uniform among the tied actions, seeded)"
        )
    return ties


def tie_priority(
    n_states: int,
    ties: str = "first",
    rng: np.random.Generator | int | None = None,
    n_actions: int = N_ACTIONS,
) -> np.ndarray | None:
    """The ranks that break near-ties of one plan: None for ``first`` (the lowest index wins);
    for ``random`` a uniform number per (state, action), drawn once from ``rng``.

    Among any set of tied actions the one of highest rank is then uniform, and every greedy
    step of the plan (value iteration's, each of policy iteration's) breaks a state's ties
    the same way, so the two planners still agree and the draw does not depend on how many
    steps a plan takes.
    """
    if check_ties(ties) == "first":
        return None
    if rng is None:
        raise OrlError("ties='random' needs a seed or a numpy Generator (rng=...)")
    return np.random.default_rng(rng).random((n_states, n_actions))


def greedy_policy(Q: np.ndarray, priority: np.ndarray | None = None) -> np.ndarray:
    """Greedy action per state; near-ties (within TIE_TOL) go to the lowest action index, or
    with ``priority`` (``tie_priority``) to the tied action of highest priority."""
    best = Q >= Q.max(axis=1, keepdims=True) - TIE_TOL
    if priority is None:
        return np.argmax(best, axis=1)
    return np.argmax(np.where(best, priority, -1.0), axis=1)


def evaluate_policy(model: SparseModel, policy: np.ndarray) -> np.ndarray:
    """Exact value of a deterministic policy: solve (I - gamma P_pi) V = r_pi (on a small
    world by banded LU, ``padded.solve_banded``; else by SuperLU's own ordering, or by LU in
    ``model.order``)."""
    n = model.n_states
    rows = np.arange(n) * model.n_actions + np.asarray(policy)
    solver = "banded LU"
    try:
        if model.small:
            V = solve_banded(model.padded, rows, model.r[rows], model.gamma)
            if V is not None:
                return V
        solver = "SuperLU"
        return _solve_sparse(model, rows)
    except (MemoryError, SystemError) as exc:  # SuperLU's gstrf out of room: SystemError
        raise OrlError(
            f"the exact solve of a policy's values on {n} states ran out of memory "
            f"({solver}: {type(exc).__name__} {exc}) within the "
            f"{format_bytes(memory_limit())} the memory checks allowed: plan a smaller world, "
            "or free memory (or raise ulimit -v) and retry"
        ) from None


def _solve_sparse(model: SparseModel, rows: np.ndarray) -> np.ndarray:
    """SuperLU's solve of (I - gamma P_pi) V = r_pi, P_pi the rows ``rows`` of ``P`` (in
    ``model.order`` where the model has one)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    A = sp.identity(model.n_states, format="csc") - model.gamma * model.P[rows].tocsc()
    if model.order is None:
        return np.asarray(spsolve(A, model.r[rows]))
    return _solve_in_order(A, model.r[rows], model.order)


def _solve_in_order(A: sp.csc_matrix, b: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Solve A x = b by LU with the unknowns eliminated in ``order`` and no pivoting: A = I -
    gamma P_pi is strictly diagonally dominant by rows (by 1 - gamma at least, gamma < 1),
    so elimination needs no pivots and stays stable, and a pivot would undo the order."""
    from scipy.sparse.linalg import splu

    lu = splu(
        A[order][:, order].tocsc(),
        permc_spec="NATURAL",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    x = np.empty(len(b))
    x[order] = lu.solve(b[order])
    return x


def bellman_sweeps(model: SparseModel, V: np.ndarray, tol: float, max_sweeps: int):
    """Apply the Bellman optimality operator to V until the sup-norm change is below ``tol``
    (``tol <= 0``: exactly ``max_sweeps`` times); returns (V, number of sweeps).

    Each sweep is ``q_values(model, V).max(axis=1)``, value for value.
    """
    P, r = model.by_action
    A, n = model.n_actions, model.n_states
    V, sweeps = np.array(V, dtype=float), 0
    while sweeps < max_sweeps:
        q = P @ V
        q *= model.gamma
        q += r
        new = q.reshape(A, n).max(axis=0)  # over actions: a reduction along whole rows
        sweeps += 1
        diff = new - V if tol > 0 else None  # a fixed number of sweeps needs no change
        V = new
        if diff is not None and max(diff.max(), -diff.min()) < tol:  # sup norm, no |.| pass
            break
    return V, sweeps


def value_iteration(
    model: SparseModel,
    tol: float = 1e-10,
    max_iter: int = 100_000,
    ties: str = "first",
    rng: np.random.Generator | int | None = None,
):
    """Bellman optimality iteration from 0 until the sup-norm change is below ``tol``.

    ``ties``/``rng``: the tie rule of the greedy policy (``tie_priority``). Returns
    (V, policy); V is the iterate, not the policy's value (use ``evaluate_policy``).
    """
    priority = tie_priority(model.n_states, ties, rng, model.n_actions)
    V, _ = bellman_sweeps(model, np.zeros(model.n_states), tol, max_iter)
    return V, greedy_policy(q_values(model, V), priority)


def initial_policy(model: SparseModel, priority: np.ndarray | None = None) -> np.ndarray:
    """The start of policy iteration: the greedy policy of Bellman sweeps from 0 (on a small
    world WARM_SWEEPS of them, on a larger one value iteration to START_TOL)."""
    small = model.n_states <= SMALL_WORLD_STATES
    tol, sweeps = (0.0, WARM_SWEEPS) if small else (START_TOL, 100_000)
    V, _ = bellman_sweeps(model, np.zeros(model.n_states), tol, sweeps)
    return greedy_policy(q_values(model, V), priority)


def policy_iteration(
    model: SparseModel,
    max_iter: int = 1000,
    start: np.ndarray | None = None,
    ties: str = "first",
    rng: np.random.Generator | int | None = None,
):
    """Howard's policy iteration: exact evaluation then greedy improvement until stable.

    ``start``: the first policy (e.g. the previous plan of a slightly changed model, as an
    agent replans); by default ``initial_policy``, from which PI needs 1-3 exact evaluations
    instead of about 10 from the all-"up" policy, and ends at the same policy (the final
    greedy step below fixes ties whatever the start). ``ties``/``rng``: the tie rule
    (``tie_priority``). Returns (V, policy) with V the exact value of the returned policy.

    No tie rule makes PI cycle: a state changes its action only when another is better by
    more than TIE_TOL, and the rule then picks among the actions within TIE_TOL of the best,
    each strictly better than the current one, so every step is an improvement; a state whose
    action is tied-best keeps it until the final greedy step applies the rule once.
    """
    priority = tie_priority(model.n_states, ties, rng, model.n_actions)
    policy = initial_policy(model, priority) if start is None else np.asarray(start)
    for _ in range(max_iter):
        V = evaluate_policy(model, policy)
        Q = q_values(model, V)
        # keep the current action unless another is better by more than the tie tolerance
        current = Q[np.arange(model.n_states), policy]
        better = Q.max(axis=1) > current + TIE_TOL
        if not better.any():
            # the same tie rule as value iteration, so both planners return one policy
            final = greedy_policy(Q, priority)
            return (V if np.array_equal(final, policy) else evaluate_policy(model, final)), final
        policy = np.where(better, greedy_policy(Q, priority), policy)
    return evaluate_policy(model, policy), policy


PLANNERS = {"policy-iteration": policy_iteration, "value-iteration": value_iteration}


def plan(
    model: SparseModel,
    planner: str = "policy-iteration",
    ties: str = "first",
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Optimal (greedy) policy of a model, near-ties broken by ``ties`` (``tie_priority``)."""
    return PLANNERS[planner](model, ties=ties, rng=rng)[1]
