"""Everything of a sweep that could not fit, checked before its store is written."""

from __future__ import annotations

import math

from orl_cli.datasets.dataset import check_obs_dim
from orl_cli.errors import OrlError
from orl_cli.estimators.memory import fit_peak_bytes
from orl_cli.labels import TRUE_MODEL
from orl_cli.utils.limits import check_memory, check_world, dataset_peak_bytes

MAX_TASKS = 10_000_000  # a task list beyond this is a typo (runs = 1e12), whatever the memory


BYTES_PER_TASK_KEY = 256  # one (obs_dim, N, run) key of a sweep and its bookkeeping


def spec_sizes(spec) -> tuple[int, int, str]:
    """(number of tasks, transitions of the largest task, what they are) of a spec, without
    listing its tasks: an offline task draws N transitions, an online one (one agent run of
    ``steps`` steps, ``online.py``) gathers up to ``steps``."""
    if getattr(spec, "kind", "offline") == "online":
        sizes = (len(spec.obs_dims), len(spec.methods), len(spec.strategies), spec.runs)
        return math.prod(sizes), spec.steps, "obs_dims x methods x strategies x runs"
    sizes = (len(spec.obs_dims), len(spec.ns), spec.runs)
    return math.prod(sizes), max(spec.ns), "obs_dims x ns x runs"


def check_spec(spec, jobs: int = 1) -> None:
    """Everything of a sweep that could not fit: its task list, and one task (a worker's
    process: the world, the largest dataset, its methods' fits one after another) times the
    workers that run tasks at once."""
    from orl_cli.estimators import parse_method
    from orl_cli.estimators.batch import reg_paths

    n_tasks, n, how = spec_sizes(spec)
    if n_tasks > MAX_TASKS:
        raise OrlError(
            f"{spec.name}: {n_tasks} tasks ({how}) is more than orl runs in one sweep "
            f"({MAX_TASKS}): lower 'runs'"
        )
    check_memory(BYTES_PER_TASK_KEY * n_tasks, f"{spec.name}: the list of {n_tasks} tasks")
    if spec.random_size is not None:
        check_world(spec.random_size, spec.random_size, f"{spec.name}: the random world")
    world = spec.world()
    if not getattr(spec, "dataset", ""):  # a dataset's observations are as they are
        for dim in spec.obs_dims:
            try:
                check_obs_dim(world, dim)
            except OrlError as exc:
                raise OrlError(f"{spec.name}: obs_dims: {exc}") from None
    u, d = world.n_learnable, max(spec.obs_dims)
    levels = 3 if spec.obs_kind == "discrete" else 0
    fitted = [label for label in spec.methods if label != TRUE_MODEL]  # an online agent's
    paths, methods = reg_paths(fitted), [parse_method(label) for label in fitted]  # 'true'
    one = dataset_peak_bytes(world.n_states, n, u, d)  # a worker with no fit (online 'true')
    for m in methods:
        path = len(paths.get(m.label, ())) or 1
        cells = world.n_actions * world.n_outcomes
        one = max(one, fit_peak_bytes(m, world.n_states, u, u, d, n, levels, path, cells))
    workers = max(1, min(jobs, n_tasks))
    what = f"{spec.name}: one task ({n} transitions, {d}-D observations, its methods)"
    if workers > 1:
        what += f" on each of {workers} workers"
    check_memory(one * workers, what)
