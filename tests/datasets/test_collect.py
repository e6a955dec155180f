"""The environment (true dynamics stepped in episodes) and the offline collection policies."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ok, run
from scipy import stats

from orl_cli.datasets.collect import collect_transitions, collector
from orl_cli.datasets.dataset import load_dataset, sample_dataset, sample_transitions
from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_task
from orl_cli.planning.solve import plan, sparse_model
from orl_cli.world.environment import Environment

RIGHT, UP = 3, 0


# --- the environment ------------------------------------------------------------------------
def test_outcomes_follow_the_true_probabilities(default_world):
    w = default_world
    env = Environment(w, seed=3)
    slip = int(np.flatnonzero(w.slippery[w.learnable_states])[0])
    for state, fail in ((env.start, w.fail_normal), (slip, w.fail_slippery)):
        draws = np.array([env.outcome(state, RIGHT) for _ in range(4000)])
        assert set(np.unique(draws)) <= {4, 5}  # stay or move right, nothing else
        stays = int((draws == 4).sum())
        assert stats.binomtest(stays, 4000, fail).pvalue > 1e-4


def test_common_random_numbers_per_pair(default_world):
    """The k-th try of a pair gets the same outcome whatever else was tried in between."""
    a, b = Environment(default_world, seed=9), Environment(default_world, seed=9)
    first = [a.outcome(5, RIGHT) for _ in range(600)]  # crosses a block boundary (256)
    mixed = []
    for _ in range(600):
        b.outcome(7, UP)
        mixed.append(b.outcome(5, RIGHT))
    assert first == mixed
    other = Environment(default_world, seed=10)
    assert [other.outcome(5, RIGHT) for _ in range(600)] != first


def test_corridor_episodes_and_discounted_return(corridor_world):
    """#S.G#: two rights reach G (+1); the return is gamma^(k-1) for an episode of k steps."""
    w = corridor_world
    env = Environment(w, seed=0)
    lengths, ret = [], 0.0
    k = 0
    while len(lengths) < 50:
        step = env.step(RIGHT)
        k += 1
        if step.ended:
            assert step.reward == 1.0 and step.outcome == 5
            assert env.state == env.start
            ret += w.gamma ** (k - 1)
            lengths.append(k)
            k = 0
        else:
            assert step.reward == 0.0
    assert env.episodes == 50 and env.steps == sum(lengths)
    assert min(lengths) >= 2
    assert env.discounted_return == pytest.approx(ret)


def test_episode_step_cap(corridor_world):
    env = Environment(corridor_world, seed=0, max_episode_steps=3)
    lengths, k = [], 0
    for _ in range(60):  # right, left, right, ...: between S and '.', never terminal
        step = env.step(RIGHT if env.state == env.start else 2)
        k += 1
        if step.ended:
            assert step.reward == 0.0  # ended by the cap, not by an edge or the goal
            lengths.append(k)
            k = 0
    assert set(lengths) == {3} and env.episodes == 20
    env = Environment(corridor_world, seed=0, max_episode_steps=1)
    steps = [env.step(RIGHT) for _ in range(10)]
    assert all(s.ended for s in steps) and all(s.state == env.start for s in steps)
    with pytest.raises(OrlError, match="max_episode_steps"):
        Environment(corridor_world, max_episode_steps=0)


# --- collection policies --------------------------------------------------------------------
def test_uniform_is_the_papers_sampler_bit_for_bit(default_world):
    a = sample_transitions(default_world, 300, np.random.default_rng(4))
    b = collect_transitions(default_world, 300, np.random.default_rng(4), "uniform")
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    d1 = sample_dataset(default_world, 200, 5)
    d2 = sample_dataset(default_world, 200, 5, transitions=collector("uniform"))
    np.testing.assert_array_equal(d1.next_states, d2.next_states)
    np.testing.assert_array_equal(d1.states, d2.states)


def _episodes_chain(world, s, s2):
    """Every transition starts where the last one ended, or at S after an episode's end."""
    term = world.terminal[s2]
    assert s[0] == world.start
    for t in range(1, len(s)):
        assert s[t] == (world.start if term[t - 1] else s2[t - 1])


@pytest.mark.parametrize("policy", ["random-walk", "epsilon-greedy"])
def test_episodic_policies_walk_from_s(default_world, policy):
    s, a, s2 = collect_transitions(default_world, 800, np.random.default_rng(2), policy)
    _episodes_chain(default_world, s, s2)
    again = collect_transitions(default_world, 800, np.random.default_rng(2), policy)
    np.testing.assert_array_equal(again[2], s2)
    assert (default_world.outcome_of(s, s2) >= 0).all()


def test_random_walk_actions_are_uniform(default_world):
    _, a, _ = collect_transitions(default_world, 4000, np.random.default_rng(1), "random-walk")
    assert stats.chisquare(np.bincount(a, minlength=4)).pvalue > 1e-4


def test_epsilon_greedy_follows_the_optimal_policy(default_world):
    w = default_world
    expert = plan(sparse_model(w, w.true_outcome_probs))
    s, a, _ = collect_transitions(w, 500, np.random.default_rng(0), "epsilon-greedy", 0.0)
    np.testing.assert_array_equal(a, expert[w.learnable_index[s]])
    s, a, _ = collect_transitions(w, 2000, np.random.default_rng(0), "epsilon-greedy", 0.5)
    agree = np.mean(a == expert[w.learnable_index[s]])
    assert 0.55 < agree < 0.75  # 0.5 + 0.5 / 4 = 0.625 on average


def test_skewed_data_covers_fewer_pairs_than_uniform(default_world):
    w = default_world
    uni, _, _ = collect_transitions(w, 300, np.random.default_rng(0))
    walk, _, _ = collect_transitions(w, 300, np.random.default_rng(0), "random-walk")
    assert len(np.unique(walk)) < len(np.unique(uni))


def test_collection_errors(default_world):
    with pytest.raises(OrlError, match="unknown collection policy 'sweep'"):
        collector("sweep")
    with pytest.raises(OrlError, match="not a probability"):
        collector("epsilon-greedy", 1.5)
    with pytest.raises(OrlError, match="non-negative"):
        collect_transitions(default_world, -1, np.random.default_rng(0), "random-walk")


def test_episode_cap_reaches_the_collection(small_world):
    s, _, _ = collect_transitions(small_world, 60, np.random.default_rng(0), "random-walk", 0.1, 1)
    assert (s == small_world.start).all()  # every episode is one step long


# --- CLI and specs --------------------------------------------------------------------------
def test_cli_data_collect(tmp_path):
    res = ok("data", "--out", tmp_path / "d", "-n", 50, "--collect", "random-walk")
    assert "by random-walk" in res.stderr
    ds = load_dataset(tmp_path / "d")
    assert ds.n == 50 and ds.states[0] == ds.world.start
    res = run("data", "--out", tmp_path / "e", "--collect", "greedy")
    assert res.exit_code == 2 and res.stderr.startswith("error: unknown collection policy")
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "e").exists()


SPEC = """
name = "walk"
obs_dims = [2]
ns = [40]
runs = 1
methods = ["Comp(1)"]
base_seed = 3
"""


def test_spec_collect_key(tmp_path):
    plain, walk, uni = tmp_path / "p.toml", tmp_path / "w.toml", tmp_path / "u.toml"
    plain.write_text(SPEC)
    walk.write_text(SPEC + 'collect = "random-walk"\n')
    uni.write_text(SPEC + 'collect = "uniform"\ncollect_epsilon = 0.3\n')
    p, w, u = load_spec(plain), load_spec(walk), load_spec(uni)
    assert p.collect == "uniform" and w.collect == "random-walk"
    assert p.fingerprint == u.fingerprint != w.fingerprint  # uniform: epsilon is not used
    rows_p, rows_w = run_task(p, (2, 40, 0)), run_task(w, (2, 40, 0))
    assert rows_p[0]["kl"] != rows_w[0]["kl"]
    assert run_task(w, (2, 40, 0))[0]["kl"] == rows_w[0]["kl"]
    bad = tmp_path / "b.toml"
    bad.write_text(SPEC + 'collect = "spiral"\n')
    with pytest.raises(OrlError, match="'collect': unknown collection policy 'spiral'"):
        load_spec(bad)


@pytest.mark.parametrize("name", ["terrains-3.toml", "frozenlake-8x8.toml"])
def test_episodic_collection_on_terrain_worlds(name):
    from orl_cli.utils.resources import data_path
    from orl_cli.world.files import load_world

    w = load_world(data_path("worlds", name))
    s, a, s2 = collect_transitions(w, 500, np.random.default_rng(0), "epsilon-greedy", 0.3)
    assert s[0] == w.start and (w.learnable_index[s] >= 0).all()
    li = w.learnable_index[s]
    # every next state is one of the pair's possible outcomes under the true model
    possible = w.true_outcome_probs[li, a] > 0
    hit = w.outcome_next_state[li] == s2[:, None]
    assert (possible & hit).any(axis=1).all()
    ended = w.outcome_terminal[li][np.arange(len(s)), np.argmax(possible & hit, axis=1)]
    assert (s[1:][ended[:-1]] == w.start).all()  # back to S after every terminal outcome
