"""Data from where users keep it: a CSV log of transitions (``orl data --from-csv FILE``).

Columns ``state, action, next_state`` (integer or string ids) and optionally ``reward``,
``done``, ``outcome`` (an outcome class: what happened, shared across states) and ``episode``
(ignored). The MDP's spaces come from the data and the truth; no hand-made world is needed:

- states, actions and outcome classes are the distinct ids, sorted (numbers by value); without
  an ``outcome`` column the next state itself is the outcome (K = S);
- a state is learnable if some transition leaves it; one a transition ``done`` enters ends the
  episode; the start state is the first of the first episode (``--start`` otherwise);
- the truth: ``--truth FILE`` as CSV (``state, action, next_state, prob`` and optionally
  ``reward``, ``done``) becomes the world's tables; without one the world's tables are the
  data's own smoothed frequencies and the dataset records that no truth is known, so that
  ``orl eval`` and ``orl compare`` report what can be known (CV log-likelihood, values under
  the models);
- rewards: the truth's where it gives them, else the data's mean per (state, action, next
  state), else 0;
- observations: ``--observations FILE`` (``state, f0, f1, ...``): one observed region per
  learnable state with those features; without it every state has the same (uninformative)
  observation.
"""

from __future__ import annotations

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.world.mdp import TabularWorld
from orl_cli.world.regions import RegionMap

from .dataset import Dataset

NO_TRUTH = "no truth known: the tables are the data's frequencies"


def _read_csv(path, what: str, required, optional=()):
    import pandas as pd  # here: the CSV source alone needs pandas

    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except FileNotFoundError:
        raise OrlError(f"{path}: {what} file not found") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise OrlError(
            f"{path}: not a readable CSV {what} file ({exc.__class__.__name__})"
        ) from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise OrlError(
            f"{path}: missing column(s) {', '.join(missing)} (have {', '.join(df.columns)}); "
            f"a {what} CSV needs {', '.join(required)}"
            + (f" and may have {', '.join(optional)}" if optional else "")
        )
    if df.empty:
        raise OrlError(f"{path}: the {what} file has no rows")
    return df


def _ids(values) -> list[str]:
    """Distinct ids, numbers sorted by value, then the others by text."""
    vals = sorted(set(values))
    num = [v for v in vals if _is_number(v)]
    return sorted(num, key=float) + [v for v in vals if not _is_number(v)]


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _floats(df, col: str, path, default: float = 0.0) -> np.ndarray:
    if col not in df.columns:
        return np.full(len(df), default)
    try:
        x = df[col].astype(float).to_numpy()
    except ValueError:
        raise OrlError(f"{path}: column {col!r} must hold numbers") from None
    if not np.isfinite(x).all():
        raise OrlError(f"{path}: column {col!r} has NaN or infinite values")
    return x


def _flags(df, col: str, path) -> np.ndarray:
    if col not in df.columns:
        return np.zeros(len(df), dtype=bool)
    text = df[col].str.strip().str.lower()
    bad = ~text.isin(["0", "1", "true", "false"])
    if bad.any():
        raise OrlError(
            f"{path}: column {col!r} must hold 0/1 or true/false, not {text[bad].iloc[0]!r}"
        )
    return text.isin(["1", "true"]).to_numpy()


def csv_dataset(
    path, truth=None, observations=None, gamma: float = 0.99, start=None, lam: float = 0.25
) -> Dataset:
    """A dataset (and its ``TabularWorld``) from a CSV log; see the module docstring."""
    log = _read_csv(
        path,
        "transitions",
        ("state", "action", "next_state"),
        ("reward", "done", "outcome", "episode"),
    )
    tru = (
        None
        if truth is None
        else _read_csv(
            truth, "truth", ("state", "action", "next_state", "prob"), ("reward", "done")
        )
    )
    frames = [log] if tru is None else [log, tru]
    states = _ids([v for f in frames for c in ("state", "next_state") for v in f[c]])
    actions = _ids([v for f in frames for v in f["action"]])
    sid = {s: i for i, s in enumerate(states)}
    aid = {a: i for i, a in enumerate(actions)}
    s, a, s2 = (
        log[c].map(m).to_numpy() for c, m in (("state", sid), ("action", aid), ("next_state", sid))
    )
    done = _flags(log, "done", path)
    leaving = sorted({sid[x] for f in frames for x in f["state"]})
    learnable = np.asarray(leaving, dtype=np.int64)
    li = np.full(len(states), -1)
    li[learnable] = np.arange(len(learnable))
    # outcome classes: the given ones, else the next state itself
    if "outcome" in log.columns:
        names = _ids(log["outcome"])
        k_of = log["outcome"].map({o: i for i, o in enumerate(names)}).to_numpy()
    else:
        names = list(states)
        k_of = s2
    L, A, K = len(learnable), len(actions), len(names)
    nxt = np.repeat(learnable[:, None], K, axis=1)
    if "outcome" not in log.columns:
        nxt[:] = np.arange(K)[None, :]
    else:
        seen = {}
        for x, k, y in zip(s, k_of, s2, strict=True):
            if seen.setdefault((x, k), y) != y:
                raise OrlError(
                    f"{path}: outcome {names[k]!r} leads from state {states[x]!r} to two next "
                    "states: an outcome class must say where it leads from each state"
                )
            nxt[li[x], k] = y
    ends = np.zeros((L, K), dtype=bool)
    ends_state = {y for y, d in zip(s2, done, strict=True) if d}
    for y in ends_state:
        ends[nxt == y] = True
    r_data = _floats(log, "reward", path)
    probs, rewards, known = _tables(
        tru, sid, aid, li, nxt, (L, A, K), s, a, k_of, r_data, lam, truth, ends, states
    )
    starts = s if start is None else np.array([sid.get(str(start), -1)])
    if starts[0] < 0 or li[starts[0]] < 0:
        raise OrlError(f"--start {start}: not a state that any transition leaves")
    obs, regions = _observations(observations, states, learnable, A)
    world = TabularWorld(
        len(states),
        learnable,
        nxt,
        probs,
        rewards,
        ends,
        int(starts[0]),
        gamma,
        tuple(actions),
        tuple(names),
        name=str(path).rsplit("/", 1)[-1].rsplit(".", 1)[0],
        meta={"state_ids": list(states), "truth": "given" if known else NO_TRUTH},
    )
    rewards_col = r_data if "reward" in log.columns else None
    return Dataset(
        world,
        s.astype(np.int64),
        a.astype(np.int64),
        s2.astype(np.int64),
        obs,
        regions,
        rewards_col,
    )


def _tables(tru, sid, aid, li, nxt, shape, s, a, k_of, r_data, lam, truth, ends, states):
    """(probs, rewards, truth known) of the world: the truth's, else the data's frequencies."""
    L, A, K = shape
    counts = np.zeros(shape)
    rsum = np.zeros(shape)
    np.add.at(counts, (li[s], a, k_of), 1.0)
    np.add.at(rsum, (li[s], a, k_of), r_data)
    data_r = np.where(counts > 0, rsum / np.maximum(counts, 1), 0.0)
    if tru is None:
        possible = np.zeros(shape, dtype=bool)
        possible[li[s], :, k_of] = True  # any outcome seen from a state, under any action
        probs = np.where(possible, counts + lam, 0.0)
        return probs / probs.sum(axis=2, keepdims=True), data_r, False
    ts, ta, t2 = (
        tru[c].map(m).to_numpy() for c, m in (("state", sid), ("action", aid), ("next_state", sid))
    )
    p = _floats(tru, "prob", truth)
    if (p < 0).any():
        raise OrlError(f"{truth}: column 'prob' must be non-negative")
    k = np.array(
        [
            int(np.flatnonzero(nxt[li[x]] == y)[0]) if (nxt[li[x]] == y).any() else -1
            for x, y in zip(ts, t2, strict=True)
        ]
    )
    if (k < 0).any():
        bad = int(np.flatnonzero(k < 0)[0])
        raise OrlError(
            f"{truth}: row {bad + 2}: no outcome class of the data leads from "
            f"{states[ts[bad]]!r} to {states[t2[bad]]!r}: give an 'outcome' column in the data"
        )
    probs = np.zeros(shape)
    np.add.at(probs, (li[ts], ta, k), p)
    sums = probs.sum(axis=2)
    if not np.allclose(sums, 1.0, atol=1e-6):
        i, j = np.argwhere(~np.isclose(sums, 1.0, atol=1e-6))[0]
        raise OrlError(
            f"{truth}: the probabilities of state {states[np.flatnonzero(li == i)[0]]!r}, "
            f"action {list(aid)[j]!r} sum to {sums[i, j]:.6g}, not 1: every (state, action) a "
            "transition leaves from needs its whole next-state distribution"
        )
    rewards = data_r.copy()
    if "reward" in tru.columns:
        tr = np.zeros(shape)
        np.add.at(tr, (li[ts], ta, k), _floats(tru, "reward", truth) * p)
        rewards = np.where(probs > 0, tr / np.where(probs > 0, probs, 1.0), data_r)
    done = _flags(tru, "done", truth)
    for x, y, d in zip(ts, t2, done, strict=True):
        if d:
            ends[li[x], nxt[li[x]] == y] = True
    return probs, rewards, True


def _observations(path, states, learnable, n_actions):
    """(observations, regions): one region per learnable state."""
    L = len(learnable)
    regions = RegionMap(np.repeat(np.arange(L)[:, None], n_actions, axis=1), L)
    if path is None:
        return np.zeros((L, 1)), regions
    df = _read_csv(path, "observations", ("state",))
    feats = [c for c in df.columns if c != "state"]
    if not feats:
        raise OrlError(f"{path}: give at least one feature column beside 'state'")
    by_state = dict(zip(df["state"], range(len(df)), strict=False))
    rows = [by_state.get(states[x]) for x in learnable]
    missing = [states[x] for x, r in zip(learnable, rows, strict=True) if r is None]
    if missing:
        raise OrlError(f"{path}: no row for state(s) {', '.join(map(str, missing[:5]))}")
    X = np.column_stack([_floats(df, c, path) for c in feats])
    return X[rows], regions
