"""A model as dense arrays for other MDP libraries (QuantEcon, pymdptoolbox) or plain NumPy.

The exported MDP has ``S = n_learnable + 1`` states: the learnable states in ascending id
(index ``i`` is ``world.learnable_states[i]``), then one absorbing state standing for every
terminal cell (index ``S - 1``). Mass that enters a terminal cell goes to the absorbing state,
which loops on itself with reward 0 under every action; ``R[s, a]`` is the expected reward
``sum_s' P(s'|s,a) R(s, a, s')`` of a step (``world.outcome_rewards``, or the rewards estimated
from a dataset's reward column: those the planner uses). The value of
a policy from index ``start`` is then orl's value from S (``orl_cli.planning.solve``).

Files are NumPy ``.npz`` archives (compressed, no pickle: ``np.load(FILE)`` reads them with
``allow_pickle=False``); the layouts are in docs/formats.md.
"""

from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.atomic import mkstemp_beside
from orl_cli.utils.limits import check_memory
from orl_cli.version import __version__
from orl_cli.world.terrains import ACTIONS
from orl_cli.world.worlds import World

from .solve import sparse_model

EXPORT_FORMATS = ("quantecon", "mdptoolbox", "npz")
EXPORT_SCHEMA_VERSION = 1
FLOAT_BYTES = np.dtype(np.float64).itemsize
UNKNOWN_MEMORY_LIMIT = 2**31  # when the available memory cannot be read


@dataclass(frozen=True, eq=False)
class DenseMDP:
    """A finite MDP as dense arrays (QuantEcon's layout).

    Attributes
    ----------
    Q : ndarray, shape (S, A, S)
        ``Q[s, a, s']`` transition probabilities; every row sums to 1.
    R : ndarray, shape (S, A)
        Expected reward of taking ``a`` in ``s``.
    gamma : float
        Discount factor.
    state_ids : ndarray of int64, shape (S,)
        The world's state id of each index; -1 for the absorbing state.
    absorbing : int
        Index of the absorbing state (``S - 1``).
    start : int
        Index of S.
    actions : tuple of str
        The world's action names.
    """

    Q: np.ndarray
    R: np.ndarray
    gamma: float
    state_ids: np.ndarray
    absorbing: int
    start: int
    actions: tuple[str, ...] = ACTIONS

    @property
    def n_states(self) -> int:
        return self.Q.shape[0]


def dense_nbytes(world: World) -> int:
    """Bytes of the float64 (S, A, S) transition array of ``world``'s export."""
    n = world.n_learnable + 1
    return n * world.n_actions * n * FLOAT_BYTES


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (else the free physical pages), or None."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    with contextlib.suppress(AttributeError, OSError, ValueError):
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return None


def default_max_bytes() -> int:
    """Half the available memory: the compressed write needs room beside the array."""
    free = available_memory()
    return free // 2 if free else UNKNOWN_MEMORY_LIMIT


def check_dense_size(world: World, max_bytes: int | None = None) -> int:
    """Refuse (OrlError naming the size in bytes) an export that would not fit in memory:
    more than ``max_bytes`` (default half the available memory), or, whatever ``max_bytes``
    says, more than every memory check's limit (``utils/limits.py``: ``ulimit -v`` and
    ``ORL_MEMORY_LIMIT`` included)."""
    limit = default_max_bytes() if max_bytes is None else int(max_bytes)
    need = dense_nbytes(world)
    if need > limit:
        n = world.n_learnable + 1
        origin = "half the available memory" if max_bytes is None else "--max-bytes"
        raise OrlError(
            f"a dense export of this world needs a ({n}, {world.n_actions}, {n}) float64 "
            f"transition array of {need} bytes, more than the {limit} bytes allowed ({origin}): "
            "plan on the sparse model with 'orl plan' instead, or raise --max-bytes if the memory "
            "is there"
        )
    n = world.n_learnable + 1
    check_memory(need, f"a dense export of this world (a ({n}, {world.n_actions}, {n}) array)")
    return need


def dense_mdp(
    world: World,
    outcome_probs: np.ndarray,
    max_bytes: int | None = None,
    rewards: np.ndarray | None = None,
) -> DenseMDP:
    """The dense MDP of a model of displacement probabilities, absorbing state last.

    Parameters
    ----------
    world : World
        Geometry, rewards, terminals and gamma.
    outcome_probs : ndarray, shape (n_learnable, 4, 9)
        The model (``world.true_outcome_probs`` for the truth).
    max_bytes : int, optional
        Refuse when the (S, 4, S) array needs more bytes (default: half the available memory).
    rewards : ndarray, shape (n_learnable, 4, 9), optional
        Rewards of the outcomes (default: the world's; else an estimate,
        ``orl_cli.planning.rewards``).
    """
    check_dense_size(world, max_bytes)
    n = world.n_learnable
    A = world.n_actions
    probs = np.asarray(outcome_probs, dtype=float).reshape(n, A, -1)
    # the column of each outcome: its learnable index, or the absorbing state for terminals
    col = np.where(world.outcome_terminal, n, world.learnable_index[world.outcome_next_state])
    Q = np.zeros((n + 1, A, n + 1))
    li, a, o = np.nonzero(probs > 0)
    np.add.at(Q, (li, a, col[li, o]), probs[li, a, o])
    Q[n, :, n] = 1.0
    R = np.zeros((n + 1, A))
    R[:n] = sparse_model(world, probs, rewards).r.reshape(n, A)  # as the planner
    ids = np.append(world.learnable_states, -1).astype(np.int64)
    start = int(world.learnable_index[world.start])
    return DenseMDP(Q, R, world.gamma, ids, n, start, tuple(world.action_names))


def export_arrays(mdp: DenseMDP, fmt: str, meta: dict | None = None) -> dict[str, np.ndarray]:
    """The named arrays of one export format, plus the metadata every format carries."""
    if fmt == "quantecon":  # DiscreteDP(R, Q, beta)
        arrays = {"R": mdp.R, "Q": mdp.Q, "beta": np.float64(mdp.gamma)}
    elif fmt == "mdptoolbox":  # mdptoolbox.mdp.*(P, R, discount)
        arrays = {"P": mdp.Q.transpose(1, 0, 2), "R": mdp.R, "discount": np.float64(mdp.gamma)}
    elif fmt == "npz":
        arrays = {"transitions": mdp.Q, "rewards": mdp.R}
    else:
        raise OrlError(f"unknown export format {fmt!r}: use one of {', '.join(EXPORT_FORMATS)}")
    info = {"schema_version": EXPORT_SCHEMA_VERSION, "format": fmt, "version": __version__}
    return {
        **arrays,
        "gamma": np.float64(mdp.gamma),
        "state_ids": mdp.state_ids,
        "absorbing": np.int64(mdp.absorbing),
        "start": np.int64(mdp.start),
        "actions": np.array(mdp.actions),
        "meta": np.array(json.dumps({**info, **(meta or {})}, sort_keys=True)),
    }


def write_export(
    path: Path,
    world: World,
    outcome_probs: np.ndarray,
    fmt: str,
    max_bytes: int | None = None,
    rewards: np.ndarray | None = None,
    meta: dict | None = None,
) -> DenseMDP:
    """Write the model in format ``fmt`` to ``path`` (atomically); returns the dense MDP.

    ``meta`` (e.g. ``model``, ``method``, ``params``) goes into the file's ``meta`` JSON with the
    world fingerprint.
    """
    if fmt not in EXPORT_FORMATS:
        raise OrlError(f"unknown export format {fmt!r}: use one of {', '.join(EXPORT_FORMATS)}")
    path = Path(path)
    if not path.parent.is_dir():
        raise OrlError(f"cannot write {path}: directory {path.parent} does not exist")
    mdp = dense_mdp(world, outcome_probs, max_bytes, rewards)
    arrays = export_arrays(mdp, fmt, {**(meta or {}), "world": world.fingerprint})
    try:  # a read-only file system refuses the temporary file already
        fd, tmp = mkstemp_beside(path)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as fh:  # a file object: savez keeps the name as given
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)
    except OSError as exc:
        raise OrlError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        Path(tmp).unlink(missing_ok=True)
    return mdp


def read_export(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an export file (no pickle), ``meta`` decoded to a dict."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise OrlError(f"{path}: not a readable .npz export ({exc.__class__.__name__})") from None
    if "meta" not in arrays:
        raise OrlError(f"{path}: no 'meta' array: not an orl export")
    arrays["meta"] = json.loads(str(arrays["meta"]))
    return arrays


__all__ = [
    "DenseMDP",
    "EXPORT_FORMATS",
    "check_dense_size",
    "dense_mdp",
    "dense_nbytes",
    "export_arrays",
    "read_export",
    "write_export",
]
