"""orl_cli.gym.env.GridEnv: Gymnasium's checker, registration as orl/Grid-v0, the world's true
transition probabilities and rewards when stepped over many seeds, observations in info,
rendering, and the one-line error without Gymnasium."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import chi2

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from orl_cli.datasets.dataset import sample_dataset, save_dataset  # noqa: E402
from orl_cli.errors import OrlError  # noqa: E402
from orl_cli.gym.env import ENV_ID, GridEnv  # noqa: E402
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES  # noqa: E402
from orl_cli.world.worlds import World  # noqa: E402


@pytest.mark.parametrize("render_mode", [None, "ansi", "rgb_array"])
@pytest.mark.parametrize("name", ["small_world", "terrain_world"])
def test_passes_gymnasiums_env_checker(request, name, render_mode):
    world = request.getfixturevalue(name)
    env = gymnasium.make(ENV_ID, world=world, render_mode=render_mode)
    check_env(env.unwrapped)  # made by gymnasium.make: also checks every render mode


def test_registered_id_and_module_prefix(default_world):
    env = gymnasium.make(ENV_ID)
    assert env.unwrapped.world == default_world  # the paper's world when none is given
    assert env.unwrapped.observation_space == gymnasium.spaces.Discrete(default_world.n_states)
    assert env.unwrapped.action_space == gymnasium.spaces.Discrete(4)
    # the form that imports orl_cli.gym itself
    env = gymnasium.make("orl_cli.gym.env:orl/Grid-v0", world=World(("#####", "#S.G#", "#####")))
    assert env.reset(seed=0)[0] == 6


def test_world_from_a_path(tmp_path, small_world):
    layout = tmp_path / "w.txt"
    layout.write_text("\n".join(small_world.layout) + "\n")
    ds_dir = save_dataset(sample_dataset(small_world, 5, seed=0), tmp_path / "ds")
    for source in (layout, str(layout), ds_dir, ds_dir / "world.json"):
        assert GridEnv(source).world == small_world
    with pytest.raises(OrlError, match="world must be a World or a path"):
        GridEnv(world=3)


@pytest.mark.parametrize("name", ["small_world", "terrain_world"])
def test_stepping_reproduces_the_true_model(request, name):
    """Counts of the 9 outcomes of every pair over many seeds: chi-square against the truth;
    every next state, reward and episode end is the world's (walls, slides and teleports in
    the terrain world)."""
    w = request.getfixturevalue(name)
    env = GridEnv(w)
    counts = np.zeros((w.n_learnable, N_ACTIONS, N_OUTCOMES))
    for seed in range(40):
        env.reset(seed=seed)
        for li, s in enumerate(w.learnable_states):
            for a in range(N_ACTIONS):
                for _ in range(10):
                    env.reset(options={"state": int(s)})
                    nxt, reward, terminated, truncated, info = env.step(a)
                    o = info["outcome"]
                    counts[li, a, o] += 1
                    assert nxt == w.outcome_next_state[li, o]
                    assert reward == w.outcome_rewards[li, a, o]
                    assert terminated == w.outcome_terminal[li, o] and not truncated
                    assert info["prob"] == w.true_outcome_probs[li, a, o]
    p = w.true_outcome_probs
    assert (counts[p == 0] == 0).all()
    expected = counts.sum(axis=2, keepdims=True) * p
    stat = ((counts - expected)[p > 0] ** 2 / expected[p > 0]).sum()
    dof = int(((p > 0).sum(axis=2) - 1).sum())
    assert chi2.sf(stat, dof) > 1e-3, (stat, dof)


def test_an_episode_from_s_ends_on_a_terminal(default_world):
    env = GridEnv(default_world)
    obs, info = env.reset(seed=1)
    assert obs == default_world.start and info["prob"] == 1.0
    rewards, done = [], False
    while not done:
        obs, reward, done, truncated, info = env.step(0)  # up until the edge
        rewards.append(reward)
    assert default_world.terminal[obs] and rewards[-1] == -1.0 and sum(rewards) == -1.0
    assert info["region"] == -1 and info["observation"] is None
    with pytest.raises(OrlError, match="the episode has ended: call reset"):
        env.step(0)


def test_observations_are_those_of_an_orl_dataset_of_the_same_seed(default_world):
    env = GridEnv(default_world, obs_dim=10)
    _, info = env.reset(seed=7)
    ds = sample_dataset(default_world, 50, seed=7, obs_dim=10)
    region = ds.regions.region[default_world.learnable_index[default_world.start], 0]
    assert info["region"] == region
    np.testing.assert_array_equal(info["observation"], ds.observations[region])
    np.testing.assert_array_equal(env.unwrapped.observations, ds.observations)
    before = env.observations
    env.reset()  # no new seed: the same vectors
    np.testing.assert_array_equal(env.observations, before)
    env.reset(seed=8)
    assert not np.allclose(env.observations, before)


def test_truncation_after_max_episode_steps(corridor_world):
    stuck = World(corridor_world.layout, fail_normal=1.0)  # every move fails: never ends
    for env in (
        GridEnv(stuck, max_episode_steps=3),
        gymnasium.make(ENV_ID, world=stuck, max_episode_steps=3),  # gymnasium's TimeLimit
    ):
        env.reset(seed=0)
        ends = [env.step(3)[2:4] for _ in range(3)]
        assert ends == [(False, False), (False, False), (False, True)]
    env = GridEnv(stuck)  # no limit: never truncated
    env.reset(seed=0)
    assert not any(any(env.step(3)[2:4]) for _ in range(100))


def test_render_modes(small_world):
    env = GridEnv(small_world, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    rows = text.splitlines()
    assert len(rows) == small_world.height and "[S]" in rows[3]
    assert [r.replace("[", " ").replace("]", " ")[1::3] for r in rows] == list(small_world.layout)
    env = GridEnv(small_world, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (5 * 16, 6 * 16, 3) and image.dtype == np.uint8
    r, c = divmod(small_world.start, small_world.width)
    assert tuple(image[r * 16 + 8, c * 16 + 8]) == (220, 20, 60)  # the agent
    assert tuple(image[8, 8]) == (90, 90, 90)  # an edge cell
    assert GridEnv(small_world).render() is None


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"render_mode": "human"}, "render_mode 'human'"),
        ({"max_episode_steps": 0}, "max_episode_steps = 0"),
        ({"obs_kind": "fuzzy"}, "unknown observation kind 'fuzzy'"),
    ],
)
def test_bad_arguments(small_world, kwargs, message):
    with pytest.raises(OrlError, match=message):
        GridEnv(small_world, **kwargs)


def test_bad_steps_and_start_states(small_world):
    env = GridEnv(small_world)
    with pytest.raises(OrlError, match="call reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(OrlError, match="action 4 is not one of 0..3"):
        env.step(4)
    with pytest.raises(OrlError, match="is not a learnable"):
        env.reset(options={"state": 0})  # an edge cell


def test_without_gymnasium_the_import_says_how_to_install():
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "try:\n    import orl_cli.gym.env\n"
        "except Exception as e:\n    print(type(e).__name__, str(e))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "OrlError orl_cli.gym.env needs Gymnasium: pip install 'orl[gym]'"
    assert res.stderr == ""


def test_registered_env_has_a_step_limit():
    """An agent that never reaches an end is truncated, as in Gymnasium's own grid worlds."""
    from orl_cli.world.environment import MAX_EPISODE_STEPS

    world = World(("#####", "#S..#", "#...#", "#..G#", "#####"), fail_normal=0.0)
    env = gymnasium.make(ENV_ID, world=world)
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS
    env.reset(seed=0)
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):  # down, up, down, ...: between S and the cell below
        _, _, terminated, truncated, _ = env.step(0 if steps % 2 else 1)
        steps += 1
    assert truncated and not terminated and steps == MAX_EPISODE_STEPS


def test_an_estimated_model_as_the_environment(tmp_path):
    """GridEnv(model=...): any agent trains on an estimated model (a file of orl fit, or an
    array), with the world's rewards and ends."""
    from helpers import ok

    from orl_cli.datasets.modelfile import read_model

    world = World(("#####", "#S..#", "#...#", "#..G#", "#####"))
    d = save_dataset(sample_dataset(world, 60, seed=0), tmp_path / "d")
    ok("fit", d, "-m", "Comp(1)", "--out", d / "m.parquet")
    env = GridEnv(world, model=d / "m.parquet")
    np.testing.assert_array_equal(env.probs, read_model(d / "m.parquet", world)[0])
    sure = np.zeros((world.n_learnable, N_ACTIONS, N_OUTCOMES))
    sure[:, :, 7] = 1.0  # every action moves down (+1, 0), whatever the world says
    env = GridEnv(world, model=sure)
    s, _ = env.reset(seed=0)
    s2, *_ = env.step(0)  # "up", but this model always moves down
    assert s2 == s + world.width
    with pytest.raises(OrlError, match="shape"):
        GridEnv(world, model=sure[:, :2])
