"""Region maps made by `orl data --regions` and the spec key `regions` (paper section 3.2):
per state (the default, bit-identical to before), per state-action pair, KxK blocks of cells,
and a seeded fraction of pairs in no region."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ok, run

from orl_cli.datasets.dataset import load_dataset, sample_dataset
from orl_cli.errors import OrlError
from orl_cli.experiments.specs import load_spec
from orl_cli.experiments.sweep import run_sweep
from orl_cli.store.results import ResultStore
from orl_cli.world.files import load_world
from orl_cli.world.regions import RegionLayout, RegionMap
from orl_cli.world.terrains import N_ACTIONS


@pytest.fixture(scope="module")
def world():
    return load_world()


@pytest.mark.parametrize(
    "text, label",
    [
        ("state", "state"),
        ("PAIR", "pair"),
        ("block:3", "block:3"),
        ("block:1", "state"),  # the same map as per state
        ("block:3, none:0.20", "block:3,none:0.2"),
        ("none:0.5", "state,none:0.5"),
        ("state,none:0", "state"),
    ],
)
def test_layout_labels_are_canonical(text, label):
    layout = RegionLayout.parse(text)
    assert layout.label == label and RegionLayout.parse(label) == layout
    assert layout.is_default == (label == "state")


@pytest.mark.parametrize(
    "text", ["", "blocks:3", "block:0", "block:x", "block:", "state,pair", "none:1", "none:-0.1"]
)
def test_bad_layouts_are_one_line_errors(text):
    with pytest.raises(OrlError, match="regions") as info:
        RegionLayout.parse(text)
    assert "\n" not in str(info.value)


def test_state_and_pair_maps(world):
    state = RegionLayout.parse("state").region_map(world, 0)
    np.testing.assert_array_equal(state.region, RegionMap.per_state(world).region)
    pair = RegionLayout.parse("pair").region_map(world, 0)
    assert pair.n_regions == world.n_learnable * N_ACTIONS
    np.testing.assert_array_equal(np.sort(pair.region.ravel()), np.arange(pair.n_regions))


@pytest.mark.parametrize("k", [2, 3, 5])
def test_block_regions_are_the_states_of_each_block(world, k):
    rm = RegionLayout.parse(f"block:{k}").region_map(world, 0)
    rows, cols = np.divmod(world.learnable_states, world.width)
    block = (rows // k) * world.width + cols // k  # any injective block index
    assert (rm.region == rm.region[:, :1]).all()  # a state's 4 actions share their region
    for u in range(rm.n_regions):
        assert len(set(block[rm.region[:, 0] == u])) == 1
    assert rm.n_regions == len(set(block))  # one region per block holding a learnable state


def test_a_fraction_of_pairs_in_no_region_is_seeded(world):
    layout = RegionLayout.parse("block:3,none:0.25")
    a, b = layout.region_map(world, 1), layout.region_map(world, 1)
    np.testing.assert_array_equal(a.region, b.region)
    assert (a.region < 0).sum() == round(0.25 * world.n_learnable * N_ACTIONS)
    assert not np.array_equal(a.region, layout.region_map(world, 2).region)
    np.testing.assert_array_equal(np.unique(a.region[a.region >= 0]), np.arange(a.n_regions))
    assert a.n_tasks == a.n_regions + (a.region < 0).sum()


def test_a_layout_leaves_the_transitions_and_the_default_bit_identical(world):
    base = sample_dataset(world, 300, 7)
    same = sample_dataset(world, 300, 7, regions=RegionLayout.parse("state"))
    np.testing.assert_array_equal(same.observations, base.observations)
    other = sample_dataset(world, 300, 7, regions=RegionLayout.parse("pair,none:0.3"))
    for name in ("states", "actions", "next_states"):  # their own stream, untouched
        np.testing.assert_array_equal(getattr(other, name), getattr(base, name))
    assert len(other.observations) == other.regions.n_regions > len(base.observations)


def test_orl_data_regions_writes_and_reads_back(tmp_path, world):
    d = tmp_path / "d"
    res = ok("data", "--out", d, "--regions", "block:3,none:0.2", "-n", "100", "--seed", "4")
    ds = load_dataset(d)
    want = sample_dataset(world, 100, 4, regions=RegionLayout.parse("block:3,none:0.2"))
    np.testing.assert_array_equal(ds.regions.region, want.regions.region)
    np.testing.assert_array_equal(ds.observations, want.observations)
    free = int((ds.regions.region < 0).sum())
    assert (
        f"{ds.regions.n_regions} regions" in res.stderr
        and f"{free} pairs in no region" in res.stderr
    )
    bad = run("data", "--out", tmp_path / "e", "--regions", "blocks:3")
    assert bad.exit_code == 2 and bad.stderr.count("\n") == 1 and "regions 'blocks:3'" in bad.stderr
    assert not (tmp_path / "e").exists()


def test_orl_data_from_gym_takes_regions(tmp_path):
    pytest.importorskip("gymnasium")
    d = tmp_path / "g"
    ok("data", "--from-gym", "FrozenLake-v1", "--regions", "pair", "-n", "50", "--out", d)
    ds = load_dataset(d)
    assert ds.regions.n_regions == ds.world.n_learnable * N_ACTIONS


SPEC = """
name = "regions"
obs_dims = [2, 3]
ns = [60]
runs = 2
methods = ["Comp(1)", "Sim(fixed)", "Single task"]
base_seed = 5
"""


def test_spec_regions_key(tmp_path):
    plain, state, blocks = (tmp_path / f"{k}.toml" for k in ("plain", "state", "blocks"))
    plain.write_text(SPEC)
    state.write_text(SPEC + 'regions = "state"\n')
    blocks.write_text(SPEC + 'regions = "BLOCK:3, none:0.2"\n')
    assert load_spec(state).fingerprint == load_spec(plain).fingerprint  # the default
    spec = load_spec(blocks)
    assert spec.regions == "block:3,none:0.2" and spec.fingerprint != load_spec(plain).fingerprint
    ds2, _ = spec.task_data(2, 60, 1)
    ds3, _ = spec.task_data(3, 60, 1)
    np.testing.assert_array_equal(ds2.regions.region, ds3.regions.region)  # one map per run
    assert (ds2.regions.region < 0).sum() == round(0.2 * ds2.world.n_learnable * N_ACTIONS)
    assert not np.array_equal(ds2.regions.region, spec.task_data(2, 60, 0)[0].regions.region)
    rep = run_sweep(spec, ResultStore(tmp_path / "s"))
    assert rep.computed == 4 and len(ResultStore(tmp_path / "s").read()) == 4 * 3
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC + 'regions = "hexagons"\n')
    with pytest.raises(OrlError, match="'regions': regions 'hexagons'"):
        load_spec(bad)
