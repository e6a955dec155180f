"""Independent answers for imported environments: a Gymnasium ``P``'s own tables and values,
computed without orl's code, to hold orl's worlds against (tests/gym)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np


def gym_table(P, s, a):
    """{next state: [probability, probability * reward, done]} of P[s][a]."""
    out = defaultdict(lambda: [0.0, 0.0, None])
    for p, s2, r, done in P[s][a]:
        if p == 0:
            continue
        cell = out[int(s2)]
        cell[0] += p
        cell[1] += p * r
        assert cell[2] in (None, bool(done))
        cell[2] = bool(done)
    return dict(out)


def orl_table(world, li, a):
    """The same of orl's world at learnable state li, action a."""
    out = defaultdict(lambda: [0.0, 0.0, None])
    probs, rew = world.true_outcome_probs[li, a], world.outcome_rewards[li, a]
    for o in np.flatnonzero(probs > 0):
        cell = out[int(world.outcome_next_state[li, o])]
        cell[0] += probs[o]
        cell[1] += probs[o] * rew[o]
        cell[2] = bool(world.outcome_terminal[li, o])
    return dict(out)


def value_iteration(P, gamma, start, tol=1e-13):
    """The optimal value from ``start`` of a Gymnasium ``P`` by value iteration (no orl code)."""
    n_states, n_actions = len(P), len(P[0])
    V = np.zeros(n_states)
    while True:
        Q = np.array(
            [
                [
                    sum(p * (r + (0 if d else gamma * V[s2])) for p, s2, r, d in P[s][a])
                    for a in range(n_actions)
                ]
                for s in range(n_states)
            ]
        )
        V_new = Q.max(axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            return V_new[start]
        V = V_new
