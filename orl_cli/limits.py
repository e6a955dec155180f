"""Limits checked before any work starts: seeds, memory estimates of a request, worker counts.

Every check raises a one-line ``OrlError`` that names the value, the limit and how to change
it, before anything is allocated or written. Memory estimates are deliberately generous upper
bounds, measured on the arrays the code allocates (about 1.6 kB per learnable state for a
world and its planning, 170 B per sampled transition and 160 B per transition for a fit);
the limit is 80% of the memory available now (``MemAvailable``, capped by ``ulimit -v``), or
``ORL_MEMORY_LIMIT`` (e.g. ``ORL_MEMORY_LIMIT=64G``) when the user sets it.
"""

from __future__ import annotations

import math
import operator
import os
import re
import resource

from .errors import OrlError

SEED_MAX = 2**32 - 1  # what every seeded step accepts (scikit-learn's folds: MT19937)
MEMORY_ENV = "ORL_MEMORY_LIMIT"
TRUE_MODEL = "True model"  # an online agent that knows the dynamics (online.py): no fit
AVAILABLE_SHARE = 0.8
JOBS_PER_CPU = 4  # a few more workers than CPUs can hide I/O; thousands only thrash
MAX_TASKS = 10_000_000  # a task list beyond this is a typo (runs = 1e12), whatever the memory

# bytes per unit of the arrays the code allocates (measured, then rounded up)
BYTES_PER_STATE = 2048  # World arrays, the sparse model and policy iteration
BYTES_PER_CELL = 128  # reading and validating a layout (the reachability search)
BYTES_PER_TRANSITION = 256  # sampling a dataset (170 B) or holding one
FIT_BYTES_PER_TRANSITION = 256  # X, y, folds and counts of a fit (160 B measured)
BYTES_PER_TASK_KEY = 256  # one (obs_dim, N, run) key of a sweep and its bookkeeping
FLOAT = 8

_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
_SIZE = re.compile(r"([0-9]+(?:\.[0-9]+)?)\s*([KMGT]?)I?B?", re.IGNORECASE)


# --- seeds ---------------------------------------------------------------------------------
def check_seed(value, name: str = "--seed", maximum: int | None = SEED_MAX) -> int:
    """``value`` as a seed, or the one message every command and spec key gives.

    ``maximum`` None: any non-negative integer (what NumPy's SeedSequence takes; library
    functions that only seed one, such as ``sample_dataset``, accept 128-bit seeds).
    """
    try:  # Python and NumPy integers; not bool, not floats
        seed = operator.index(value) if not isinstance(value, bool) else None
    except TypeError:
        seed = None
    if seed is None or seed < 0 or (maximum is not None and seed > maximum):
        rule = (
            "a non-negative whole number"
            if maximum is None
            else (f"a whole number from 0 to {SEED_MAX} (2**32 - 1)")
        )
        raise OrlError(f"{name} {value!r}: a seed must be {rule}")
    return seed


# --- memory --------------------------------------------------------------------------------
def parse_size(text: str) -> int:
    """Bytes of a size such as ``512M``, ``8G``, ``1.5T`` or ``1000000`` (binary units)."""
    m = _SIZE.fullmatch(text.strip())
    if not m:
        raise OrlError(
            f"{MEMORY_ENV}={text!r} is not a size: give bytes or a number with K, M, G or T "
            f"(e.g. {MEMORY_ENV}=16G)"
        )
    return int(float(m.group(1)) * _UNITS[m.group(2).upper()])


def _available() -> int:
    """Memory available to this process now: MemAvailable (or physical memory), capped by
    the address-space limit (``ulimit -v``)."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (OSError, ValueError, AttributeError):
            avail = 2**63 - 1
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return avail if soft == resource.RLIM_INFINITY else min(avail, soft)


def memory_limit() -> int:
    """The limit of every memory check: ``ORL_MEMORY_LIMIT`` if set, else AVAILABLE_SHARE of
    what is available (the rest for the system and for what the estimates leave out)."""
    text = os.environ.get(MEMORY_ENV)
    return parse_size(text) if text else int(AVAILABLE_SHARE * _available())


def format_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1024 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PB"  # pragma: no cover


def check_memory(nbytes: float, what: str) -> None:
    """Refuse a request whose estimate exceeds the memory limit, naming both and the fix."""
    limit = memory_limit()
    if nbytes > limit:
        source = MEMORY_ENV if os.environ.get(MEMORY_ENV) else "80% of the memory available"
        raise OrlError(
            f"{what} needs about {format_bytes(nbytes)} of memory, more than {source} "
            f"({format_bytes(limit)}): ask for less, or set {MEMORY_ENV} (e.g. "
            f"{MEMORY_ENV}=64G) if the machine has more"
        )


def layout_bytes(n_cells: int) -> int:
    return BYTES_PER_CELL * n_cells


def world_bytes(n_states: int) -> int:
    return BYTES_PER_STATE * n_states


def check_world(height: int, width: int, what: str = "the world") -> None:
    """A world of height x width cells: its arrays, its planning and its layout checks."""
    cells = height * width
    check_memory(world_bytes(cells) + layout_bytes(cells), f"{what} ({height}x{width} cells)")


def check_layout_file(n_bytes: int, what: str) -> None:
    """A layout file of n_bytes (one byte per cell at least), before it is read."""
    check_memory(layout_bytes(n_bytes) + world_bytes(n_bytes), what)


def dataset_bytes(n: int, n_regions: int, obs_dim: int) -> int:
    """Sampling (or loading) n transitions and n_regions observation vectors of obs_dim."""
    return BYTES_PER_TRANSITION * n + 4 * FLOAT * n_regions * obs_dim


def check_dataset(n: int, n_regions: int, obs_dim: int) -> None:
    """Refuse sampling a dataset that could not fit."""
    what = f"a dataset of {n} transitions and {n_regions} regions x {obs_dim} observations"
    check_memory(dataset_bytes(n, n_regions, obs_dim), what)


def fit_bytes(
    method, n_regions: int, n_tasks: int, obs_dim: int, n: int, levels: int = 3, path: int = 1
):
    """Peak bytes of fitting ``method`` (a parsed ``Method``) on n transitions; ``path``: the
    Comp(M) methods of its reg path, fitted in one EM loop (``estimators/batch.py``).

    n_regions observed regions of obs_dim features (integer levels 0..levels-1 when the
    observations are discrete), n_tasks tasks in all (regions plus pairs in no region). CV
    methods count their folds and grids (the label's, else DESIGN.md's).
    """
    from .estimators import ComponentCV, ComponentModel, Similarity, SimilarityCV
    from .estimators.crossval import M_GRID, N_FOLDS, REG_GRID, SIGMA_GRID

    cls, p = method.cls, method.params
    k = int(p.get("n_folds", N_FOLDS))
    folds = k + 1 if cls in (ComponentCV, SimilarityCV) else 1  # the folds and the refit
    table = 36 * FLOAT * n_tasks  # one (n_tasks, 4, 9) table
    total = FIT_BYTES_PER_TRANSITION * n + 4 * folds * table
    kernel = 3 * FLOAT * n_regions**2  # the (U, U) kernel of Sim and its cdist temporaries
    if cls is SimilarityCV:
        total += 2 * len(p.get("sigmas", SIGMA_GRID)) * k * table + kernel
    elif cls is Similarity:
        total += kernel
    elif cls is ComponentCV:
        ms, regs = p.get("n_components_grid", M_GRID), p.get("regs", REG_GRID)
        total += 2 * len(ms) * len(regs) * k * table  # every candidate's fold tables
        n_init = 10
        total += max(
            em_bytes(int(m), n_regions, obs_dim, k * len(regs) * n_init, levels) for m in ms
        )
    elif cls is ComponentModel:
        total += em_bytes(int(p["n_components"]), n_regions, obs_dim, 10 * path, levels)
    return total


def em_bytes(m: int, n_regions: int, obs_dim: int, problems: int, levels: int) -> int:
    """EM of M components over ``problems`` (folds x grid points x restarts) at once."""
    u, b = n_regions, problems
    total = 12 * FLOAT * b * m * u  # responsibilities, joint, gates and their temporaries
    if levels:  # Naive Bayes gating: one-hot levels and the alpha tables
        total += FLOAT * u * obs_dim * levels + 6 * FLOAT * b * m * obs_dim * levels
    k, d = m - 1, obs_dim + 1  # softmax gating: the reduced Newton system per problem
    total += 4 * FLOAT * b * (k * d) ** 2 + 2 * FLOAT * b * k * k * u + FLOAT * u * d * d
    return total


def check_fit(dataset, method, path: int = 1) -> None:
    """Refuse a fit whose estimate exceeds the memory limit (before it allocates); ``path``
    as in ``fit_bytes``."""
    obs = dataset.observations
    discrete = obs.dtype.kind in "iu"
    levels = int(obs.max()) + 1 if discrete and obs.size else 0
    need = fit_bytes(
        method,
        dataset.regions.n_regions,
        dataset.regions.n_tasks,
        obs.shape[1],
        dataset.n,
        levels,
        path,
    )
    what = f"fitting {method.label} on {dataset.n} transitions"
    if path > 1:
        what += f" (with the {path - 1} other Comp(M) of its reg path, in one EM loop)"
    check_memory(need, what)


def spec_sizes(spec) -> tuple[int, int, str]:
    """(number of tasks, transitions of the largest task, what they are) of a spec, without
    listing its tasks: an offline task draws N transitions, an online one (one agent run of
    ``steps`` steps, ``online_spec.py``) gathers up to ``steps``."""
    if getattr(spec, "kind", "offline") == "online":
        sizes = (len(spec.obs_dims), len(spec.methods), len(spec.strategies), spec.runs)
        return math.prod(sizes), spec.steps, "obs_dims x methods x strategies x runs"
    sizes = (len(spec.obs_dims), len(spec.ns), spec.runs)
    return math.prod(sizes), max(spec.ns), "obs_dims x ns x runs"


def check_spec(spec, jobs: int = 1) -> None:
    """Everything of a sweep that could not fit: its task list, and one task (the world, the
    largest dataset, every method's fit) times the workers that run tasks at once."""
    from .estimators import parse_method
    from .estimators.batch import reg_paths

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
    u, d = world.n_learnable, max(spec.obs_dims)
    levels = 3 if spec.obs_kind == "discrete" else 0
    fitted = [label for label in spec.methods if label != TRUE_MODEL]  # an online agent's
    paths, methods = reg_paths(fitted), [parse_method(label) for label in fitted]  # 'true'
    sizes = [fit_bytes(m, u, u, d, n, levels, len(paths.get(m.label, ())) or 1) for m in methods]
    fits = max(sizes, default=0)
    one = world_bytes(world.n_states) + dataset_bytes(n, u, d) + fits
    workers = max(1, min(jobs, n_tasks))
    what = f"{spec.name}: one task ({n} transitions, {d}-D observations, its methods)"
    if workers > 1:
        what += f" on each of {workers} workers"
    check_memory(one * workers, what)


# --- workers -------------------------------------------------------------------------------
def max_jobs() -> int:
    return JOBS_PER_CPU * (os.cpu_count() or 1)


def check_jobs(jobs: int) -> int:
    """``--jobs`` within 1 .. JOBS_PER_CPU x the CPU count (more only thrashes the machine)."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise OrlError(f"--jobs {jobs}: give at least 1")
    cap = max_jobs()
    if jobs > cap:
        raise OrlError(
            f"--jobs {jobs}: at most {cap} ({JOBS_PER_CPU} per CPU, {os.cpu_count() or 1} "
            f"CPUs here); more workers only slow the machine down"
        )
    return jobs


def workers_for(jobs: int, n_todo: int) -> int:
    """Workers worth starting: never more than the tasks left to run."""
    return max(1, min(jobs, n_todo))
