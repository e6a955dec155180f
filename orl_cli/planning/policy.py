"""Greedy policies planned on a (true or estimated) model: plan, write and read them
(``figures/policy.py`` draws them).

``plan_policy`` plans on a model of displacement probabilities (the planners of
``orl_cli.planning.solve``: the greedy policy of the Bellman optimality equation, paper
section 2) and keeps, for every learnable state, the chosen action and the policy's exact
value under that model, ``V = (I - gamma P_pi)^-1 r_pi``; ``policy_values_on`` evaluates it
exactly on another model (the truth). A policy file (Parquet,
``orl.kind = policy``; schema in docs/formats.md) holds one row ``(state, action, value)``
per learnable state.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa

from orl_cli.errors import OrlError
from orl_cli.utils.parquet import int_column, json_metadata, read_parquet, write_parquet_atomic
from orl_cli.version import __version__
from orl_cli.world.terrains import ACTIONS
from orl_cli.world.worlds import World

from .solve import PLANNERS, check_ties, evaluate_policy, sparse_model

META_POLICY = b"orl.policy"


@dataclass(frozen=True, eq=False)
class Policy:
    """A deterministic policy over the learnable states of a world, with its values.

    Attributes
    ----------
    states : ndarray of int64
        The learnable states, ascending (``world.learnable_states``).
    actions : ndarray of int64
        The action taken in each state (a grid world's: 0 up, 1 down, 2 left, 3 right).
    values : ndarray of float64
        The policy's exact value from each state under the model it was planned on.
    start : int
        State id of S.
    meta : dict
        Where the policy comes from: ``model``, ``planner``, and ``method``/``params`` of a
        fitted model.
    labels : tuple of str
        The world's action names.
    """

    states: np.ndarray
    actions: np.ndarray
    values: np.ndarray
    start: int
    meta: dict = field(default_factory=dict)
    labels: tuple[str, ...] = ACTIONS  # the world's action names

    @property
    def start_value(self) -> float:
        """Value from S under the planning model."""
        return float(self.values[np.searchsorted(self.states, self.start)])

    def action_names(self) -> dict[str, str]:
        """``{state id: action name}`` for JSON (keys are strings there anyway)."""
        names = self.labels
        return {str(s): names[a] for s, a in zip(self.states, self.actions, strict=True)}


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
        Rewards of the outcomes to plan with (default: the world's; ``orl_cli.planning.rewards``
        estimates them from a dataset's reward column).
    meta : dict, optional
        Provenance kept with the policy (e.g. ``{"model": "true"}``).
    ties : {'first', 'random'}
        How near-ties of Q are broken: the lowest action index, or uniformly at random
        (``orl_cli.planning.solve.tie_priority``), seeded by ``tie_seed`` (default 0). Both are kept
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
        tuple(world.action_names),
    )


def policy_values_on(world: World, outcome_probs: np.ndarray, policy: Policy) -> np.ndarray:
    """Exact value of ``policy`` from every learnable state (``policy.states``' order) on
    another model (e.g. the truth), with the world's rewards (as ``metrics.policy_value``
    evaluates)."""
    return np.asarray(evaluate_policy(sparse_model(world, outcome_probs), policy.actions))


def policy_value_on(world: World, outcome_probs: np.ndarray, policy: Policy) -> float:
    """Exact value from S of ``policy`` on another model (e.g. the truth)."""
    values = policy_values_on(world, outcome_probs, policy)
    return float(values[np.searchsorted(policy.states, policy.start)])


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
    if ((actions < 0) | (actions >= world.n_actions)).any():
        names = ", ".join(world.action_names)
        raise OrlError(f"{path}: column 'action' must be 0..{world.n_actions - 1} ({names})")
    labels = tuple(world.action_names)
    return Policy(states[order], actions[order], values[order], int(world.start), meta, labels)


__all__ = [
    "Policy",
    "plan_policy",
    "policy_value_on",
    "policy_values_on",
    "read_policy",
    "write_policy",
]
