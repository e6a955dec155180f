"""A Gymnasium-style table ``P[s][a] = [(prob, s', reward, end)]`` as an orl ``TabularWorld``:
the one conversion behind every imported environment without a grid (Taxi from its own ``P``,
MiniGrid from a ``P`` built by stepping it)."""

from __future__ import annotations

import json

import numpy as np

from orl_cli.errors import OrlError


def world_from_p(
    P, initial, what_happens, label, *, gamma, start, action_names, observe=None, **info
):
    """A ``TabularWorld`` of a Gymnasium ``P`` (``P[s][a]`` = [(prob, s', reward, done)]):
    outcome classes are the distinct ``what_happens(s, s')``; learnable states those reached
    from the start distribution without an end; a class that cannot happen in a state leads
    back to it with probability 0. Rewards are the expected rewards of each outcome;
    ``observe(s)`` gives a state's observation class (default: one class for all)."""
    from orl_cli.world.mdp import TabularWorld

    S, A = len(P), len(P[0])
    starts = np.flatnonzero(np.asarray(initial) > 0)
    if start is None:
        start = int(starts[0])
    elif not (0 <= int(start) < S) or initial[int(start)] <= 0:
        raise OrlError(
            f"--start {start}: not a start state of the environment (ids {starts[:5]}...)"
        )
    learnable = _reachable(P, starts)
    keys = sorted(
        {what_happens(s, s2) for s in learnable for a in range(A) for _, s2, _, _ in P[s][a]},
        key=str,
    )
    cls = {k: i for i, k in enumerate(keys)}
    L, K = len(learnable), len(keys)
    nxt = np.repeat(np.asarray(learnable)[:, None], K, axis=1)
    probs, pr = np.zeros((L, A, K)), np.zeros((L, A, K))
    ends = np.zeros((L, K), dtype=bool)
    for i, s in enumerate(learnable):
        for a in range(A):
            for p, s2, r, done in P[s][a]:
                k = cls[what_happens(s, s2)]
                nxt[i, k], ends[i, k] = s2, bool(done)
                probs[i, a, k] += p
                pr[i, a, k] += p * r
    rewards = np.where(probs > 0, pr / np.where(probs > 0, probs, 1.0), 0.0)
    src = info.pop("source")
    if observe is not None:
        info["obs_class"] = np.array([observe(s) for s in learnable], dtype=np.int64)
    return TabularWorld(
        S,
        np.asarray(learnable),
        nxt,
        probs,
        rewards,
        ends,
        int(start),
        gamma,
        tuple(action_names),
        tuple(label(k) for k in keys),
        source=json.dumps(src, sort_keys=True),
        **info,
    )


def _reachable(P, starts) -> list[int]:
    """States reached from ``starts`` by transitions that do not end the episode, sorted."""
    seen, todo = set(int(s) for s in starts), [int(s) for s in starts]
    while todo:
        s = todo.pop()
        for a in range(len(P[s])):
            for p, s2, _, done in P[s][a]:
                if p > 0 and not done and int(s2) not in seen:
                    seen.add(int(s2))
                    todo.append(int(s2))
    return sorted(seen)
