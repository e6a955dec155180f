"""Start-up: `orl fit`, `orl eval` and `orl data` reach their work (reading or drawing the
data) without importing what they do not need (scikit-learn ~1.4 s, pandas ~0.4 s, SciPy
~0.2 s, matplotlib); the estimators keep scikit-learn's protocol without importing it; the CV
folds are KFold's."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from orl_cli.datasets.dataset import sample_dataset, save_dataset
from orl_cli.errors import OrlError
from orl_cli.estimators import ComponentModel, Similarity, SimilarityCV
from orl_cli.estimators.crossval import fold_indices
from orl_cli.estimators.params import Params
from orl_cli.world.files import load_world

# what each command may not have loaded when its work begins: the call that reads or draws
# its data (and, for fit, also when the fit begins)
COMMANDS = {
    "fit": (
        ["fit", "{ds}", "--method", "Comp(CV)", "--out", "{tmp}/m.parquet"],
        "orl_cli.datasets.dataset",
        "load_dataset",
        ("sklearn", "scipy", "pandas", "matplotlib", "numba"),
    ),
    "fit, at the fit": (
        ["fit", "{ds}", "--method", "Sim(CV)", "--out", "{tmp}/m.parquet"],
        "orl_cli.estimators",
        "fit_dataset",
        ("sklearn", "scipy", "pandas", "matplotlib", "numba"),
    ),
    "eval": (
        ["eval", "{ds}"],
        "orl_cli.datasets.dataset",
        "load_dataset",
        ("sklearn", "scipy.special", "scipy.stats", "pandas", "matplotlib", "numba"),
    ),
    "eval, at the metrics": (
        ["eval", "{ds}"],
        "orl_cli.planning.metrics",
        "evaluate_model",
        ("sklearn", "scipy.stats", "pandas", "matplotlib", "numba"),
    ),
    "data": (
        ["data", "--n", "50", "--out", "{tmp}/new"],
        "orl_cli.datasets.dataset",
        "sample_dataset",
        ("sklearn", "scipy", "pandas", "matplotlib", "numba"),
    ),
}

PROBE = """
import importlib, json, sys
from typer.testing import CliRunner
import orl_cli.cli as cli

class WorkBegins(Exception):
    pass

def begin(*args, **kwargs):
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in {roots})
    print(json.dumps(loaded), file=sys.__stdout__)  # CliRunner captures sys.stdout
    raise WorkBegins

setattr(importlib.import_module({module!r}), {func!r}, begin)
res = CliRunner().invoke(cli.app, {args!r})
assert isinstance(res.exception, WorkBegins), res.output
"""


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    return save_dataset(sample_dataset(load_world(), 100, 0), tmp_path_factory.mktemp("ds"))


@pytest.mark.parametrize("name", list(COMMANDS))
def test_commands_reach_their_work_without_the_heavy_libraries(name, dataset_dir, tmp_path):
    args, module, func, heavy = COMMANDS[name]
    args = [a.format(ds=dataset_dir, tmp=tmp_path) for a in args]
    roots = {h.split(".")[0] for h in heavy}
    code = textwrap.dedent(PROBE).format(roots=roots, module=module, func=func, args=args)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    assert not [h for h in heavy if h in loaded], sorted(loaded)


def test_an_em_fit_runs_the_c_loop_without_numba():
    """The compiled EM loop is a C extension (em_compiled.py): a softmax EM fit loads it and
    never numba or llvmlite (whose import and cache load cost every process about 1 s)."""
    code = (
        "import sys, numpy as np; from orl_cli.estimators.components import em_fit; "
        "rng = np.random.default_rng(0); c = rng.integers(0, 3, (1, 8, 36)).astype(float); "
        "em_fit(c, rng.normal(size=(8, 2)), 2, [1.0], seed=0); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite') "
        "or m.endswith('_emloop')))"
    )
    env = {k: v for k, v in os.environ.items() if k != "ORL_EM"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "['orl_cli.estimators._emloop']"


@pytest.mark.parametrize("n, k", [(10, 2), (23, 5), (200, 5), (7, 7)])
@pytest.mark.parametrize("seed", [0, 5, np.int64(11)])
def test_folds_are_those_of_sklearn_kfold(n, k, seed):
    from sklearn.model_selection import KFold

    ours = fold_indices(n, k, seed)
    theirs = list(KFold(n_splits=k, shuffle=True, random_state=seed).split(np.arange(n)))
    assert len(ours) == len(theirs) == k
    for (tr, te), (tr2, te2) in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(tr, tr2)
        np.testing.assert_array_equal(te, te2)


def test_folds_take_a_random_state_like_sklearn():
    from sklearn.model_selection import KFold

    ours = fold_indices(30, 3, np.random.RandomState(4))
    theirs = KFold(3, shuffle=True, random_state=np.random.RandomState(4)).split(np.arange(30))
    for (_, te), (_, te2) in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(te, te2)
    with pytest.raises(OrlError, match="random_state"):
        fold_indices(30, 3, "seven")


def test_params_repr_shows_the_changed_parameters():
    assert repr(ComponentModel()) == "ComponentModel()"
    assert (
        repr(ComponentModel(n_components=3, reg=0.1)) == "ComponentModel(n_components=3, reg=0.1)"
    )
    assert len(repr(SimilarityCV(sigmas=tuple(range(1, 500))))) == 703
    assert repr(SimilarityCV(sigmas=(1.0, 2.0))) == "SimilarityCV(sigmas=(1.0, 2.0))"


def test_set_params_names_a_bad_parameter():
    with pytest.raises(OrlError, match="invalid parameter 'sigmaa' for Similarity: use one of"):
        Similarity().set_params(sigmaa=1.0)


class _Inner(Params):
    def __init__(self, a=1):
        self.a = a


class _Outer(Params):
    def __init__(self, inner=None, b=2):
        self.inner = inner
        self.b = b


def test_nested_parameters_as_sklearn_names_them():
    from sklearn.base import clone

    est = _Outer(_Inner(3))
    assert est.get_params() == {"inner": est.inner, "inner__a": 3, "b": 2}
    assert est.get_params(deep=False) == {"inner": est.inner, "b": 2}
    est.set_params(inner__a=5, b=4)
    assert est.inner.a == 5 and est.b == 4
    twin = clone(est)
    assert twin.inner is not est.inner and twin.inner.a == 5 and twin.b == 4


def test_sklearn_sees_an_estimator_without_type():
    from sklearn.base import is_classifier, is_regressor
    from sklearn.utils import get_tags

    est = Similarity()
    assert get_tags(est).estimator_type is None
    assert not is_classifier(est) and not is_regressor(est)
