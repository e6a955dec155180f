"""The online agent's tie rule: 'first' as before (same fingerprints, same agents), 'random'
from the agent's own seeded stream, in orl learn, in specs and through orl run --ties."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from orl_cli.cli.app import app
from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.online.agent import AgentConfig, make_agent, run_agent

runner = CliRunner()
# a greedy Single-task agent: every unseen pair ties, so the rule decides its first episodes
GREEDY = dict(method="Single task", strategy="greedy", steps=400, refit_every=50)


def _run(default_world, seed=3, **kw):
    return run_agent(default_world, AgentConfig(**GREEDY, checkpoint_every=100, **kw), seed)


def test_shipped_online_specs_keep_their_fingerprints():
    """At the observation std they were written with (1.0) the shipped online specs keep their
    fingerprints; at today's default (0.75) they have new ones."""
    import dataclasses

    at_1 = {
        n: dataclasses.replace(load_spec(n), obs_std=1.0) for n in ("online-2d", "online-2d-single")
    }
    assert at_1["online-2d"].fingerprint == "333057b0f4b6d485"
    assert at_1["online-2d-single"].fingerprint == "79fa7635cda2cfd9"
    assert load_spec("online-2d").fingerprint == "075368bc31298c5c"
    assert load_spec("online-2d-single").fingerprint == "4ff67202511548cb"
    assert load_spec("online-2d").with_ties("random").fingerprint != "075368bc31298c5c"
    assert load_spec("online-2d").with_ties("first").fingerprint == "075368bc31298c5c"


def test_random_ties_change_the_agent_and_repeat_with_its_seed(default_world):
    first = _run(default_world)
    assert first.curve("value").tolist()[0] == pytest.approx(-0.8662991525901491)  # as before
    a, b = _run(default_world, ties="random"), _run(default_world, ties="random")
    np.testing.assert_array_equal(a.actions, b.actions)  # seeded: the same agent twice
    assert not np.array_equal(a.actions, first.actions)  # ties broken otherwise: other tries
    c = _run(default_world, seed=4, ties="random")
    assert not np.array_equal(a.actions, c.actions)


def test_the_tie_stream_is_the_agents_own(default_world):
    """The environment, the observations and the method's seed do not move with the rule."""
    one = make_agent(default_world, AgentConfig(**GREEDY), 7)
    two = make_agent(default_world, AgentConfig(**GREEDY, ties="random"), 7)
    np.testing.assert_array_equal(one.learner.est.observations, two.learner.est.observations)
    assert one.env._words == two.env._words  # the world's answers to the same tries
    assert one.planner.rng is None and two.planner.rng is not None


def test_bad_tie_rule_is_refused():
    with pytest.raises(OrlError, match="unknown tie rule 'up'"):
        AgentConfig(ties="up")
    res = runner.invoke(app, ["learn", "--steps", "100", "--ties", "up"])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1 and "--ties" in res.stderr


def test_learn_with_random_ties(tmp_path):
    args = ["learn", "--method", "Single task", "--strategy", "greedy", "--steps", "200"]
    args += ["--refit-every", "50", "--seed", "2", "--json", "-q"]
    first = json.loads(runner.invoke(app, args).stdout)
    rand = json.loads(runner.invoke(app, [*args, "--ties", "random"]).stdout)
    assert first["regret"] != rand["regret"]


def test_orl_run_ties_random_on_an_online_spec(tmp_path):
    spec = tmp_path / "o.toml"
    spec.write_text(
        'kind = "online"\nname = "o"\nobs_dims = [2]\nruns = 1\nmethods = ["Single task"]\n'
        'strategies = ["greedy"]\nsteps = 200\nrefit_every = 50\nbase_seed = 1\n'
    )
    res = runner.invoke(app, ["run", str(spec), "--results", str(tmp_path / "s"), "-q"])
    assert res.exit_code == 0, res.output
    again = ["run", str(spec), "--results", str(tmp_path / "s"), "-q", "--ties", "random"]
    res = runner.invoke(app, again)  # another meaning of the rows: another store
    assert res.exit_code == 2 and "fingerprint" in res.stderr
    res = runner.invoke(app, [*again[:3], str(tmp_path / "r"), *again[4:]])
    assert res.exit_code == 0, res.output
    from orl_cli.report.tables import report

    table, *aggregates = report(tmp_path / "r", paper=False)  # then its IQM table, ...
    assert "ties: random" in table.title and table.label.endswith("-online-ties-random")
    assert aggregates and all("ties: random" in a.title for a in aggregates)
    plain, *_ = report(tmp_path / "s", paper=False)
    assert "ties" not in plain.title


def test_learn_records_its_tie_rule(tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "c.parquet"
    args = ["learn", "--method", "Single task", "--strategy", "greedy", "--steps", "100"]
    args += ["--refit-every", "50", "-q", "--ties", "random", "--out", str(out)]
    res = runner.invoke(app, [*args, "--json"])
    assert json.loads(res.stdout)["ties"] == "random"
    assert pq.read_schema(out).metadata[b"orl.ties"] == b"random"
    text = runner.invoke(app, args).stdout
    assert "refits, ties: random" in text


def test_an_online_spec_with_the_true_model_runs(tmp_path):
    spec = tmp_path / "t.toml"
    spec.write_text(
        'kind = "online"\nname = "t"\nobs_dims = [2]\nruns = 1\n'
        'methods = ["Single task", "true"]\nstrategies = ["greedy"]\nsteps = 100\n'
        "refit_every = 50\nbase_seed = 1\n"
    )
    res = runner.invoke(app, ["run", str(spec), "--results", str(tmp_path / "s"), "-q"])
    assert res.exit_code == 0, res.output
