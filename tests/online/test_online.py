"""The online agent (orl_cli/online.py) and its exploration strategies (orl_cli/exploration.py)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from orl_cli.errors import OrlError
from orl_cli.labels import TRUE_MODEL
from orl_cli.online.agent import AgentConfig, run_agent, steps_to_within
from orl_cli.online.exploration import (
    STRATEGIES,
    EpsilonSchedule,
    optimistic_model,
    posterior_sample,
    value_bound,
)
from orl_cli.planning.metrics import optimal_value
from orl_cli.planning.solve import q_values, sparse_model
from orl_cli.world.worlds import World

UP, DOWN, LEFT, RIGHT = range(4)
LONG_CORRIDOR = ("########", "#S....G#", "########")


def _run(world, seed=0, **kw):
    return run_agent(world, AgentConfig(**kw), seed=seed)


# --- the true model plugged in --------------------------------------------------------------
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_true_model_is_optimal_from_the_first_checkpoint(default_world, strategy):
    run = _run(default_world, method="true", strategy=strategy, steps=300, checkpoint_every=50)
    opt = optimal_value(default_world)
    assert run.method == TRUE_MODEL and run.optimal_value == pytest.approx(opt, abs=1e-12)
    assert [c.step for c in run.checkpoints] == list(range(0, 301, 50))
    for c in run.checkpoints:
        assert c.value == pytest.approx(opt, abs=1e-12) and c.kl == 0.0 and c.regret == 0.0
    s = run.summary()
    assert s["steps_to_1pct"] == s["steps_to_5pct"] == 0 and s["regret"] == 0.0


def test_greedy_on_the_true_model_always_takes_the_optimal_action(default_world):
    run = _run(default_world, method="true", strategy="greedy", steps=400)
    true = sparse_model(default_world, default_world.true_outcome_probs)
    from orl_cli.planning.solve import plan

    np.testing.assert_array_equal(run.actions, plan(true)[run.states])
    assert run.checkpoints[-1].episodes > 5  # it reaches G over and over


# --- every strategy on a corridor whose answer is known by hand -----------------------------
def test_optimistic_tries_the_unknown_actions_in_index_order(corridor_world):
    """#S.G#, every pair unknown (m = 1) promises the bound 1: from S the agent tries up, down,
    left (edges, or a failed move: it stays at S) and then right, once each, in that order."""
    run = _run(
        corridor_world, method="Single task", strategy="optimistic", steps=200, refit_every=1,
        checkpoint_every=10, known_count=1,
    )  # fmt: skip
    assert run.actions[:4].tolist() == [UP, DOWN, LEFT, RIGHT]
    assert (run.states[:4] == 0).all()  # S is learnable state 0
    tried = np.zeros((2, 4), int)
    np.add.at(tried, (run.states, run.actions), 1)
    assert (tried >= 1).all()  # every pair explored
    assert run.checkpoints[-1].value == pytest.approx(optimal_value(corridor_world))


def test_greedy_follows_the_tie_rule_and_does_not_explore(corridor_world):
    """With no data every action has the same (prior) value: greedy takes 'up', the lowest
    index, episode after episode, until a refit shows it what 'up' does."""
    run = _run(corridor_world, method="Single task", strategy="greedy", steps=30, refit_every=1000)
    assert (run.actions == UP).all()


def test_posterior_sampling_draws_a_new_model_every_episode(corridor_world):
    """Without data (no refit) each episode acts on a fresh draw from the Dirichlet prior, so
    first actions vary, unlike greedy's."""
    run = _run(
        corridor_world, method="Single task", strategy="posterior-sampling", steps=300,
        refit_every=1000,
    )  # fmt: skip
    firsts = run.actions[np.r_[0, np.flatnonzero(run.ended[:-1]) + 1]]
    assert len(set(firsts.tolist())) >= 3


def test_epsilon_greedy_randomises_at_the_scheduled_rate(corridor_world):
    sched = EpsilonSchedule(start=1.0, end=1.0, decay_steps=0)
    run = _run(corridor_world, method="true", strategy="epsilon-greedy", steps=4000, epsilon=sched)
    at_s = run.actions[run.states == 0]
    assert stats.chisquare(np.bincount(at_s, minlength=4)).pvalue > 1e-4
    none = EpsilonSchedule(start=0.0, end=0.0)
    run0 = _run(corridor_world, method="true", strategy="epsilon-greedy", steps=200, epsilon=none)
    assert (run0.actions == RIGHT).all()  # epsilon 0 is greedy: right, right


def test_epsilon_schedule():
    e = EpsilonSchedule(start=0.5, end=0.1, decay_steps=100)
    assert e(0) == 0.5 and e(50) == pytest.approx(0.3) and e(100) == e(10_000) == 0.1
    with pytest.raises(OrlError, match="not a probability"):
        EpsilonSchedule(start=1.5)


@pytest.mark.parametrize("strategy", ["optimistic", "posterior-sampling", "epsilon-greedy"])
def test_exploring_strategies_learn_the_corridor(corridor_world, strategy):
    run = _run(corridor_world, method="Single task", strategy=strategy, steps=600, refit_every=20)
    s = run.summary()
    assert s["final_value"] == pytest.approx(optimal_value(corridor_world))
    assert s["steps_to_1pct"] is not None and s["steps_to_1pct"] <= 600


def test_sharing_makes_unvisited_pairs_known(default_world):
    """With Comp(1) one region's samples count for all: the optimistic agent knows pairs it
    never tried; with Single task they stay unknown."""
    world = World(LONG_CORRIDOR)
    runs = {
        m: _run(world, method=m, strategy="optimistic", steps=3000, refit_every=10, seed=3)
        for m in ("Single task", "Comp(1)")
    }
    single, pooled = (runs[m].summary()["steps_to_1pct"] for m in ("Single task", "Comp(1)"))
    assert pooled is not None and single is not None and pooled < single
    eff = {m: r.checkpoints[1].effective_count for m, r in runs.items()}
    assert eff["Comp(1)"] > 4 * eff["Single task"]


# --- what is recorded -----------------------------------------------------------------------
def test_checkpoints_regret_and_episodes(default_world):
    run = _run(default_world, method="Comp(1)", strategy="optimistic", steps=1000)
    cps = run.checkpoints
    assert [c.step for c in cps] == list(range(0, 1001, 100))
    opt = run.optimal_value
    # the model changes only at refits (= checkpoints here): regret adds up by hand
    expect = np.concatenate([[0.0], np.cumsum([(opt - c.value) * 100 for c in cps[:-1]])])
    np.testing.assert_allclose([c.regret for c in cps], expect)
    assert np.all(np.diff([c.episodes for c in cps]) >= 0)
    assert [c.refits for c in cps] == list(range(11))
    assert np.isfinite(cps[0].value) and cps[0].effective_count == 0.0
    assert len(run.states) == len(run.actions) == len(run.outcomes) == 1000


def test_return_shortfall_replays_the_episodes(default_world):
    # what the acting agent pays, recomputed from its transitions: each finished episode's
    # discounted return from S (the world's outcome rewards), V* minus it, summed
    run = _run(default_world, method="Comp(CV)", strategy="optimistic", steps=1500)
    w, opt = default_world, run.optimal_value
    rewards = np.asarray(w.outcome_rewards, dtype=float)
    shortfall, ret, k, finished = 0.0, 0.0, 0, 0
    for s, a, o, end in zip(run.states, run.actions, run.outcomes, run.ended, strict=True):
        ret += w.gamma**k * rewards[s, a, o]
        k += 1
        if end:
            shortfall += opt - ret
            ret, k, finished = 0.0, 0, finished + 1
    last = run.checkpoints[-1]
    assert finished == last.episodes > 10
    assert last.return_shortfall == pytest.approx(shortfall)
    # the paper's world pays only on terminal outcomes, so the episode in progress has earned
    # nothing yet: episodes x V* - the discounted return is the shortfall at every checkpoint
    # (what orl report derives for stores written before the column)
    for c in run.checkpoints:
        assert c.episodes * opt - c.discounted_return == pytest.approx(c.return_shortfall)
    # not the greedy policy's value gap: that one stops growing once the policy is optimal
    assert last.return_shortfall != pytest.approx(last.regret)


def test_same_seed_same_run_whatever_else(default_world):
    kw = dict(method="Comp(CV)", strategy="posterior-sampling", steps=400)
    a, b = _run(default_world, 5, **kw), _run(default_world, 5, **kw)
    strip = [{k: v for k, v in vars(c).items() if not k.endswith("seconds")} for c in a.checkpoints]
    again = [{k: v for k, v in vars(c).items() if not k.endswith("seconds")} for c in b.checkpoints]
    assert strip == again
    np.testing.assert_array_equal(a.actions, b.actions)
    c = _run(default_world, 6, **kw)
    assert not np.array_equal(a.actions, c.actions)


def test_warm_and_cold_refits_both_learn(default_world):
    for warm in (True, False):
        run = _run(
            default_world, method="Comp(CV)", strategy="optimistic", steps=1500, warm_start=warm
        )
        assert run.summary()["steps_to_5pct"] is not None


def test_interrupt_keeps_the_checkpoints(default_world):
    seen = []

    def stop(cp):
        seen.append(cp.step)
        if cp.step == 300:
            raise KeyboardInterrupt

    cfg = AgentConfig(method="Comp(1)", strategy="greedy", steps=1000)
    run = run_agent(default_world, cfg, on_checkpoint=stop)
    assert run.interrupted and run.summary()["interrupted"]
    assert [c.step for c in run.checkpoints] == [0, 100, 200, 300] == seen


def test_steps_to_within():
    steps = [0, 100, 200, 300, 400]
    assert steps_to_within(steps, [0.0, 0.8, 0.7, 0.8, 0.8], 0.8, 0.01) == 300
    assert steps_to_within(steps, [0.0, 0.8, 0.7, 0.8, 0.8], 0.8, 0.2) == 100
    assert steps_to_within(steps, [0.8] * 5, 0.8, 0.01) == 0
    assert steps_to_within(steps, [0.8, 0.8, 0.8, 0.8, 0.7], 0.8, 0.05) is None
    assert steps_to_within(steps, [-0.5] * 5, -0.5, 0.01) == 0  # |V*| for negative optima


def test_config_errors():
    with pytest.raises(OrlError, match="unknown strategy 'ucb'"):
        AgentConfig(strategy="ucb")
    with pytest.raises(OrlError, match="steps = 0"):
        AgentConfig(steps=0)
    with pytest.raises(OrlError, match="unknown method"):
        AgentConfig(method="Comp(x)")
    with pytest.raises(OrlError, match="known_count"):
        AgentConfig(known_count=0)


# --- the optimistic and the sampled models --------------------------------------------------
def test_value_bound():
    paper_like = SimpleNamespace(
        outcome_rewards=np.array([[[1.0, -1.0, 0.0]]]),
        outcome_terminal=np.array([[True, True, False]]),
        gamma=0.9,
    )
    assert value_bound(paper_like) == 1.0  # +1 ends the episode: collected at most once
    coins = SimpleNamespace(
        outcome_rewards=np.array([[[0.5, 0.0]]]), outcome_terminal=np.array([[False, True]]),
        gamma=0.9,
    )  # fmt: skip
    assert value_bound(coins) == pytest.approx(5.0)


def test_optimistic_model_promises_the_bound_on_unknown_pairs(corridor_world):
    w = corridor_world
    known = np.ones((w.n_learnable, 4), bool)
    known[0, DOWN] = False
    m = optimistic_model(w, w.true_outcome_probs, known, 1.0)
    Q = q_values(m, np.zeros(m.n_states))
    assert Q[0, DOWN] == 1.0
    base = sparse_model(w, w.true_outcome_probs)
    np.testing.assert_allclose(Q[known], q_values(base, np.zeros(base.n_states))[known])


def test_posterior_sample_has_the_dirichlet_mean():
    counts = np.array([[3.0, 0.0, 1.0]])
    rng = np.random.default_rng(0)
    draws = np.array([posterior_sample(counts, 0.25, rng)[0] for _ in range(20000)])
    np.testing.assert_allclose(draws.sum(axis=1), 1.0)
    np.testing.assert_allclose(draws.mean(axis=0), (counts[0] + 0.25) / 4.75, atol=5e-3)
    big = posterior_sample(np.array([[1e7, 0.0, 1e7]]), 0.25, rng)
    np.testing.assert_allclose(big, [[0.5, 0.0, 0.5]], atol=1e-3)


# --- every estimator, every world -----------------------------------------------------------
@pytest.mark.parametrize(
    "method",
    ["Single task", "Comp(1)", "Sim(fixed)", "Sim(CV)", "Comp(2)", "Comp(CV)", "Comp-post(2)",
     "Comp-post(CV)"],
)  # fmt: skip
def test_every_method_plugs_in(default_world, method):
    run = _run(default_world, method=method, strategy="posterior-sampling", steps=400)
    cps = run.checkpoints
    assert [c.refits for c in cps] == [0, 1, 2, 3, 4]
    assert all(np.isfinite(c.value) and np.isfinite(c.kl) for c in cps)
    own = cps[-1].step / (default_world.n_learnable * 4)  # samples per pair without sharing
    assert cps[-1].effective_count >= own - 1e-9
    if method != "Single task":
        assert cps[-1].effective_count > 3 * own  # the data is shared


@pytest.mark.parametrize("name", ["terrains-3.toml", "frozenlake-8x8.toml"])
def test_terrain_worlds_run_unchanged(name):
    from orl_cli.utils.resources import data_path
    from orl_cli.world.files import load_world

    world = load_world(data_path("worlds", name))
    opt = optimal_value(world)
    exact = _run(world, method="true", strategy="optimistic", steps=200)
    assert all(c.value == pytest.approx(opt, abs=1e-12) for c in exact.checkpoints)
    learner = _run(world, method="Comp(1)", strategy="optimistic", steps=600, seed=2)
    assert learner.checkpoints[-1].refits == 6 and learner.checkpoints[-1].episodes > 0
    assert learner.checkpoints[-1].kl < learner.checkpoints[0].kl
