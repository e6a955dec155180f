"""orl: Observational Reinforcement Learning.

The names a user needs are lifted here, and imported only when first used (PEP 562), so that
``import orl_cli`` and the CLI's start-up stay fast::

    import orl_cli

    world = orl_cli.load_world()
    ds = orl_cli.sample_dataset(world, n=200, seed=0, obs_dim=2)
    probs, est = orl_cli.fit_dataset(ds, "Comp(CV)", seed=0)
    orl_cli.evaluate_model(world, probs)

The rooms of the package, each importing only those below it:
``cli > figures > report > experiments > store > online | gym > estimators > datasets >
planning > world > labels | utils > errors | version``.
"""

from __future__ import annotations

import importlib

from .version import __version__

# public name -> the module that defines it
_LIFTED = {
    "World": "world.worlds",
    "load_world": "world.files",
    "random_layout": "world.layouts",
    "Dataset": "datasets.dataset",
    "sample_dataset": "datasets.dataset",
    "load_dataset": "datasets.dataset",
    "save_dataset": "datasets.dataset",
    "ComponentModel": "estimators",
    "ComponentCV": "estimators",
    "Similarity": "estimators",
    "SimilarityCV": "estimators",
    "SingleTask": "estimators",
    "Pooled": "estimators",
    "MethodFits": "estimators",
    "fit_dataset": "estimators",
    "parse_method": "estimators",
    "evaluate_model": "planning.metrics",
    "kl_divergence": "planning.metrics",
    "load_spec": "experiments.specs",
    "load_specs": "experiments.specs",
    "run_sweep": "experiments.sweep",
    "ResultStore": "store.results",
    "OrlError": "errors",
}

__all__ = ["__version__", *_LIFTED]


def __getattr__(name: str):
    if name in _LIFTED:
        value = getattr(importlib.import_module(f".{_LIFTED[name]}", __name__), name)
        globals()[name] = value  # once: later lookups do not come here
        return value
    raise AttributeError(f"module 'orl_cli' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_LIFTED})
