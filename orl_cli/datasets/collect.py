"""Collection policies for offline datasets: how the N transitions of a dataset are gathered.

- ``uniform`` (the paper's, the default): every transition from a state-action pair drawn
  uniformly over the learnable pairs (``datasets.sample_transitions``, bit-identical).
- ``random-walk``: episodes from S under the true dynamics, a uniformly random action at every
  step, back to S at a terminal (or after the episode step cap).
- ``epsilon-greedy``: the same episodes, acting as a near-expert: the true model's optimal
  action, a uniformly random one with probability epsilon.

The episodic policies give the skewed data a deployed agent would see (cells near S visited
often, far ones rarely or never), which the paper set aside on purpose (section 5.1).
"""

from __future__ import annotations

import functools

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.world.environment import MAX_EPISODE_STEPS, Environment
from orl_cli.world.worlds import World

from .dataset import sample_transitions

COLLECT_POLICIES = ("uniform", "random-walk", "epsilon-greedy")
DEFAULT_EPSILON = 0.1


def check_collect(policy: str, epsilon: float = DEFAULT_EPSILON) -> None:
    """One-line errors for an unknown policy or an epsilon outside [0, 1]."""
    if policy not in COLLECT_POLICIES:
        raise OrlError(
            f"unknown collection policy {policy!r}: use one of {', '.join(COLLECT_POLICIES)}"
        )
    ok = isinstance(epsilon, int | float) and not isinstance(epsilon, bool)
    if not ok or not 0.0 <= float(epsilon) <= 1.0:
        raise OrlError(f"epsilon = {epsilon!r} is not a probability: give a value in [0, 1]")


def behaviour(world: World, policy: str, epsilon: float, rng: np.random.Generator):
    """The action rule of an episodic policy: state (learnable index) -> action."""
    if policy == "random-walk":
        return lambda state: int(rng.integers(world.n_actions))
    from orl_cli.planning.solve import plan, sparse_model

    expert = plan(sparse_model(world, world.true_outcome_probs))

    def act(state: int) -> int:
        if rng.random() < epsilon:
            return int(rng.integers(world.n_actions))
        return int(expert[state])

    return act


def collect_transitions(
    world: World,
    n: int,
    rng: np.random.Generator,
    policy: str = "uniform",
    epsilon: float = DEFAULT_EPSILON,
    max_episode_steps: int = MAX_EPISODE_STEPS,
):
    """n transitions (states, actions, next states) gathered by ``policy`` (module docstring).

    ``uniform`` is ``sample_transitions(world, n, rng)``; the episodic policies seed their
    environment and their actions from ``rng``.
    """
    check_collect(policy, epsilon)
    if policy == "uniform":
        return sample_transitions(world, n, rng)
    if n < 0:
        raise OrlError(f"number of transitions {n} must be non-negative")
    env = Environment(world, rng, max_episode_steps)
    act = behaviour(world, policy, float(epsilon), rng)
    li, a, o = (np.empty(n, dtype=np.int64) for _ in range(3))
    for t in range(n):
        step = env.step(act(env.state))
        li[t], a[t], o[t] = step.state, step.action, step.outcome
    return world.learnable_states[li], a, world.outcome_next_state[li, o]


def collector(policy: str = "uniform", epsilon: float = DEFAULT_EPSILON):
    """``collect_transitions`` with the policy fixed: the ``transitions`` hook of
    ``datasets.sample_dataset``."""
    check_collect(policy, epsilon)
    if policy == "uniform":
        return sample_transitions
    return functools.partial(collect_transitions, policy=policy, epsilon=epsilon)


__all__ = [
    "COLLECT_POLICIES",
    "DEFAULT_EPSILON",
    "behaviour",
    "check_collect",
    "collect_transitions",
    "collector",
]
