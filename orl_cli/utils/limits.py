"""Limits checked before any work starts: seeds, memory estimates of a request, worker counts.

Every check raises a one-line ``OrlError`` that names the value, the limit and how to change
it, before anything is allocated or written. Memory estimates are upper bounds measured on
the arrays the code allocates (about 3 kB per learnable state for a world and its planning,
170 B per sampled transition and 160 B per transition for a fit), kept within 0.8-3x of the
measured peaks by ``benchmarks/memory_estimates.py``; the limit is 80% of the memory available
now (``MemAvailable``, capped by what ``ulimit -v`` leaves of the address space), or
``ORL_MEMORY_LIMIT`` (e.g. ``ORL_MEMORY_LIMIT=64G``) when the user sets it.
"""

from __future__ import annotations

import math
import operator
import os
import re
import resource

from orl_cli.errors import OrlError

SEED_MAX = 2**32 - 1  # what every seeded step accepts (scikit-learn's folds: MT19937)
MEMORY_ENV = "ORL_MEMORY_LIMIT"
AVAILABLE_SHARE = 0.8
JOBS_PER_CPU = 4  # a few more workers than CPUs can hide I/O; thousands only thrash

# bytes per unit of the arrays the code allocates (measured, then rounded up)
# World arrays, the sparse model and policy iteration's exact solves, whose LU fill grows as
# n log n: 1.9 kB of RSS and 3.3 kB of address space (what ulimit -v counts) per state
# measured on 800x800 worlds; orl world show's estimate / peak is 1.5 at 400x400
# (benchmarks/memory_estimates.py)
BYTES_PER_STATE = 3072
BYTES_PER_CELL = 128  # reading and validating a layout (the reachability search)
BYTES_PER_TRANSITION = 256  # sampling a dataset (170 B) or holding one
FIT_BYTES_PER_TRANSITION = 256  # X, y, folds and counts of a fit (160 B measured)
FLOAT = 8
# a process before its work: the interpreter, NumPy, pyarrow and orl's modules (140-150 MB of
# RSS measured for orl data and orl fit on the smallest worlds); counted once per process
PROCESS_BYTES = 160 * 2**20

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
    what is left of the address-space limit (``ulimit -v``)."""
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
    if soft == resource.RLIM_INFINITY:
        return avail
    return min(avail, max(soft - _address_space(), 0))


def _address_space() -> int:
    """Bytes of address space this process already holds (what ``ulimit -v`` counts: its
    libraries, thread stacks and arenas as well as its data), 0 where /proc does not say."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0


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


def world_peak_bytes(n_cells: int) -> int:
    """Peak bytes of a whole process (``orl world show``) that reads a world of n_cells and
    plans its optimal policy exactly (what ``check_world`` asks of the memory available, plus
    the process)."""
    return PROCESS_BYTES + world_bytes(n_cells) + layout_bytes(n_cells)


def check_layout_file(n_bytes: int, what: str) -> None:
    """A layout file of n_bytes (one byte per cell at least), before it is read."""
    check_memory(layout_bytes(n_bytes) + world_bytes(n_bytes), what)


def dataset_bytes(n: int, n_regions: int, obs_dim: int) -> int:
    """Sampling (or loading) n transitions and n_regions observation vectors of obs_dim."""
    return BYTES_PER_TRANSITION * n + 4 * FLOAT * n_regions * obs_dim


def dataset_peak_bytes(n_states: int, n: int, n_regions: int, obs_dim: int) -> int:
    """Peak bytes of a whole process (``orl data``) that builds a world of n_states and
    samples n transitions in it (the checks ask only for what they add: the process exists)."""
    return PROCESS_BYTES + world_bytes(n_states) + dataset_bytes(n, n_regions, obs_dim)


def check_dataset(n: int, n_regions: int, obs_dim: int) -> None:
    """Refuse sampling a dataset that could not fit."""
    what = f"a dataset of {n} transitions and {n_regions} regions x {obs_dim} observations"
    check_memory(dataset_bytes(n, n_regions, obs_dim), what)


# --- numbers float64 and the planner can compute ------------------------------------------
MAGNITUDE_MAX = 1e100  # rewards, observations, their means and spreads: their squares, and
# sums of any number of them, fit in float64 (up to 1.8e308), so no value or fit turns NaN
GAMMA_MAX = 0.999999  # 1 - 1e-6: (I - gamma P) stays well conditioned for the exact solve
PLAN_TIE_TOL = 1e-9  # planning.solve.TIE_TOL (tests/test_bad_inputs_more.py keeps them equal)
PLAN_ACCURACY = 1e-3  # the largest error of a planned value, relative to the largest |reward|


def check_magnitude(value: float, what: str, fix: str = "rescale the world") -> float:
    """``value`` if it is finite and at most MAGNITUDE_MAX in magnitude, else a one-line error."""
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float64
        v = math.inf
    if not (abs(v) <= MAGNITUDE_MAX):  # also NaN
        raise OrlError(
            f"{what} = {v:g} is too large to compute with in float64: give a finite number "
            f"of magnitude at most {MAGNITUDE_MAX:g} ({fix})"
        )
    return v


def gamma_bound(reward_scale: float) -> float:
    """The largest gamma whose plans are exact to PLAN_ACCURACY x ``reward_scale`` (the largest
    |reward|): near-ties within PLAN_TIE_TOL can cost up to PLAN_TIE_TOL / (1 - gamma) of
    value, and the exact solve needs 1 - gamma >= 1 - GAMMA_MAX. Negative: no gamma is."""
    if reward_scale <= 0:
        return GAMMA_MAX
    return min(GAMMA_MAX, 1.0 - PLAN_TIE_TOL / (PLAN_ACCURACY * reward_scale))


def check_gamma(gamma: float, reward_scale: float = 1.0) -> float:
    """A discount factor planning solves correctly for rewards up to ``reward_scale``."""
    bound = gamma_bound(reward_scale)
    if not 0.0 <= gamma < 1.0:
        fix = f": give gamma <= {bound:.10g}" if bound >= 0 else ""
        raise OrlError(f"gamma = {gamma} must satisfy 0 <= gamma < 1{fix}")
    if bound < 0:
        least = PLAN_TIE_TOL / PLAN_ACCURACY
        raise OrlError(
            f"the rewards (largest magnitude {reward_scale:g}) are too small to plan with: "
            f"plans break ties within {PLAN_TIE_TOL:g}, so give rewards of magnitude "
            f"{least:g} or more (scale them up)"
        )
    if gamma > bound:
        raise OrlError(
            f"gamma = {gamma} is too close to 1 to plan with exactly (rewards up to "
            f"{reward_scale:g}): give gamma <= {bound:.10g}"
        )
    return float(gamma)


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


def is_int(v) -> bool:
    """A whole number, not a bool (bool is an int subclass: TOML ``runs = true`` is not 1)."""
    return isinstance(v, int) and not isinstance(v, bool)
