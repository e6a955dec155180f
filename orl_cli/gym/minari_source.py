"""Minari datasets as orl datasets (``orl data --from-minari DATASET``).

A Minari dataset (a local one: its id under ``MINARI_DATASETS_PATH``, or its directory) of
an environment orl imports (FrozenLake, CliffWalking, Taxi) becomes a dataset of that world:
every episode's steps are transitions (observation t, action t, observation t+1, reward t), and
the environment's ``P``, recorded in the dataset's env spec, is the true model.

Actions: Minari stores Gymnasium's action ids; orl's grid worlds order theirs (up, down,
left, right), so ``actions="gym"`` (the default) translates them by the world's recorded
Gymnasium action of each of orl's. The order is checked against the truth: where the data is
impossible under the order given and possible under the other, the error says which to use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError

ACTION_ORDERS = ("gym", "orl")


def _load(dataset: str | Path):
    try:
        import minari
    except ImportError:
        raise OrlError("--from-minari needs minari: pip install 'orl[minari]'") from None
    path = Path(dataset)
    try:
        if (path / "data").is_dir():
            return minari.MinariDataset(path / "data")
        return minari.load_dataset(str(dataset))
    except (FileNotFoundError, ValueError, KeyError, OSError) as exc:
        raise OrlError(
            f"cannot load the Minari dataset {str(dataset)!r} ({exc}): give a local dataset's "
            "id (minari list local) or its directory"
        ) from None


def minari_transitions(ds) -> tuple[np.ndarray, ...]:
    """(states, gym actions, next states, rewards) of every episode's steps."""
    parts = []
    for ep in ds.iterate_episodes():
        obs, act = np.asarray(ep.observations), np.asarray(ep.actions)
        if obs.ndim != 1 or act.ndim != 1 or not np.issubdtype(obs.dtype, np.integer):
            raise OrlError(
                "the Minari dataset's observations or actions are not single integers: orl "
                "reads datasets of discrete environments (FrozenLake, CliffWalking, Taxi)"
            )
        parts.append((obs[:-1], act, obs[1:], np.asarray(ep.rewards, dtype=float)))
    if not parts:
        raise OrlError("the Minari dataset has no episodes")
    return tuple(np.concatenate(col) for col in zip(*parts, strict=True))


def _impossible(world, s, a, s2) -> float:
    """Fraction of transitions the world's true model gives probability 0 (or cannot map)."""
    k = world.outcome_of(s, s2)  # -1 where s is not learnable or s2 cannot follow it
    ok = (k >= 0) & (a >= 0) & (a < world.n_actions)
    p = np.zeros(len(s))
    li = world.learnable_index[s[ok]]
    p[ok] = world.true_outcome_probs[li, a[ok], k[ok]]
    return float(np.mean(p <= 0))


def _orl_actions(world, gym_actions: np.ndarray, order: str) -> np.ndarray:
    from .importer import gym_source

    if order not in ACTION_ORDERS:
        raise OrlError(f"--actions {order!r}: use gym (Minari's own ids) or orl")
    if order == "orl":
        return gym_actions.astype(np.int64)
    gym_of = gym_source(world)["actions"]  # the Gymnasium id of each of orl's actions
    to_orl = np.full(max(gym_of) + 1, -1, dtype=np.int64)
    to_orl[gym_of] = np.arange(len(gym_of))
    bad = (gym_actions < 0) | (gym_actions >= len(to_orl))
    if bad.any():
        raise OrlError(f"the Minari dataset has action {gym_actions[bad][0]}: not the world's")
    return to_orl[gym_actions]


def minari_dataset(
    dataset: str | Path,
    obs_dim: int = 2,
    obs_kind: str = "gaussian",
    seed: int = 0,
    gamma: float = 0.99,
    regions=None,
    actions: str = "gym",
):
    """An orl ``Dataset`` of a local Minari dataset (module docstring): its environment's
    world, its transitions and rewards, and the regions' observations drawn from ``seed``."""
    from orl_cli.datasets.dataset import Dataset, draw_observations, region_map

    from .importer import world_from_gym

    ds = _load(dataset)
    spec = ds.spec.env_spec
    if spec is None:
        raise OrlError("the Minari dataset names no environment: read its steps with --from-csv")
    kwargs = {k: v for k, v in dict(spec.kwargs or {}).items() if k != "render_mode"}
    world = world_from_gym(spec.id, gamma=gamma, **kwargs)
    s, ga, s2, r = minari_transitions(ds)
    a = _orl_actions(world, ga, actions)
    wrong = _impossible(world, s, a, s2)
    if wrong > 0:
        other = "orl" if actions == "gym" else "gym"
        flipped = _impossible(world, s, _orl_actions(world, ga, other), s2)
        hint = (
            f": the actions are in {other}'s order, give --actions {other}" if not flipped else ""
        )
        raise OrlError(
            f"{wrong:.1%} of the Minari dataset's transitions are impossible in {spec.id} with "
            f"--actions {actions}{hint or ': is it a dataset of this environment?'}"
        )
    ss = np.random.SeedSequence(seed)
    obs_seed, _ = ss.spawn(2)
    regions = region_map(world, regions, ss)
    obs = draw_observations(world, regions, obs_dim, obs_kind, np.random.default_rng(obs_seed))
    return Dataset(world, s.astype(np.int64), a, s2.astype(np.int64), obs, regions, r)
