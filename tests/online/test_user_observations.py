"""The user's own observations online: `orl learn --dataset DIR` and online specs with
`dataset = "DIR"` run their agents in the dataset's world with its observations and regions
(not orl's synthetic ones drawn by the seed)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
from helpers import ok, run

from orl_cli.datasets.dataset import load_dataset, sample_dataset, save_dataset
from orl_cli.online.agent import AgentConfig, run_agent
from orl_cli.world.worlds import World

LAYOUT = ("#######", "#S.~~.#", "#.#~#.#", "#..~.G#", "#######")
STEPS = ("--steps", "400", "--refit-every", "100", "--checkpoint-every", "100")


def own_observations(tmp_path):
    """A dataset whose observations are the user's: the synthetic ones reversed in order."""
    d = save_dataset(sample_dataset(World(LAYOUT, fail_slippery=0.3), 50, seed=1), tmp_path / "d")
    obs = pd.read_parquet(d / "observations.parquet")
    cols = [c for c in obs.columns if c.startswith("f") or c.startswith("obs")]
    obs[cols] = obs[cols].to_numpy()[::-1]
    obs.to_parquet(d / "observations.parquet")
    return d


def curve(result):
    """Value and model KL at every checkpoint (the KL moves with what the fits saw)."""
    return [(cp.value, cp.kl) for cp in result.checkpoints]


def test_learn_uses_the_datasets_observations(tmp_path):
    d = own_observations(tmp_path)
    ds = load_dataset(d)
    out = json.loads(ok("learn", "--dataset", d, "-m", "Sim(CV)", *STEPS, "--json", "-q").stdout)
    config = AgentConfig(method="Sim(CV)", steps=400, refit_every=100, checkpoint_every=100)
    theirs = run_agent(ds.world, config, 0, observations=ds.observations, regions=ds.regions)
    synthetic = run_agent(ds.world, config, 0)
    got = [(cp["value"], cp["kl"]) for cp in out["checkpoints"]]
    assert got == curve(theirs)
    assert got != curve(synthetic)  # the seed's own draw would be another agent
    res = run("learn", "--dataset", d, "--world", "default", *STEPS)
    assert res.exit_code == 2 and "--dataset brings its own world" in res.stderr


def test_an_online_spec_on_a_dataset(tmp_path):
    d = own_observations(tmp_path)
    spec = tmp_path / "mine.toml"
    spec.write_text(
        'kind = "online"\nname = "mine"\ndataset = "d"\nobs_dims = [2]\nruns = 2\n'
        'methods = ["Sim(CV)"]\nstrategies = ["optimistic"]\nsteps = 200\n'
        "refit_every = 100\ncheckpoint_every = 100\nbase_seed = 5\n"
    )
    ok("run", spec, "--results", tmp_path / "store", "--jobs", "1")
    ds = load_dataset(d)
    from orl_cli.experiments.online import online_seed
    from orl_cli.experiments.specs import load_spec

    loaded = load_spec(spec)
    rows = pd.read_parquet(tmp_path / "store" / "mine" / "main" / "d2-m0-s0-r1.parquet")
    got = rows.sort_values("step")[["value", "kl"]].to_numpy()
    config = loaded.config(0, 0)
    theirs = run_agent(
        ds.world, config, online_seed(loaded, 1), observations=ds.observations, regions=ds.regions
    )
    np.testing.assert_allclose(got, np.array(curve(theirs)), rtol=0, atol=1e-12)
    before = loaded.fingerprint
    obs = pd.read_parquet(d / "observations.parquet")
    obs.iloc[0, -1] += 1.0
    obs.to_parquet(d / "observations.parquet")
    from orl_cli.experiments.userdata import user_data

    user_data.cache_clear()
    assert load_spec(spec).fingerprint != before  # other observations, other numbers
    spec.write_text(spec.read_text() + 'layout = "default"\n')
    res = run("run", spec, "--results", tmp_path / "other")
    assert res.exit_code == 2 and "brings its own world" in res.stderr
