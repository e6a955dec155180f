"""MiniGrid's static layouts as orl tabular worlds (``orl gym import MiniGrid-...``).

A state is MiniGrid's (cell, direction): id ``(y * width + x) * 4 + dir``. The actions are
MiniGrid's three that move the agent, ``left``, ``right`` and ``forward`` (its ids 0, 1, 2):
in a static layout pickup, drop, toggle and done change nothing. The true model is MiniGrid's
own ``step`` from every reachable (cell, direction), so planning on the world is planning on
the environment. Outcome classes are what happens relative to the agent: ``turn left``,
``turn right``, ``forward`` (entered the cell ahead) and ``stay`` (the cell ahead blocks).

``slip`` makes it stochastic, where ORL has something to learn: with probability ``slip`` the
executed action is drawn uniformly from the three (the chosen one included), so a chosen action
happens with probability ``1 - slip + slip / 3``. The goal pays 1: MiniGrid's
``1 - 0.9 * step_count / max_steps`` depends on a step count no state holds, and the world's
discount plays its part. Lava ends the episode with reward 0, as in MiniGrid.

Observations come from what the agent senses: the observation class of a state is whether
MiniGrid's object in the cell ahead lets the agent in (``can_overlap``; class 1 where it
blocks: a wall), which is exactly what decides the forward action's outcome.
"""

from __future__ import annotations

import numpy as np

from orl_cli.errors import OrlError

ACTIONS = ("left", "right", "forward")  # MiniGrid's Actions 0, 1, 2
STATIC = {"wall", "goal", "lava", "floor"}  # objects that neither move nor change
DIRS = 4


def is_minigrid(env_id: str) -> bool:
    return str(env_id).startswith("MiniGrid-")


def check_slip(slip: float) -> float:
    slip = float(slip)
    if not 0.0 <= slip <= 1.0:
        raise OrlError(f"--slip {slip}: give a probability from 0 to 1")
    return slip


def minigrid_env(env_id: str, layout_seed: int = 0):
    """The unwrapped MiniGrid environment reset with ``layout_seed`` (FourRooms and the
    Random variants draw their layout from it), or a one-line OrlError."""
    try:
        import gymnasium
        import minigrid  # noqa: F401  (registers the MiniGrid environments)
    except ImportError:
        raise OrlError("MiniGrid needs the gym extra: pip install 'orl[gym]'") from None
    try:
        env = gymnasium.make(env_id).unwrapped
    except gymnasium.error.Error as exc:
        raise OrlError(f"cannot make {env_id}: {exc}") from None
    env.reset(seed=int(layout_seed))
    kinds = {c.type for c in env.grid.grid if c is not None}
    if kinds - STATIC:
        raise OrlError(
            f"{env_id} has {', '.join(sorted(kinds - STATIC))}: orl imports MiniGrid's static "
            "layouts (walls, goals, lava), e.g. MiniGrid-Empty-8x8-v0, "
            "MiniGrid-LavaCrossingS9N1-v0, MiniGrid-FourRooms-v0"
        )
    return env


def _state(env) -> int:
    x, y = (int(v) for v in env.agent_pos)
    return (y * env.width + x) * DIRS + int(env.agent_dir)


def _decode(s: int, width: int) -> tuple[int, int, int]:
    cell, d = divmod(int(s), DIRS)
    y, x = divmod(cell, width)
    return x, y, d


def _step(env, s: int, a: int) -> tuple[int, float, bool]:
    """MiniGrid's own step from state s: (next state, reward, end)."""
    x, y, d = _decode(s, env.width)
    env.agent_pos, env.agent_dir, env.step_count = (x, y), d, 0
    _, reward, terminated, _, _ = env.step(a)
    return _state(env), (1.0 if reward > 0 else 0.0), bool(terminated)


def minigrid_p(env, slip: float) -> tuple[list, int]:
    """Gymnasium-style ``P[s][a] = [(prob, s', reward, end)]`` over the states reachable from
    the start (others: empty), and the start state."""
    start = _state(env)
    S = env.width * env.height * DIRS
    base = {}
    todo, seen = [start], {start}
    while todo:
        s = todo.pop()
        base[s] = [_step(env, s, a) for a in range(len(ACTIONS))]
        for s2, _, end in base[s]:
            if not end and s2 not in seen:
                seen.add(s2)
                todo.append(s2)
    A = len(ACTIONS)
    P = [[[] for _ in range(A)] for _ in range(S)]
    for s, steps in base.items():
        for a in range(A):
            for b, (s2, r, end) in enumerate(steps):
                p = (1.0 - slip if a == b else 0.0) + slip / A
                if p > 0:
                    P[s][a].append((p, s2, r, end))
    return P, start


def minigrid_world(env_id: str, gamma: float, slip: float = 0.0, layout_seed: int = 0):
    """The ``TabularWorld`` of a MiniGrid static layout (see the module docstring)."""
    from .tabular import world_from_p

    slip = check_slip(slip)
    env = minigrid_env(env_id, layout_seed)
    P, start = minigrid_p(env, slip)
    width = env.width

    def what_happens(s: int, s2: int) -> str:
        x, y, d = _decode(s, width)
        x2, y2, d2 = _decode(s2, width)
        if (x2, y2) != (x, y):
            return "forward"
        return {0: "stay", 1: "turn right", 3: "turn left"}[(d2 - d) % DIRS]

    def blocked_ahead(s: int) -> int:
        x, y, d = _decode(s, width)
        dx, dy = ((1, 0), (0, 1), (-1, 0), (0, -1))[d]  # MiniGrid's DIR_TO_VEC
        cell = env.grid.get(x + dx, y + dy)
        return int(cell is not None and not cell.can_overlap())

    initial = np.zeros(len(P))
    initial[start] = 1.0
    return world_from_p(
        P,
        initial,
        what_happens,
        str,
        gamma=gamma,
        start=None,
        action_names=ACTIONS,
        observe=blocked_ahead,
        name=env_id.removeprefix("MiniGrid-").removesuffix("-v0").lower(),
        source={
            "gym": env_id,
            "kwargs": {},
            "slip": slip,
            "layout_seed": int(layout_seed),
            "actions": [0, 1, 2],
            "width": width,
            "height": env.height,
        },
    )
