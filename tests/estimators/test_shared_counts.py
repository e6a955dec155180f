"""Shared (effective) counts of every estimator: what each prediction is backed by."""

from __future__ import annotations

import numpy as np
import pytest

from orl_cli.datasets.dataset import Dataset, sample_dataset
from orl_cli.estimators import (
    ComponentCV,
    ComponentModel,
    Pooled,
    Similarity,
    SimilarityCV,
    SingleTask,
    parse_method,
)
from orl_cli.estimators.base import SMOOTHING, smooth
from orl_cli.world.regions import RegionMap


@pytest.fixture(scope="module")
def data(default_world):
    return sample_dataset(default_world, 400, 8)


def _fit(cls, ds, **kw):
    est = cls(observations=ds.observations, n_tasks=ds.regions.n_tasks, **kw)
    return est.fit(ds.X, ds.y)


def test_single_task_shares_nothing(data):
    est = _fit(SingleTask, data)
    own = est.shared_counts()
    assert own.sum() == data.n
    np.testing.assert_allclose(smooth(own, SMOOTHING), est.table_)


def test_pooled_gives_every_region_all_the_data(data):
    shared = _fit(Pooled, data).shared_counts()
    assert np.allclose(shared.sum(axis=(1, 2)), data.n)
    np.testing.assert_array_equal(shared[0], shared[-1])


@pytest.mark.parametrize("sigma", [1e-3, 2.5, 1e6])
def test_similarity_counts_are_kernel_weighted(data, sigma):
    est = _fit(Similarity, data, sigma=sigma)
    shared = est.shared_counts()
    np.testing.assert_allclose(smooth(shared, SMOOTHING), est.table_)  # eq. 2 is smoothing them
    totals = shared.sum(axis=(1, 2))
    if sigma < 0.1:  # no two regions are that close: own counts
        np.testing.assert_allclose(shared, _fit(SingleTask, data).shared_counts(), atol=1e-9)
    elif sigma > 1e5:  # all regions alike: pooled
        np.testing.assert_allclose(totals, data.n)
    else:
        own = _fit(SingleTask, data).shared_counts().sum(axis=(1, 2))
        assert (totals >= own - 1e-9).all() and (totals < data.n).all()


def test_cv_methods_share_like_their_chosen_candidate(data):
    sim = _fit(SimilarityCV, data)
    ref = _fit(Similarity, data, sigma=sim.best_params_["sigma"])
    np.testing.assert_allclose(sim.shared_counts(), ref.shared_counts())
    comp = _fit(ComponentCV, data, random_state=0)
    best = comp.best_params_
    one = _fit(ComponentModel, data, random_state=0, n_components=best["M"], reg=best["reg"])
    np.testing.assert_allclose(comp.shared_counts(), one.shared_counts())


def test_components_share_within_a_class(data, default_world):
    """With 2-D observations Comp(2) splits slippery from normal regions: a region's shared
    counts are about the counts of its class (and never more than all the data)."""
    est = _fit(ComponentModel, data, random_state=0, n_components=2)
    shared = est.shared_counts().sum(axis=(1, 2))
    cls = data.regions.region_class(default_world)
    per_class = np.bincount(cls[data.tasks], minlength=2)
    assert (shared <= data.n + 1e-9).all()
    for c in (0, 1):
        np.testing.assert_allclose(np.median(shared[cls == c]), per_class[c], rtol=0.1)
    post = _fit(ComponentModel, data, random_state=0, n_components=2, predictive="posterior")
    assert post.shared_counts().shape == est.shared_counts().shape


@pytest.mark.parametrize("name", ["Single task", "Comp(1)", "Sim(fixed)", "Comp(2)"])
def test_pairs_in_no_region_keep_their_own_counts(default_world, name):
    base = sample_dataset(default_world, 300, 1)
    region = base.regions.region.copy()
    region[:10] = -1  # the first 10 states' pairs are in no region: 40 tasks of their own
    keep = np.unique(region[region >= 0])
    remap = np.full(base.regions.n_regions, -1)
    remap[keep] = np.arange(len(keep))
    regions = RegionMap(np.where(region >= 0, remap[region], -1), len(keep))
    ds = Dataset(
        default_world, base.states, base.actions, base.next_states, base.observations[keep], regions
    )
    est = parse_method(name).make(ds.observations, n_tasks=regions.n_tasks, seed=0)
    shared = est.fit(ds.X, ds.y).shared_counts()
    own = _fit(SingleTask, ds).shared_counts()
    np.testing.assert_array_equal(shared[len(keep) :], own[len(keep) :])


def test_mixture_counts_by_hand():
    """Comp(M)'s shared counts on fixed numbers: N_m = sum_v P(m | phi(v), D_v) n_v (the
    posterior, as in the M-step), then region u gets sum_m g_um N_m with g the prior gate (eq. 4)
    or, for Comp-post, the posterior. Region 0 has 2 transitions in one cell, region 1 has 4:
    N_0 = 0.5*2 + 0.25*4 = 2, N_1 = 0.5*2 + 0.75*4 = 4; prior: 0.9*2 + 0.1*4 = 2.2 and
    0.2*2 + 0.8*4 = 3.6; posterior: 0.5*2 + 0.5*4 = 3 and 0.25*2 + 0.75*4 = 3.5."""
    from orl_cli.estimators.components import mixture_counts

    counts = np.zeros((2, 4, 9))
    counts[0, 0, 0], counts[1, 0, 0] = 2.0, 4.0
    gate = np.array([[0.9, 0.1], [0.2, 0.8]])
    posterior = np.array([[0.5, 0.5], [0.25, 0.75]])
    prior = mixture_counts(counts, gate, posterior, "prior")
    np.testing.assert_allclose(prior[:, 0, 0], [2.2, 3.6])
    assert prior.sum() == pytest.approx(2.2 + 3.6)
    post = mixture_counts(counts, gate, posterior, "posterior")
    np.testing.assert_allclose(post[:, 0, 0], [3.0, 3.5])


def test_comp_shared_counts_are_the_mixture_of_its_own_fit(data):
    """A fitted Comp(2)'s shared counts, from its gate_ and posterior_ by explicit loops."""
    for predictive in ("prior", "posterior"):
        est = _fit(ComponentModel, data, random_state=0, n_components=2, predictive=predictive)
        U, M = est.posterior_.shape
        g = est.gate_ if predictive == "prior" else est.posterior_
        comp = [sum(est.posterior_[v, m] * est.counts_[v] for v in range(U)) for m in range(M)]
        want = np.array([sum(g[u, m] * comp[m] for m in range(M)) for u in range(U)])
        np.testing.assert_allclose(est.shared_counts()[:U], want, rtol=1e-10, atol=1e-12)
