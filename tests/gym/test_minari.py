"""orl data --from-minari: a local Minari dataset of FrozenLake (Gymnasium's action ids)
becomes an orl dataset whose every transition is an episode step, its actions translated to
orl's order; the wrong order is refused with the right one named."""

from __future__ import annotations

import json

import numpy as np
import pytest

minari = pytest.importorskip("minari")
gym = pytest.importorskip("gymnasium")

from helpers import ok, run  # noqa: E402

from orl_cli.datasets.dataset import load_dataset  # noqa: E402
from orl_cli.gym.importer import FROZEN_ACTIONS, world_from_gym  # noqa: E402

DATASET = "frozenlake/random-v0"


@pytest.fixture
def steps(tmp_path, monkeypatch):
    """A Minari dataset of 150 random episodes on the slippery 4x4 lake, and its steps."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    env = gym.make("FrozenLake-v1", map_name="4x4")
    env.action_space.seed(0)
    buffers, rows = [], []
    for ep in range(150):
        o, _ = env.reset(seed=ep)
        obs, acts, rews, terms, truncs = [o], [], [], [], []
        done = False
        while not done:
            a = int(env.action_space.sample())
            o2, r, term, trunc, _ = env.step(a)
            rows.append((o, a, o2, r))
            obs.append(o2), acts.append(a), rews.append(r), terms.append(term), truncs.append(trunc)
            o, done = o2, term or trunc
        buffers.append(EpisodeBuffer(ep, None, None, obs, acts, rews, terms, truncs, infos={}))
    with pytest.warns(UserWarning):
        minari.create_dataset_from_buffers(
            DATASET,
            buffers,
            env=env,
            algorithm_name="random",
            description="orl test",
            data_format="arrow",
        )
    return np.array(rows)


def test_minari_episodes_become_transitions(tmp_path, steps):
    d = tmp_path / "d"
    ok("data", "--from-minari", DATASET, "--seed", "3", "--out", d)
    ds = load_dataset(d)
    assert ds.world.fingerprint == world_from_gym("FrozenLake-v1", map_name="4x4").fingerprint
    assert ds.n == len(steps)
    np.testing.assert_array_equal(ds.states, steps[:, 0])
    np.testing.assert_array_equal(np.asarray(FROZEN_ACTIONS)[ds.actions], steps[:, 1])
    np.testing.assert_array_equal(ds.next_states, steps[:, 2])
    np.testing.assert_array_equal(ds.rewards, steps[:, 3])
    again = tmp_path / "again"
    ok("data", "--from-minari", tmp_path / "minari" / DATASET, "--seed", "3", "--out", again)
    np.testing.assert_array_equal(load_dataset(again).observations, ds.observations)
    rows = json.loads(ok("compare", d, "-m", "Comp(1)", "--json").stdout)["methods"]
    assert 0 < rows[0]["kl"] < 1.0  # the truth is the environment's P: nothing impossible


def test_the_wrong_action_order_is_refused(tmp_path, steps):
    res = run("data", "--from-minari", DATASET, "--actions", "orl", "--out", tmp_path / "d")
    assert res.exit_code == 2 and "give --actions gym" in res.stderr, res.output
    res = run("data", "--from-minari", DATASET, "--obs-std", "1", "--out", tmp_path / "d")
    assert res.exit_code == 2 and "--obs-std" in res.stderr
    res = run("data", "--from-minari", "nope/none-v0", "--out", tmp_path / "d")
    assert res.exit_code == 2 and "cannot load the Minari dataset" in res.stderr
    assert not (tmp_path / "d").exists()
