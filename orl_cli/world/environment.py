"""A world's true dynamics stepped one transition at a time: episodes from S, reset at terminals.

The environment reads only the world's outcome interface (``true_outcome_probs``,
``outcome_next_state``, ``outcome_rewards``, ``outcome_terminal``, ``learnable_index``,
``start``), so any world behind it (terrain worlds, teleports, bounce-off walls) runs unchanged.
States are *learnable indices* (positions in ``world.learnable_states``).

Outcomes come from common random numbers: the k-th time a pair (l, a) is tried, its outcome is
drawn from the k-th uniform of that pair's own stream (seeded by the environment seed, the pair
and a block number). Two agents that try the same pair get the same answers, however differently
they got there, so paired comparisons of agents over runs carry less noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orl_cli.errors import OrlError

from .worlds import World

BLOCK = 256  # uniforms drawn at once per pair stream
MAX_EPISODE_STEPS = 1000


@dataclass(frozen=True)
class Step:
    """One transition: from learnable state ``state`` by ``action`` to displacement ``outcome``."""

    state: int
    action: int
    outcome: int
    reward: float
    ended: bool  # the episode ended after this step (terminal outcome or step cap)


def seed_words(seed) -> list[int]:
    """Entropy words of an int, SeedSequence or Generator seed (a Generator is drawn from)."""
    if isinstance(seed, np.random.Generator):
        return [int(x) for x in seed.integers(0, 2**32, size=4)]
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return [int(x) for x in ss.generate_state(4)]


class Environment:
    """Episodes of ``world`` under its true dynamics, from S; an episode ends at a terminal
    outcome or after ``max_episode_steps`` steps, and the next one starts at S.

    Parameters
    ----------
    world : World
    seed : int, SeedSequence or Generator
        Seeds the per-pair outcome streams (common random numbers, see the module docstring).
    max_episode_steps : int
        Step cap of an episode.

    Attributes
    ----------
    state : int
        Current learnable state.
    steps, episodes : int
        Steps taken and episodes finished so far.
    discounted_return : float
        Sum over episodes of each episode's discounted return, sum_k gamma^k r_k (the
        episode in progress included).
    finished_return : float
        The same sum over the finished episodes only (``episodes`` of them).
    """

    def __init__(self, world: World, seed=0, max_episode_steps: int = MAX_EPISODE_STEPS):
        if not isinstance(max_episode_steps, int | np.integer) or max_episode_steps < 1:
            raise OrlError(f"max_episode_steps = {max_episode_steps!r}: give a positive integer")
        self.world = world
        self.gamma = world.gamma
        self.max_episode_steps = int(max_episode_steps)
        probs = world.true_outcome_probs
        self._cum = probs.cumsum(axis=-1)
        # rounding can leave the last cumulative sum below 1: never draw past the last outcome
        # of positive probability
        self._last = probs.shape[-1] - 1 - np.argmax(probs[..., ::-1] > 0, axis=-1)
        nxt = world.learnable_index[world.outcome_next_state]
        self._next = np.where(world.outcome_terminal, -1, nxt)  # (n_learnable, 9)
        self._reward = np.asarray(world.outcome_rewards, dtype=float)
        self._words = seed_words(seed)
        self._streams: dict[int, list] = {}
        self.start = int(world.learnable_index[world.start])
        self.state = self.start
        self.steps = self.episodes = self.episode_steps = 0
        self.discounted_return = self.finished_return = 0.0

    def _uniform(self, pair: int) -> float:
        """The next uniform of a pair's stream."""
        s = self._streams.get(pair)
        if s is None or s[1] == BLOCK:
            block = 0 if s is None else s[2] + 1
            u = np.random.default_rng([*self._words, pair, block]).random(BLOCK)
            s = self._streams[pair] = [u, 0, block]
        s[1] += 1
        return float(s[0][s[1] - 1])

    def outcome(self, state: int, action: int) -> int:
        """A displacement outcome of (state, action), from the pair's stream."""
        u = self._uniform(state * self.world.n_actions + action)
        o = int(np.count_nonzero(u > self._cum[state, action]))
        return min(o, int(self._last[state, action]))

    def step(self, action: int) -> Step:
        """Take ``action`` in the current state; move on, or back to S when the episode ends."""
        s, a = self.state, int(action)
        o = self.outcome(s, a)
        r = float(self._reward[s, a, o])
        self.discounted_return += self.gamma**self.episode_steps * r
        self.steps += 1
        self.episode_steps += 1
        nxt = int(self._next[s, o])
        ended = nxt < 0 or self.episode_steps >= self.max_episode_steps
        if ended:
            self.episodes += 1
            self.finished_return = self.discounted_return
            self.episode_steps = 0
            nxt = self.start
        self.state = nxt
        return Step(s, a, o, r, ended)


__all__ = ["Environment", "Step", "MAX_EPISODE_STEPS"]
