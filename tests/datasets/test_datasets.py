"""Sampling, observations, dataset files (round trip, hand-made, malformed) and model files."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers import SMALL
from scipy import stats

from orl_cli.datasets.dataset import (
    Dataset,
    dataset_id,
    load_dataset,
    sample_dataset,
    sample_transitions,
    save_dataset,
)
from orl_cli.datasets.modelfile import read_model, write_model
from orl_cli.errors import OrlError
from orl_cli.world.observations import (
    DISCRETE_PROBS,
    GAUSS_STD,
    GaussianClasses,
    sample_observations,
)
from orl_cli.world.regions import RegionMap
from orl_cli.world.terrains import ACTION_DELTAS, STAY, outcome_index
from orl_cli.world.worlds import World


def _rng(seed=0):
    return np.random.default_rng(seed)


# --- sampling transitions -----------------------------------------------------------------
def test_sampling_is_seeded(default_world):
    a = sample_transitions(default_world, 500, _rng(5))
    b = sample_transitions(default_world, 500, _rng(5))
    c = sample_transitions(default_world, 500, _rng(6))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[2], c[2])
    d1, d2 = sample_dataset(default_world, 80, 3), sample_dataset(default_world, 80, 3)
    np.testing.assert_array_equal(d1.next_states, d2.next_states)
    np.testing.assert_array_equal(d1.observations, d2.observations)
    d3 = sample_dataset(default_world, 80, np.random.SeedSequence(3))
    np.testing.assert_array_equal(d1.states, d3.states)


def test_observations_do_not_depend_on_n(default_world):
    small, big = sample_dataset(default_world, 10, 9), sample_dataset(default_world, 500, 9)
    np.testing.assert_array_equal(small.observations, big.observations)
    other = sample_dataset(default_world, 10, 10)
    assert not np.array_equal(small.observations, other.observations)


def test_sample_transitions_sizes_and_errors(default_world):
    s, a, s2 = sample_transitions(default_world, 0, _rng())
    assert len(s) == len(a) == len(s2) == 0
    with pytest.raises(OrlError, match="non-negative"):
        sample_transitions(default_world, -1, _rng())


def test_samples_are_legal_moves(default_world):
    w = default_world
    s, a, s2 = sample_transitions(w, 5000, _rng(1))
    assert (w.learnable_index[s] >= 0).all()
    assert set(np.unique(a)) == {0, 1, 2, 3}
    o = w.outcome_of(s, s2)
    move = np.array([outcome_index(*ACTION_DELTAS[k]) for k in range(4)])[a]
    assert ((o == STAY) | (o == move)).all()


def test_empirical_frequencies_match_true_model(default_world):
    """Chi-square over all pairs (df = pairs) and per-class z-bounds on a 400k sample."""
    w = default_world
    n = 400_000
    s, a, s2 = sample_transitions(w, n, _rng(2024))
    pair = w.learnable_index[s] * 4 + a
    n_pairs = w.n_learnable * 4
    counts = np.zeros((n_pairs, 9))
    np.add.at(counts, (pair, w.outcome_of(s, s2)), 1)
    per_pair = counts.sum(axis=1)
    # pairs are uniform
    assert stats.chisquare(per_pair).pvalue > 1e-3
    # outcomes given the pair follow the truth (only the two positive outcomes can occur)
    truth = w.true_outcome_probs.reshape(n_pairs, 9)
    assert (counts[truth == 0] == 0).all()
    expected = per_pair[:, None] * truth
    pos = truth > 0
    chi2 = (((counts - expected) ** 2)[pos] / expected[pos]).sum()
    assert stats.chi2.sf(chi2, df=n_pairs) > 1e-3
    # pooled per class: stay frequency within 4 standard errors of f
    slip = np.repeat(w.slippery[w.learnable_states], 4)
    for mask, f in ((slip, 0.8), (~slip, 0.15)):
        m = per_pair[mask].sum()
        freq = counts[mask, STAY].sum() / m
        assert abs(freq - f) < 4 * np.sqrt(f * (1 - f) / m)


# --- observations -------------------------------------------------------------------------
CLASSES = np.repeat([0, 1], 3000)


@pytest.mark.parametrize(("std", "accuracy"), [(GAUSS_STD, 0.995), (1.0, 0.98), (0.5, 0.999)])
def test_gaussian_2d_classes_are_separated(std, accuracy):
    """The default std (0.75, fitted on held-out seeds), the one fitted on the reporting seed
    (1.0) and the one before any calibration (0.5); nearest-mean accuracy Phi(3 / (sqrt(2)
    std)): 0.9977, 0.983, 0.99999."""
    x = sample_observations(CLASSES, 2, "gaussian", _rng(3), stds=std)
    if std == GAUSS_STD:
        np.testing.assert_array_equal(x, sample_observations(CLASSES, 2, "gaussian", _rng(3)))
    assert x.shape == (6000, 2) and x.dtype.kind == "f"
    for cls, mean in ((0, 1.0), (1, 4.0)):
        xc = x[CLASSES == cls]
        np.testing.assert_allclose(xc.mean(axis=0), mean, atol=4 * std / np.sqrt(3000))
        np.testing.assert_allclose(xc.std(axis=0), std, atol=0.06 * std)
    # nearest-mean classification: the means are 3 sqrt(2) / std apart
    pred = (np.linalg.norm(x - 4, axis=1) < np.linalg.norm(x - 1, axis=1)).astype(int)
    assert (pred == CLASSES).mean() > accuracy


def test_gaussian_10d_extra_dims_are_standard_normal_noise():
    x = sample_observations(CLASSES, 10, "gaussian", _rng(4))
    assert x.shape == (6000, 10)
    np.testing.assert_allclose(x[CLASSES == 1, :2].mean(axis=0), 4.0, atol=0.05)
    noise = x[:, 2:]
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=4 / np.sqrt(6000))
    np.testing.assert_allclose(noise.std(axis=0), 1.0, atol=0.04)
    assert stats.kstest(noise.ravel(), "norm").pvalue > 1e-3
    # the noise carries no class information
    diff = noise[CLASSES == 1].mean(axis=0) - noise[CLASSES == 0].mean(axis=0)
    assert np.abs(diff).max() < 4 * np.sqrt(2 / 3000)
    assert np.abs(np.corrcoef(noise, rowvar=False) - np.eye(8)).max() < 0.06


def test_gaussian_1d_uses_one_informative_dimension():
    x = sample_observations(CLASSES, 1, "gaussian", _rng(5))
    assert x.shape == (6000, 1)
    assert x[CLASSES == 0].mean() == pytest.approx(1.0, abs=0.05)
    assert x[CLASSES == 1].mean() == pytest.approx(4.0, abs=0.05)


def test_discrete_observations_are_integer_codes():
    x = sample_observations(CLASSES, 5, "discrete", _rng(6))
    assert x.shape == (6000, 5) and x.dtype == np.int64
    assert set(np.unique(x)) == {0, 1, 2}
    for cls in (0, 1):
        xc = x[CLASSES == cls]
        for k in range(2):
            freq = np.bincount(xc[:, k], minlength=3) / len(xc)
            np.testing.assert_allclose(freq, DISCRETE_PROBS[cls], atol=0.03)
        for k in range(2, 5):
            np.testing.assert_allclose(np.bincount(xc[:, k]) / len(xc), 1 / 3, atol=0.03)


def test_observation_errors():
    with pytest.raises(OrlError, match="unknown observation kind 'camera'"):
        sample_observations(CLASSES, 2, "camera", _rng())
    with pytest.raises(OrlError, match="dimension 0"):
        sample_observations(CLASSES, 0, "gaussian", _rng())


def test_dataset_observations_follow_region_class(default_world):
    w = default_world
    ds = sample_dataset(w, 0, 8)
    assert ds.observations.shape == (w.n_learnable, 2)
    slip = w.slippery[w.learnable_states]  # per-state regions: region i = learnable state i
    np.testing.assert_array_equal(ds.regions.region_class(w), slip.astype(int))
    near_slip = np.linalg.norm(ds.observations - 4, axis=1) < np.linalg.norm(
        ds.observations - 1, axis=1
    )
    # classes 3 sqrt(2) std apart (std 1.0): nearest-mean mistakes are rare, not absent
    assert (near_slip == slip).mean() > 0.95
    far = GaussianClasses(std=0.5)  # the separation before the calibration: none at all
    ds = sample_dataset(w, 0, 8, classes=far)
    near_slip = np.linalg.norm(ds.observations - 4, axis=1) < np.linalg.norm(
        ds.observations - 1, axis=1
    )
    np.testing.assert_array_equal(near_slip, slip)


# --- Dataset views ------------------------------------------------------------------------
def test_dataset_views(small_world):
    w = small_world
    ds = sample_dataset(w, 300, 1)
    assert ds.n == 300
    np.testing.assert_array_equal(ds.y, w.outcome_of(ds.states, ds.next_states))
    assert ds.X.shape == (300, 2)
    np.testing.assert_array_equal(ds.X[:, 0], w.learnable_index[ds.states])  # per-state tasks
    np.testing.assert_array_equal(ds.X[:, 1], ds.actions)
    pt = ds.pair_tasks()
    assert pt.shape == (w.n_learnable * 4, 2)
    np.testing.assert_array_equal(
        pt[:8], [[0, 0], [0, 1], [0, 2], [0, 3], [1, 0], [1, 1], [1, 2], [1, 3]]
    )


def test_region_class_is_the_strict_majority(small_world):
    w = small_world
    slip = w.learnable_index[2 * 6 + 2]  # (2, 2) is slippery
    normal = w.learnable_index[w.start]
    region = np.full((w.n_learnable, 4), -1)
    region[slip, :2] = 0
    region[normal, :2] = 0  # 2 slippery + 2 normal pairs: a tie is not a majority
    region[slip, 2:] = 1
    region[normal, 2] = 1  # 2 slippery + 1 normal
    region[normal, 3] = 2  # 1 normal
    np.testing.assert_array_equal(RegionMap(region, 4).region_class(w), [0, 1, 0, 0])


def test_general_region_map_tasks(small_world):
    w = small_world
    region = np.full((w.n_learnable, 4), -1)
    region[0, :] = 0
    region[1, :2] = 1
    rm = RegionMap(region, 2)
    assert rm.n_tasks == 2 + (w.n_learnable * 4 - 6)
    free = rm.tasks[region < 0]
    np.testing.assert_array_equal(np.sort(free), np.arange(2, rm.n_tasks))
    np.testing.assert_array_equal(rm.tasks[region >= 0], region[region >= 0])
    with pytest.raises(OrlError, match="shape"):
        RegionMap(np.zeros(3), 1)
    with pytest.raises(OrlError, match=r"shape \(n_learnable, n_actions\)"):
        Dataset(
            w,
            *(np.zeros(0, int),) * 3,
            np.zeros((1, 2)),
            RegionMap(np.zeros((w.n_learnable, 5)), 1),
        )
    with pytest.raises(OrlError, match="region ids"):
        RegionMap(np.full((3, 4), 2), 2)


# --- save / load --------------------------------------------------------------------------
def _assert_same(a, b):
    assert a.world == b.world
    for name in ("states", "actions", "next_states", "observations"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x, y)
        assert x.dtype.kind == y.dtype.kind
    np.testing.assert_array_equal(a.regions.region, b.regions.region)
    assert a.regions.n_regions == b.regions.n_regions


@pytest.mark.parametrize("dim, kind", [(2, "gaussian"), (10, "gaussian"), (3, "discrete")])
def test_save_load_round_trip(tmp_path, small_world, dim, kind):
    ds = sample_dataset(World(SMALL, gamma=0.9, fail_normal=0.1), 40, 2, dim, kind)
    out = save_dataset(ds, tmp_path / "a" / "b")
    assert sorted(p.name for p in out.iterdir()) == [
        "observations.parquet",
        "regions.parquet",
        "transitions.parquet",
        "world.json",
    ]
    back = load_dataset(out)
    _assert_same(ds, back)
    assert back.observations.dtype == (np.int64 if kind == "discrete" else np.float64)


def test_saved_files_schema(saved_dataset):
    ds, d = saved_dataset
    t = pq.read_table(d / "transitions.parquet")
    assert t.schema.names == ["state", "action", "next_state"]
    assert all(f.type == pa.int64() for f in t.schema)
    o = pq.read_table(d / "observations.parquet")
    assert o.schema.names == ["region", "obs_0", "obs_1"]
    assert [f.type for f in o.schema] == [pa.int64(), pa.float64(), pa.float64()]
    r = pq.read_table(d / "regions.parquet")
    assert r.schema.names == ["state", "action", "region"] and r.num_rows == 168 * 4
    w = json.loads((d / "world.json").read_text())
    keys = {"schema_version", "layout", "gamma", "fail_slippery", "fail_normal", "dataset_id"}
    assert set(w) == keys and w["dataset_id"] == dataset_id(ds)
    for name, kind in (("transitions", t), ("observations", o), ("regions", r)):
        assert kind.schema.metadata[b"orl.schema_version"] == b"1"
        assert kind.schema.metadata[b"orl.kind"] == name.encode()
        assert kind.schema.metadata[b"orl.dataset_id"] == w["dataset_id"].encode()


def test_pairs_in_no_region_round_trip_as_nulls(tmp_path, small_world):
    w = small_world
    region = np.full((w.n_learnable, 4), -1)
    region[:3, :] = np.arange(3)[:, None]
    region[5, 2] = 0
    ds = sample_dataset(w, 30, 4, regions=RegionMap(region, 3))
    assert ds.observations.shape == (3, 2)
    d = save_dataset(ds, tmp_path / "d")
    col = pq.read_table(d / "regions.parquet").column("region")
    assert col.null_count == int((region < 0).sum())
    _assert_same(ds, load_dataset(d))


def test_save_leaves_no_temporary_files(saved_dataset):
    _, d = saved_dataset
    assert not [p for p in d.iterdir() if p.name.startswith(".")]


# --- a hand-made dataset in the documented formats ----------------------------------------
@pytest.mark.parametrize("dtype", ["int64", "int32", "uint8", "uint16"])
def test_hand_made_dataset_loads(tmp_path, dtype):
    rows = ["#####", "#S.G#", "#...#", "#####"]  # learnable: 6, 7, 11, 12, 13
    (tmp_path / "world.json").write_text(json.dumps({"layout": rows, "gamma": 0.95}))
    trans = pd.DataFrame(
        {"state": [6, 6, 7, 12], "action": [3, 1, 3, 0], "next_state": [7, 11, 8, 7]}
    ).astype(dtype)
    trans.to_parquet(tmp_path / "transitions.parquet", index=False)
    # regions listed out of order, feature names free, integer and float features mixed
    pd.DataFrame(
        {"region": np.array([1, 0], dtype=dtype), "speed": [0.5, 2.0], "bumps": [3, 1]}
    ).to_parquet(tmp_path / "observations.parquet", index=False)
    # two regions; pairs not listed (or with a null region) are in no region
    pd.DataFrame(
        {
            "state": [6, 6, 7, 13],
            "action": [3, 1, 3, 0],
            "region": pd.array([0, 0, 1, None], dtype="Int64"),
        }
    ).to_parquet(tmp_path / "regions.parquet", index=False)
    ds = load_dataset(tmp_path)
    assert ds.world == World(tuple(rows), gamma=0.95)
    np.testing.assert_array_equal(ds.states, [6, 6, 7, 12])
    np.testing.assert_array_equal(ds.outcomes, [5, 7, 5, 1])
    np.testing.assert_array_equal(ds.observations, [[2.0, 1.0], [0.5, 3.0]])  # sorted by region
    assert ds.observations.dtype == np.float64
    assert ds.regions.n_regions == 2
    expected = np.full((5, 4), -1)
    expected[0, 3] = expected[0, 1] = 0
    expected[1, 3] = 1
    np.testing.assert_array_equal(ds.regions.region, expected)
    assert ds.tasks[0] == 0 and ds.tasks[2] == 1 and ds.tasks[3] >= 2


def test_hand_made_dataset_without_regions_file(tmp_path, small_world):
    w = small_world
    (tmp_path / "world.json").write_text(json.dumps({"layout": list(SMALL)}))
    pq.write_table(
        pa.table({"state": [w.start], "action": [0], "next_state": [w.start]}),
        tmp_path / "transitions.parquet",
    )
    obs = np.arange(w.n_learnable * 2).reshape(-1, 2)
    pq.write_table(
        pa.table({"region": np.arange(w.n_learnable), "a": obs[:, 0], "b": obs[:, 1]}),
        tmp_path / "observations.parquet",
    )
    ds = load_dataset(tmp_path)
    assert ds.observations.dtype == np.int64  # all-integer features: discrete
    np.testing.assert_array_equal(ds.regions.region, RegionMap.per_state(w).region)


# --- malformed files ----------------------------------------------------------------------
def _rewrite(d, name, fn):
    path = d / name
    pq.write_table(fn(pq.read_table(path)), path)


def _with_meta(t, meta):
    """t with some metadata keys changed (its orl.dataset_id kept)."""
    return t.replace_schema_metadata({**t.schema.metadata, **meta})


def _set(col, values, type_=None):
    def fn(t):
        return t.set_column(t.schema.get_field_index(col), col, pa.array(values, type_))

    return fn


def _first(t, col, value):
    vals = t.column(col).to_pylist()
    vals[0] = value
    return _set(col, vals, t.schema.field(col).type)(t)


def _garbage(d, name):
    (d / name).write_bytes(b"PAR1 this is not parquet PAR1")


MALFORMED = {
    "world bad json": (
        lambda d: (d / "world.json").write_text('{"layout": [}'),
        "world.json",
        r"not valid JSON \(line 1",
    ),
    "world binary": (
        lambda d: (d / "world.json").write_bytes(bytes(range(256))),
        "world.json",
        r"not valid JSON",
    ),
    "world missing": (lambda d: (d / "world.json").unlink(), "world.json", "file not found"),
    "world bad layout": (
        lambda d: (d / "world.json").write_text('{"layout": ["###"]}'),
        "world.json",
        "at least 3 rows",
    ),
    "transitions missing": (
        lambda d: (d / "transitions.parquet").unlink(),
        "transitions.parquet",
        "file not found",
    ),
    "transitions corrupt": (
        lambda d: _garbage(d, "transitions.parquet"),
        "transitions.parquet",
        "not a readable Parquet file",
    ),
    "transitions truncated": (
        lambda d: (d / "transitions.parquet").write_bytes(
            (d / "transitions.parquet").read_bytes()[:60]
        ),
        "transitions.parquet",
        "not a readable Parquet file",
    ),
    "observations empty file": (
        lambda d: (d / "observations.parquet").write_bytes(b""),
        "observations.parquet",
        "not a readable Parquet file",
    ),
    "missing action": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: t.drop_columns(["action"])),
        "transitions.parquet",
        r"missing column 'action' \(have state, next",
    ),
    "state float": (
        lambda d: _rewrite(
            d,
            "transitions.parquet",
            lambda t: t.set_column(0, "state", t.column(0).cast(pa.float64())),
        ),
        "transitions.parquet",
        "column 'state' must hold integers, found double",
    ),
    "action string": (
        lambda d: _rewrite(
            d,
            "transitions.parquet",
            lambda t: t.set_column(1, "action", t.column(1).cast(pa.string())),
        ),
        "transitions.parquet",
        "column 'action' must hold integers",
    ),
    "next_state null": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "next_state", None)),
        "transitions.parquet",
        "column 'next_state' has 1 missing value",
    ),
    "state edge cell": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "state", 0)),
        "transitions.parquet",
        "column 'state' holds terminal cells",
    ),
    "state goal cell": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "state", 4 * 15 + 10)),
        "transitions.parquet",
        "column 'state' holds terminal cells",
    ),
    "state out of range": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "state", 225)),
        "transitions.parquet",
        r"column 'state' has ids outside 0\.\.224",
    ),
    "state too large for int64": (
        lambda d: _rewrite(
            d, "transitions.parquet", _set("state", np.full(60, 2**63 + 5, np.uint64))
        ),
        "transitions.parquet",
        "column 'state'",
    ),
    "action 4": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "action", 4)),
        "transitions.parquet",
        "column 'action' must be 0..3",
    ),
    "next_state two cells away": (
        lambda d: _rewrite(
            d,
            "transitions.parquet",
            lambda t: _first(t, "next_state", t.column("state")[0].as_py() + 2),
        ),
        "transitions.parquet",
        "column 'next_state' must be a cell the state can reach in one step",
    ),
    "next_state negative": (
        lambda d: _rewrite(d, "transitions.parquet", lambda t: _first(t, "next_state", -1)),
        "transitions.parquet",
        "column 'next_state'",
    ),
    "schema version newer": (
        lambda d: _rewrite(
            d,
            "transitions.parquet",
            lambda t: _with_meta(t, {b"orl.schema_version": b"99"}),
        ),
        "transitions.parquet",
        "schema version 99 is newer",
    ),
    "schema version garbage": (
        lambda d: _rewrite(
            d,
            "regions.parquet",
            lambda t: _with_meta(t, {b"orl.schema_version": b"one"}),
        ),
        "regions.parquet",
        "orl.schema_version",
    ),
    "observation nan": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: _first(t, "obs_1", float("nan"))),
        "observations.parquet",
        "column 'obs_1' has NaN",
    ),
    "observation inf": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: _first(t, "obs_0", float("inf"))),
        "observations.parquet",
        "column 'obs_0' has NaN, infinite",
    ),
    "observation null": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: _first(t, "obs_0", None)),
        "observations.parquet",
        "column 'obs_0' has NaN, infinite or missing",
    ),
    "observation string": (
        lambda d: _rewrite(
            d,
            "observations.parquet",
            lambda t: t.set_column(2, "obs_1", t.column(2).cast(pa.string())),
        ),
        "observations.parquet",
        "column 'obs_1' must be numeric",
    ),
    "observation no region": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: t.drop_columns(["region"])),
        "observations.parquet",
        "missing column 'region'",
    ),
    "observation region float": (
        lambda d: _rewrite(
            d,
            "observations.parquet",
            lambda t: t.set_column(0, "region", t.column(0).cast(pa.float64())),
        ),
        "observations.parquet",
        "column 'region' must hold integers",
    ),
    "observation region duplicate": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: _first(t, "region", 1)),
        "observations.parquet",
        "column 'region' must number",
    ),
    "observation no features": (
        lambda d: _rewrite(d, "observations.parquet", lambda t: t.select(["region"])),
        "observations.parquet",
        "no observation columns",
    ),
    "regions missing column": (
        lambda d: _rewrite(d, "regions.parquet", lambda t: t.drop_columns(["state"])),
        "regions.parquet",
        "missing column 'state'",
    ),
    "regions unknown region": (
        lambda d: _rewrite(d, "regions.parquet", lambda t: _first(t, "region", 168)),
        "regions.parquet",
        "column 'region' names regions absent",
    ),
    "regions terminal state": (
        lambda d: _rewrite(d, "regions.parquet", lambda t: _first(t, "state", 0)),
        "regions.parquet",
        "'state'/'action' must name learnable pairs",
    ),
    "regions duplicate pair": (
        lambda d: _rewrite(d, "regions.parquet", lambda t: pa.concat_tables([t, t.slice(0, 1)])),
        "regions.parquet",
        "listed twice",
    ),
    "regions missing, not per state": (
        lambda d: (
            _rewrite(d, "observations.parquet", lambda t: t.slice(0, 10)),
            (d / "regions.parquet").unlink(),
        ),
        "regions.parquet",
        "missing, and the 10 observed regions",
    ),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_file_names_file_and_problem(saved_dataset, case):
    mutate, filename, pattern = MALFORMED[case]
    _, d = saved_dataset
    mutate(d)
    with pytest.raises(OrlError, match=pattern) as info:
        load_dataset(d)
    assert str(info.value).startswith(str(d / filename))
    assert "\n" not in str(info.value)


def test_missing_dataset_directory(tmp_path):
    with pytest.raises(OrlError, match="dataset directory .*nowhere not found.*orl data"):
        load_dataset(tmp_path / "nowhere")


# --- model files --------------------------------------------------------------------------
def _random_model(world, seed=0):
    p = np.random.default_rng(seed).dirichlet(np.full(9, 0.3), size=(world.n_learnable, 4))
    p[p < 0.01] = 0.0
    return p / p.sum(axis=2, keepdims=True)


def test_model_round_trip(tmp_path, small_world):
    w = small_world
    probs = _random_model(w)
    path = tmp_path / "m.parquet"
    write_model(path, w, probs, "Sim(fixed)", {"sigma": 2.5})
    t = pq.read_table(path)
    assert t.schema.names == ["state", "action", "next_state", "prob"]
    assert t.num_rows == int((probs > 0).sum())  # only positive probabilities are written
    assert t.schema.metadata[b"orl.kind"] == b"model"
    back, meta = read_model(path, w)
    np.testing.assert_allclose(back, probs, rtol=0, atol=1e-15)
    assert meta == {
        "method": "Sim(fixed)",
        "params": {"sigma": 2.5},
        "version": "0.1.0",
        "world": w.fingerprint,
    }


def test_hand_made_model_without_metadata(tmp_path, small_world):
    w = small_world
    s = np.repeat(w.learnable_states, 4)
    a = np.tile(np.arange(4), w.n_learnable)
    pq.write_table(
        pa.table({"state": s, "action": a, "next_state": s, "prob": np.ones(len(s))}),
        tmp_path / "stay.parquet",
    )
    probs, meta = read_model(tmp_path / "stay.parquet", w)
    assert meta == {}
    assert (probs[:, :, STAY] == 1).all() and probs.sum() == len(s)


def test_model_rows_for_the_same_outcome_add_up(tmp_path, corridor_world):
    w = corridor_world  # learnable states 6 (S) and 7
    s = np.repeat([6, 7], 4)
    a = np.tile(np.arange(4), 2)
    rows = {
        "state": list(s) + [6],
        "action": list(a) + [3],
        "next_state": list(s) + [6],
        "prob": [1.0] * 8 + [0.0],
    }
    rows["prob"][3] = 0.4  # (S, right) -> S split into 0.4 + 0.6 over two rows
    rows["prob"][-1] = 0.6
    pq.write_table(pa.table(rows), tmp_path / "m.parquet")
    probs, _ = read_model(tmp_path / "m.parquet", w)
    assert probs[0, 3, STAY] == pytest.approx(1.0)


def _model_file(tmp_path, w, fn):
    path = tmp_path / "m.parquet"
    write_model(path, w, w.true_outcome_probs, "truth", {})
    pq.write_table(fn(pq.read_table(path)), path)
    return path


BAD_MODELS = {
    "other world": (lambda t: t, "fitted on another world"),
    "missing prob": (lambda t: t.drop_columns(["prob"]), "missing column 'prob'"),
    "missing state": (lambda t: t.drop_columns(["state"]), "missing column 'state'"),
    "negative prob": (lambda t: _first(t, "prob", -0.5), "column 'prob' must hold finite"),
    "nan prob": (lambda t: _first(t, "prob", float("nan")), "column 'prob' must hold finite"),
    "string prob": (
        lambda t: t.set_column(3, "prob", t.column(3).cast(pa.string())),
        "column 'prob'",
    ),
    "missing pair": (lambda t: t.slice(2), r"1 state-action pair\(s\) missing"),
    "not summing to 1": (lambda t: _first(t, "prob", 0.5), "not summing to 1"),
    "terminal state": (lambda t: _first(t, "state", 0), "name pairs this world cannot learn"),
    "far next_state": (
        lambda t: _first(t, "next_state", t.column("state")[0].as_py() + 3),
        "column 'next_state' holds cells not next",
    ),
    "bad metadata": (lambda t: t.replace_schema_metadata({b"orl.model": b"{oops"}), "orl.model"),
    "metadata not an object": (
        lambda t: t.replace_schema_metadata({b"orl.model": b"[1]"}),
        "orl.model",
    ),
}


@pytest.mark.parametrize("case", list(BAD_MODELS))
def test_malformed_model_file(tmp_path, small_world, default_world, case):
    fn, pattern = BAD_MODELS[case]
    w = small_world
    path = _model_file(tmp_path, default_world if case == "other world" else w, fn)
    with pytest.raises(OrlError, match=pattern) as info:
        read_model(path, w)
    assert str(info.value).startswith(str(path))


# --- datasets written by hand with pandas -------------------------------------------------------
def test_none_in_a_pandas_region_column_is_refused_with_the_fix(tmp_path, small_world):
    """pandas stores an int column holding None as float: refused, naming astype('Int64');
    written that way, the None is a pair in no region."""
    d = save_dataset(sample_dataset(small_world, 40, 0), tmp_path / "d")
    regions = pd.read_parquet(d / "regions.parquet")
    regions["region"] = regions["region"].astype(object)
    regions.loc[0, "region"] = None
    regions["region"] = pd.to_numeric(regions["region"])  # float64 with NaN, as pandas makes it
    regions.to_parquet(d / "regions.parquet", index=False)
    with pytest.raises(OrlError, match=r"found double .*astype\('Int64'\)"):
        load_dataset(d)
    regions["region"] = regions["region"].astype("Int64")
    regions.to_parquet(d / "regions.parquet", index=False)
    ds = load_dataset(d)
    assert ds.regions.region[0, 0] == -1 and (ds.regions.region.ravel()[1:] >= 0).all()
    assert ds.regions.n_tasks == ds.regions.n_regions + 1


def test_a_pandas_index_column_is_not_read_as_a_feature(tmp_path, small_world):
    ds = sample_dataset(small_world, 40, 0)
    d = save_dataset(ds, tmp_path / "d")
    obs = pd.read_parquet(d / "observations.parquet")
    obs = obs.sample(frac=1.0, random_state=0)  # shuffled: pandas writes its index as a column
    obs.to_parquet(d / "observations.parquet")
    assert "__index_level_0__" in pq.read_schema(d / "observations.parquet").names
    with pytest.warns(UserWarning, match="__index_level_0__.*index=False"):
        back = load_dataset(d)
    np.testing.assert_array_equal(back.observations, ds.observations)


def test_cli_prints_dataset_warnings_on_one_line(tmp_path, small_world):
    from helpers import ok

    d = save_dataset(sample_dataset(small_world, 40, 0), tmp_path / "d")
    obs = pd.read_parquet(d / "observations.parquet")
    obs.sample(frac=1.0, random_state=0).to_parquet(d / "observations.parquet")
    res = ok("fit", d, "-m", "Sim(fixed)", "--out", tmp_path / "m.parquet")
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "index=False" in lines[0]
