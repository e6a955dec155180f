"""Greedy policies planned on a (true or estimated) model: plan, write, read and draw them.

``plan_policy`` plans on a model of displacement probabilities (the planners of
``orl_cli.planning``: the greedy policy of the Bellman optimality equation, paper section 2) and
keeps, for every learnable state, the chosen action and the policy's exact value under that
model, ``V = (I - gamma P_pi)^-1 r_pi``. A policy file (Parquet, ``orl.kind = policy``; schema
in docs/formats.md) holds one row ``(state, action, value)`` per learnable state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from . import __version__
from .datasets import int_column, read_parquet, write_parquet_atomic
from .errors import OrlError
from .modelfile import json_metadata
from .planning import PLANNERS, check_ties, evaluate_policy, sparse_model
from .worlds import ACTION_DELTAS, ACTIONS, N_ACTIONS, World

META_POLICY = b"orl.policy"
FIGURE_SUFFIXES = (".png", ".pdf")


@dataclass(frozen=True, eq=False)
class Policy:
    """A deterministic policy over the learnable states of a world, with its values.

    Attributes
    ----------
    states : ndarray of int64
        The learnable states, ascending (``world.learnable_states``).
    actions : ndarray of int64
        The action (0 up, 1 down, 2 left, 3 right) taken in each state.
    values : ndarray of float64
        The policy's exact value from each state under the model it was planned on.
    start : int
        State id of S.
    meta : dict
        Where the policy comes from: ``model``, ``planner``, and ``method``/``params`` of a
        fitted model.
    """

    states: np.ndarray
    actions: np.ndarray
    values: np.ndarray
    start: int
    meta: dict = field(default_factory=dict)

    @property
    def start_value(self) -> float:
        """Value from S under the planning model."""
        return float(self.values[np.searchsorted(self.states, self.start)])

    def action_names(self) -> dict[str, str]:
        """``{state id: action name}`` for JSON (keys are strings there anyway)."""
        return {str(s): ACTIONS[a] for s, a in zip(self.states, self.actions, strict=True)}


def plan_policy(
    world: World,
    outcome_probs: np.ndarray,
    planner: str = "policy-iteration",
    rewards: np.ndarray | None = None,
    meta: dict | None = None,
    ties: str = "first",
    tie_seed: int | None = None,
) -> Policy:
    """Plan the greedy policy on a model and evaluate it exactly on that same model.

    Parameters
    ----------
    world : World
        Geometry, rewards and gamma of the MDP.
    outcome_probs : ndarray, shape (n_learnable, 4, 9)
        The model's displacement probabilities (``world.true_outcome_probs`` for the truth).
    planner : str
        ``policy-iteration`` or ``value-iteration`` (both end at the same greedy policy).
    rewards : ndarray, shape (n_learnable, 4, 9), optional
        Rewards of the outcomes to plan with (default: the world's; ``orl_cli.rewards``
        estimates them from a dataset's reward column).
    meta : dict, optional
        Provenance kept with the policy (e.g. ``{"model": "true"}``).
    ties : {'first', 'random'}
        How near-ties of Q are broken: the lowest action index, or uniformly at random
        (``orl_cli.planning.tie_priority``), seeded by ``tie_seed`` (default 0). Both are kept
        in the policy's ``meta`` (``tie_seed`` with ``random`` only).
    tie_seed : int, optional
        The seed of ``ties="random"``.
    """
    if planner not in PLANNERS:
        raise OrlError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    rule = {"ties": check_ties(ties)}
    if ties == "random":
        rule["tie_seed"] = 0 if tie_seed is None else int(tie_seed)
    model = sparse_model(world, outcome_probs, rewards)
    _, actions = PLANNERS[planner](model, ties=ties, rng=rule.get("tie_seed"))
    # value iteration returns its iterate, not the policy's value: evaluate exactly
    values = evaluate_policy(model, actions)
    return Policy(
        world.learnable_states.copy(),
        np.asarray(actions, dtype=np.int64),
        np.asarray(values, dtype=float),
        int(world.start),
        {"planner": planner, **rule, **(meta or {})},
    )


def policy_value_on(world: World, outcome_probs: np.ndarray, policy: Policy) -> float:
    """Exact value from S of ``policy`` on another model (e.g. the truth), with the world's
    rewards (as ``metrics.policy_value`` evaluates)."""
    model = sparse_model(world, outcome_probs)
    return float(evaluate_policy(model, policy.actions)[model.start])


# --- files ------------------------------------------------------------------------------------
def write_policy(path: Path, world: World, policy: Policy) -> Path:
    """Write the policy file: rows (state, action, value), provenance in ``orl.policy``."""
    table = pa.table(
        {
            "state": pa.array(policy.states, pa.int64()),
            "action": pa.array(policy.actions, pa.int64()),
            "value": pa.array(policy.values, pa.float64()),
        }
    )
    meta = {
        **policy.meta,
        "gamma": world.gamma,
        "start": policy.start,
        "start_value": policy.start_value,
        "world": world.fingerprint,
        "version": __version__,
    }
    table = table.replace_schema_metadata({META_POLICY: json.dumps(meta).encode()})
    path = Path(path)
    try:
        write_parquet_atomic(table, path, "policy")
    except OSError as exc:
        raise OrlError(f"cannot write policy file {path}: {exc.strerror}") from None
    return path


def read_policy(path: Path, world: World) -> Policy:
    """Read a policy file for ``world``: every learnable state once, actions 0..3."""
    path = Path(path)
    t = read_parquet(path)
    meta = json_metadata(t, META_POLICY, path)
    if meta.get("world") not in (None, world.fingerprint):
        raise OrlError(f"{path}: the policy was planned on another world (fingerprints differ)")
    states, actions = int_column(t, "state", path), int_column(t, "action", path)
    if "value" not in t.column_names or not pa.types.is_floating(t.column("value").type):
        raise OrlError(f"{path}: needs a float column 'value'")
    values = np.asarray(t.column("value").to_numpy(zero_copy_only=False), dtype=float)
    if not np.isfinite(values).all():
        raise OrlError(f"{path}: column 'value' has NaN, infinite or missing values")
    order = np.argsort(states, kind="stable")
    if not np.array_equal(states[order], world.learnable_states):
        raise OrlError(f"{path}: column 'state' must list every learnable state once")
    if ((actions < 0) | (actions >= N_ACTIONS)).any():
        raise OrlError(f"{path}: column 'action' must be 0..3 (up, down, left, right)")
    return Policy(states[order], actions[order], values[order], int(world.start), meta)


# --- drawing ----------------------------------------------------------------------------------
def check_figure_path(path: Path) -> Path:
    """Refuse a figure name matplotlib would not write as PNG or PDF (before any work)."""
    path = Path(path)
    if path.suffix not in FIGURE_SUFFIXES:
        raise OrlError(f"{path}: a policy figure must end in .png or .pdf")
    if not path.parent.is_dir():
        raise OrlError(f"cannot write {path}: directory {path.parent} does not exist")
    return path


def policy_figure(world: World, policy: Policy, title: str | None = None):
    """Arrows of the policy on the grid, each learnable cell coloured by its value.

    Cells without a policy (terminals, and in terrain worlds walls and teleports) are grey;
    those whose character is not the most common of them (e.g. the goal among the edge cells)
    are labelled with it, and S is marked.
    """
    import matplotlib.pyplot as plt

    from . import figures  # noqa: F401  (selects the Agg backend)

    grid = np.full(world.n_states, np.nan)
    grid[policy.states] = policy.values
    grid = grid.reshape(world.height, world.width)
    fig, ax = plt.subplots(figsize=(6.6, 6.2 * world.height / world.width))
    ax.set_facecolor("#7a7a7a")  # cells without a policy (NaN) show the background
    image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", interpolation="nearest")
    fig.colorbar(image, ax=ax, shrink=0.8, label="value under the planning model")
    rows, cols = np.divmod(policy.states, world.width)  # drawing positions only
    deltas = np.asarray(ACTION_DELTAS, dtype=float)[policy.actions]
    ax.quiver(
        cols,
        rows,
        deltas[:, 1],
        -deltas[:, 0],
        pivot="middle",
        color="white",
        edgecolor="black",
        linewidth=0.4,
        scale=1.6,
        scale_units="xy",
        width=0.006,
    )
    _label_cells(ax, world, policy.start)
    ax.set_xticks(np.arange(-0.5, world.width, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, world.height, 1), minor=True)
    ax.grid(which="minor", color="#b0b0b0", linewidth=0.5)
    ax.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)
    ax.set_title(title or f"greedy policy, value from S {policy.start_value:.4f}", fontsize=10)
    return fig


def _label_cells(ax, world: World, start: int) -> None:
    """Label the cells without a policy (terminals, walls, teleports) by their character,
    except the most common one (the edge), and mark S."""
    idle = np.flatnonzero(world.learnable_index < 0)
    chars = world.cells[idle]
    if len(chars):
        kinds, counts = np.unique(chars, return_counts=True)
        common = kinds[np.argmax(counts)]
        for s in idle[chars != common]:
            r, c = divmod(int(s), world.width)
            ax.text(c, r, world.cells[s], ha="center", va="center", fontweight="bold")
    r, c = divmod(int(start), world.width)
    ax.text(
        c - 0.32, r - 0.3, "S", ha="center", va="center", fontsize=7, color="red", fontweight="bold"
    )


def draw_policy(path: Path, world: World, policy: Policy, title: str | None = None) -> Path:
    """Write the policy figure (PNG or PDF by the suffix, atomically, no dates inside)."""
    from .figures import save_figure

    path = check_figure_path(path)
    return save_figure(policy_figure(world, policy, title), path)


__all__ = [
    "Policy",
    "check_figure_path",
    "draw_policy",
    "plan_policy",
    "policy_figure",
    "policy_value_on",
    "read_policy",
    "write_policy",
]
