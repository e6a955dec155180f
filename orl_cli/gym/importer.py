"""Gymnasium grid environments as orl terrain worlds, and data collected from them.

``world_from_gym("FrozenLake-v1", map_name="8x8")`` builds the terrain world whose true model
is the environment's own ``env.unwrapped.P``: every learnable state, action, next state,
probability, reward and end flag (tests/test_gym_import.py checks all of them, and that orl's
optimal value is value iteration on ``P``). Supported: FrozenLake (any map, slippery or not,
``success_rate``, ``reward_schedule``) and CliffWalking (slippery or not). Gymnasium is the
optional extra ``orl[gym]``.

Actions: orl's are (up, down, left, right); the world's ``source`` records the Gymnasium action
of each (``actions``), so that data from the environment is translated exactly.
"""

from __future__ import annotations

import json

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.world.terrains import Terrain
from orl_cli.world.worlds import World

GRIDS = ("FrozenLake-v1", "FrozenLake8x8-v1", "CliffWalking-v1")  # Gymnasium 1.x refuses v0
TABULAR = ("Taxi-v4",)  # any discrete MDP with unwrapped.P, its own outcome classes
SUPPORTED = GRIDS + TABULAR
TAXI_ACTIONS = ("south", "north", "east", "west", "pickup", "dropoff")
GYM_MAPS = ("4x4", "8x8")  # FrozenLake's own map names; NxN else: a seeded random map
FROZEN_ACTIONS = (3, 1, 0, 2)  # gym: LEFT 0, DOWN 1, RIGHT 2, UP 3
CLIFF_ACTIONS = (0, 2, 3, 1)  # gym: UP 0, RIGHT 1, DOWN 2, LEFT 3
CLASSES = ("frozen", "cliff")
PROGRESS_EVERY = 65_536  # transitions between two progress reports of a collection


def _gymnasium():
    try:
        import gymnasium
    except ImportError:
        raise OrlError("the Gymnasium adapters need gymnasium: pip install 'orl[gym]'") from None
    return gymnasium


def make_env(env_id: str, **kwargs):
    """The unwrapped environment (no time limit or checker), or a one-line OrlError."""
    gym = _gymnasium()
    family = _family(env_id)
    try:
        env = gym.make(env_id, **kwargs)
    except (gym.error.Error, TypeError, ValueError, KeyError) as exc:
        raise OrlError(f"cannot make {env_id} with {kwargs}: {exc}") from None
    return env.unwrapped, family


def frozen_lake_map(map_name: str | None = None, desc=None, map_seed: int = 0) -> dict:
    """FrozenLake's keyword arguments for a map: Gymnasium's named ones (4x4, 8x8), a seeded
    random map of any size ``NxN`` (Gymnasium's ``generate_random_map``, frozen with
    probability 0.8), or ``desc``, the rows themselves ("SFFF,FHFH,..." or a list)."""
    if desc is not None and map_name is not None:
        raise OrlError("give --map-name or --desc, not both")
    if desc is not None:
        rows = desc.split(",") if isinstance(desc, str) else list(desc)
        rows = [r.strip() for r in rows]
        if not rows or len({len(r) for r in rows}) != 1 or set("".join(rows)) - set("SFHG"):
            raise OrlError(
                f"--desc {desc!r}: give rows of equal length of S, F, H and G separated by "
                "commas, e.g. SFFF,FHFH,FFFH,HFFG"
            )
        if "".join(rows).count("S") != 1 or "G" not in "".join(rows):
            raise OrlError(f"--desc {desc!r}: a map needs one S and at least one G")
        return {"desc": rows}
    if map_name is None or map_name in GYM_MAPS:
        return {} if map_name is None else {"map_name": map_name}
    size = _square(map_name)
    from gymnasium.envs.toy_text.frozen_lake import generate_random_map

    return {"desc": list(generate_random_map(size=size, seed=int(map_seed)))}


def _square(map_name: str) -> int:
    a, _, b = str(map_name).partition("x")
    if not (a.isdigit() and a == b and 2 <= int(a) <= 200):
        raise OrlError(
            f"--map-name {map_name!r}: give NxN with N from 2 to 200 (4x4 and 8x8 are "
            "Gymnasium's maps; other sizes a random map seeded by --map-seed), or --desc"
        )
    return int(a)


def _family(env_id: str) -> str:
    if env_id not in SUPPORTED:
        raise OrlError(
            f"{env_id!r} is not an environment orl can import: use one of {', '.join(SUPPORTED)}"
            " or a MiniGrid static layout (MiniGrid-Empty-8x8-v0, ...)"
        )
    if env_id.startswith("Taxi"):
        return "taxi"
    return "frozen" if env_id.startswith("FrozenLake") else "cliff"


def _kwargs(env) -> dict:
    """The keyword arguments that decide the environment's dynamics (kept in the world)."""
    spec_kwargs = dict(getattr(env.spec, "kwargs", {}) or {})
    spec_kwargs.pop("render_mode", None)
    return json.loads(json.dumps(spec_kwargs, default=list))


def world_from_gym(
    env_id: str,
    gamma: float = 0.99,
    start: int | None = None,
    slip: float | None = None,
    layout_seed: int = 0,
    **kwargs,
):
    """The orl world of a Gymnasium environment (see the module docstring): a terrain world
    for the grids, a ``TabularWorld`` for the others (``start``: their start state; MiniGrid:
    ``slip`` and the ``layout_seed`` it is reset with, ``gym/minigrid_world.py``)."""
    from .minigrid_world import is_minigrid, minigrid_world

    if is_minigrid(env_id):
        if start is not None or kwargs:
            raise OrlError(f"{env_id}: MiniGrid takes --slip and --map-seed (its layout seed)")
        return minigrid_world(env_id, gamma, slip or 0.0, layout_seed)
    if slip is not None:
        raise OrlError("--slip is for MiniGrid: FrozenLake and CliffWalking slip by --slippery")
    env, family = make_env(env_id, **kwargs)
    if family == "taxi":
        return taxi_world(env, env_id, gamma, start)
    if start is not None:
        raise OrlError("--start is for environments without a grid (Taxi): a grid's S is its own")
    if family == "frozen":
        layout, terrains, actions = _frozen_lake(env)
    else:
        layout, terrains, actions = _cliff_walking(env)
    source = {"gym": env_id, "kwargs": _kwargs(env), "actions": list(actions)}
    name = env_id.split("-")[0].lower()
    if family == "frozen":
        name += f"-{env.nrow}x{env.ncol}"
    return World(
        tuple(layout),
        gamma=gamma,
        terrains=terrains,
        source=json.dumps(source, sort_keys=True),
        name=name,
    )


def _side_moves(slippery: bool, success: float, fail: float) -> dict:
    """Moves relative to the action: Gymnasium's slips go to the two perpendicular sides."""
    return {"forward": success, "left": fail, "right": fail} if slippery else {"forward": 1.0}


def _moves_table(rel: dict):
    from orl_cli.world.terrains import parse_moves

    return parse_moves({"moves": rel}, "gym")


def _frozen_lake(env):
    desc = [bytes(row).decode() for row in env.desc]
    spec = _kwargs(env)
    slippery = bool(spec.get("is_slippery", True))
    success = float(spec.get("success_rate", 1.0 / 3.0))
    fail = (1.0 - success) / 2.0
    goal_r, hole_r, frozen_r = (float(x) for x in spec.get("reward_schedule", (1, 0, 0)))
    moves = _moves_table(_side_moves(slippery, success, fail))
    terrains = (
        Terrain("frozen", "F", reward=frozen_r, moves=moves, colour="#dff1fb"),
        Terrain("start", "S", reward=frozen_r, moves=moves, start=True, colour="#8fd18f"),
        Terrain("hole", "H", terminal=True, reward=hole_r, colour="#27408b"),
        Terrain("goal", "G", terminal=True, reward=goal_r, colour="#f3d36b"),
    )
    return desc, terrains, FROZEN_ACTIONS


def _cliff_walking(env):
    height, width = env.shape
    cliff = np.asarray(env._cliff)
    rows = []
    for r in range(height):
        row = "".join("C" if cliff[r, c] else "." for c in range(width))
        rows.append(row)
    start = np.unravel_index(env.start_state_index, env.shape)
    goal = (height - 1, width - 1)  # Gymnasium's terminal_state
    for (r, c), ch in ((start, "S"), (goal, "G")):
        rows[r] = rows[r][:c] + ch + rows[r][c + 1 :]
    slippery = bool(getattr(env, "is_slippery", False))
    moves = _moves_table(_side_moves(slippery, 1 / 3, 1 / 3))
    terrains = (
        Terrain("floor", ".", reward=-1.0, moves=moves, colour="#eeeeee"),
        Terrain("start", "S", reward=-1.0, moves=moves, start=True, colour="#8fd18f"),
        Terrain("cliff", "C", reward=-100.0, teleport="S", colour="#8b2323"),
        Terrain("goal", "G", terminal=True, reward=-1.0, colour="#f3d36b"),
    )
    return rows, terrains, CLIFF_ACTIONS


def taxi_world(env, env_id: str, gamma: float, start: int | None = None):
    """Taxi as a ``TabularWorld``: outcome classes from its decoded state (the taxi's move,
    the passenger's pickup or dropoff), the environment's own ``P`` as the truth."""

    def what_happens(s: int, s2: int):
        r, c, p, _ = env.decode(s)
        r2, c2, p2, _ = env.decode(s2)
        passenger = "same" if p == p2 else ("in" if p2 == 4 else "out")
        return (r2 - r, c2 - c, passenger)

    def label(key) -> str:
        dr, dc, passenger = key
        move = {(0, 0): "stay", (1, 0): "south", (-1, 0): "north", (0, 1): "east"}
        label = move.get((dr, dc), "west" if (dr, dc) == (0, -1) else f"move{dr:+d}{dc:+d}")
        return label if passenger == "same" else f"{label}, passenger {passenger}"

    from .tabular import world_from_p

    return world_from_p(
        env.P,
        env.initial_state_distrib,
        what_happens,
        label,
        gamma=gamma,
        start=start,
        action_names=TAXI_ACTIONS,
        observe=lambda s: int(env.decode(s)[2] == 4),  # 1: the passenger is in the taxi
        name=env_id.split("-")[0].lower(),
        source={"gym": env_id, "kwargs": _kwargs(env), "actions": list(range(6))},
    )


def gym_source(world: World) -> dict:
    """The Gymnasium provenance of an imported world, or a one-line OrlError."""
    src = json.loads(world.source) if world.source else {}
    if "gym" not in src:
        raise OrlError("this world was not imported from Gymnasium ('orl gym import')")
    return src


def collect(
    world: World, n: int, seed, policy: str = "uniform", epsilon: float = 0.1, on_progress=None
):
    """n transitions from the imported world's own environment. ``uniform`` (the paper's
    collection): the environment is put in a uniformly drawn learnable pair's state and
    stepped. ``random-walk`` / ``epsilon-greedy`` (``datasets.collect``): episodes from the
    environment's own ``reset``, a uniformly random action, or the true model's optimal one
    with probability 1 - epsilon, reset at an end or after 1000 steps.

    Returns (states, actions, next_states, rewards) in orl's state and action ids.
    ``on_progress(done)`` is called every PROGRESS_EVERY transitions and at the end (a step
    of Gymnasium's is ~10 us of Python: 10^7 transitions take minutes).
    """
    from orl_cli.datasets.collect import check_collect

    check_collect(policy, epsilon)
    src = gym_source(world)
    if "slip" in src:
        raise OrlError(
            f"{src['gym']}: MiniGrid's slip is orl's, not the environment's: import it "
            "(orl gym import) and sample it with orl data --world"
        )
    env, _ = make_env(src["gym"], **src["kwargs"])
    gym_action = np.asarray(src["actions"])
    rng = np.random.default_rng(seed)
    env.reset(seed=int(rng.integers(2**31)))
    if not hasattr(env, "s"):
        raise OrlError(f"{src['gym']} does not expose its state (env.unwrapped.s)")
    if policy != "uniform":
        return _episodes(world, env, gym_action, n, rng, policy, float(epsilon), on_progress)
    pair = rng.integers(0, world.n_learnable * world.n_actions, size=n)
    li, a = np.divmod(pair, world.n_actions)
    states = world.learnable_states[li]
    nxt, rew = np.empty(n, dtype=np.int64), np.empty(n)
    for i in range(n):
        env.s = int(states[i])
        s2, r, *_ = env.step(int(gym_action[a[i]]))
        nxt[i], rew[i] = s2, r
        if on_progress is not None and i % PROGRESS_EVERY == PROGRESS_EVERY - 1:
            on_progress(i + 1)
    if on_progress is not None:
        on_progress(n)
    return states, a, nxt, rew


def _episodes(world, env, gym_action, n, rng, policy, epsilon, on_progress):
    """Episodic collection from the environment's own reset (see ``collect``), acting by
    ``datasets.collect.behaviour`` as orl's own episodes do."""
    from orl_cli.datasets.collect import behaviour
    from orl_cli.world.environment import MAX_EPISODE_STEPS

    act = behaviour(world, policy, epsilon, rng)
    s_, a_, s2_ = (np.empty(n, dtype=np.int64) for _ in range(3))
    r_ = np.empty(n)
    state, steps = int(env.reset(seed=int(rng.integers(2**31)))[0]), 0
    for t in range(n):
        a = act(int(world.learnable_index[state]))
        s2, r, terminated, truncated, _ = env.step(int(gym_action[a]))
        s_[t], a_[t], s2_[t], r_[t] = state, a, s2, r
        state, steps = int(s2), steps + 1
        if terminated or truncated or steps >= MAX_EPISODE_STEPS:
            state, steps = int(env.reset(seed=int(rng.integers(2**31)))[0]), 0
        if on_progress is not None and t % PROGRESS_EVERY == PROGRESS_EVERY - 1:
            on_progress(t + 1)
    if on_progress is not None:
        on_progress(n)
    return s_, a_, s2_, r_


def gym_dataset(
    env_id: str,
    n: int,
    seed: int,
    obs_dim: int = 2,
    obs_kind: str = "gaussian",
    gamma: float = 0.99,
    regions=None,
    policy: str = "uniform",
    epsilon: float = 0.1,
    on_progress=None,
    **kwargs,
):
    """A dataset collected from a Gymnasium environment: its imported world, n transitions
    with their rewards from the environment itself, and the regions' observations (seeded:
    observations and transitions from independent streams, as ``sample_dataset``, which
    ``regions`` takes as well). Its memory is checked before anything is drawn;
    ``on_progress``: as ``collect``'s."""
    from orl_cli.datasets.dataset import Dataset, draw_observations, region_map
    from orl_cli.utils.limits import check_dataset

    world = world_from_gym(env_id, gamma=gamma, **kwargs)
    ss = np.random.SeedSequence(seed)
    obs_seed, trans_seed = ss.spawn(2)
    regions = region_map(world, regions, ss)
    check_dataset(n, regions.n_regions, obs_dim)  # before any array is drawn
    obs = draw_observations(world, regions, obs_dim, obs_kind, np.random.default_rng(obs_seed))
    s, a, s2, r = collect(world, n, trans_seed, policy, epsilon, on_progress)
    return Dataset(world, s, a, s2, obs, regions, r)
