"""orl_cli.utils.threads: BLAS at one thread inside fits, and the setting restored after."""

from __future__ import annotations

from threadpoolctl import threadpool_info

from orl_cli.utils.threads import one_thread


def blas_threads() -> set[int]:
    return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


def test_nested_use_restores_the_previous_setting():
    before = blas_threads()
    with one_thread():
        with one_thread():
            assert blas_threads() == {1}
        assert blas_threads() == {1}
    assert blas_threads() == before


def test_fit_runs_at_one_blas_thread_and_restores(monkeypatch):
    from orl_cli.datasets.dataset import sample_dataset
    from orl_cli.estimators import Similarity
    from orl_cli.world.files import load_world

    ds = sample_dataset(load_world(), 50, 0)
    seen = []
    est = Similarity(ds.observations, n_tasks=ds.regions.n_tasks)
    real = Similarity._estimate

    def spy(self, counts, obs):
        seen.append(blas_threads())
        return real(self, counts, obs)

    monkeypatch.setattr(Similarity, "_estimate", spy)
    before = blas_threads()
    est.fit(ds.X, ds.y)
    assert seen == [{1}] and blas_threads() == before
