"""Input validation of the estimators, worded as scikit-learn words it.

``X`` rows are transitions ``(task, action)``: two integer columns, ids from 0, actions
0..3; ``y`` is the outcome index 0..8. Generic problems (sparse or complex data, NaN or
infinity, an empty X, a 1-D X) get scikit-learn's own messages from ``check_array``, so that
``sklearn.utils.estimator_checks`` recognises them; problems proper to transitions get ours.
Every error is an ``OrlError`` (the CLI's one-line errors), of the type scikit-learn raises.
"""

from __future__ import annotations

import numpy as np
from sklearn.exceptions import NotFittedError as SklearnNotFittedError
from sklearn.utils.validation import (
    check_array,
    check_consistent_length,
    column_or_1d,
    validate_data,
)

from ..errors import OrlError
from ..worlds import N_ACTIONS, N_OUTCOMES

X_COLUMNS = ("task", "action")


class NotFittedError(OrlError, SklearnNotFittedError):
    """``predict_proba`` before ``fit``: scikit-learn's NotFittedError, and an OrlError."""


class InputTypeError(OrlError, TypeError):
    """Input of a kind the estimators cannot take (sparse, dict entries): a TypeError, as in
    scikit-learn, and an OrlError."""


def _sklearn_checked(func, *args, **kwargs):
    """``func(*args, **kwargs)`` with scikit-learn's ValueError/TypeError as one-line
    OrlErrors."""
    try:
        return func(*args, **kwargs)
    except OrlError:
        raise
    except TypeError as exc:
        raise InputTypeError(" ".join(str(exc).split())) from None
    except ValueError as exc:
        raise OrlError(" ".join(str(exc).split())) from None


def _as_array(value, name: str, ensure_2d: bool) -> np.ndarray:
    if ensure_2d and np.ndim(value) == 1:  # check_array would print every value
        raise OrlError(
            f"Expected 2D array, got 1D array instead: {name} has shape {np.shape(value)}; "
            "give one row (task, action) per transition"
        )
    return _sklearn_checked(
        check_array,
        value,
        accept_sparse=False,
        dtype="numeric",
        ensure_2d=ensure_2d,
        ensure_min_samples=0,  # no transitions is a valid dataset (every estimate the prior)
        input_name=name,
    )


def check_X(est, X, reset: bool) -> np.ndarray:
    """(n, 2) int64 transitions. At fit (``reset``) sets ``n_features_in_`` (and
    ``feature_names_in_`` for a DataFrame) once X is valid; afterwards checks X against them
    first, as scikit-learn's ``validate_data`` does."""
    arr = _as_array(X, "X", ensure_2d=True)
    if not reset:
        _sklearn_checked(validate_data, est, X, reset=False, skip_check_array=True)
    if arr.size and arr.min() < 0:  # the positive_only tag's wording
        raise OrlError(
            "Negative values in data passed to X: task and action ids must not be negative"
        )
    if arr.shape[1] != len(X_COLUMNS):
        raise OrlError(
            f"X has n_features = {arr.shape[1]} (shape {arr.shape}), but {type(est).__name__} "
            "takes 2 columns, task and action: one row per transition"
        )
    if arr.size and np.any(arr % 1):
        raise OrlError("X must hold integer task and action ids")
    arr = arr.astype(np.int64)
    if arr.size and arr[:, 1].max() >= N_ACTIONS:
        raise OrlError(f"X column 'action' must be in 0..{N_ACTIONS - 1}")
    if reset:
        _sklearn_checked(validate_data, est, X, reset=True, skip_check_array=True)
    return arr


def require_y(est, y):
    """scikit-learn's error for a missing y (checked first, as ``validate_data`` does)."""
    if y is None:
        raise OrlError(
            f"This {type(est).__name__} estimator requires y to be passed, but the target y "
            "is None: give the outcome (0..8) of every transition"
        )


def check_y(est, y, n: int) -> np.ndarray:
    """(n,) int64 outcome indices 0..8."""
    require_y(est, y)
    arr = _as_array(y, "y", ensure_2d=False)
    arr = _sklearn_checked(column_or_1d, arr, warn=True)
    _sklearn_checked(check_consistent_length, np.empty(n), arr)
    if arr.size and (np.any(arr % 1) or arr.min() < 0 or arr.max() >= N_OUTCOMES):
        raise OrlError(f"y must hold outcome indices 0..{N_OUTCOMES - 1}")
    return arr.astype(np.int64)


def check_fitted(est):
    """scikit-learn's NotFittedError (an OrlError too) unless ``est`` is fitted."""
    if not est.__sklearn_is_fitted__():
        raise NotFittedError(
            f"This {type(est).__name__} instance is not fitted yet: call fit(X, y) first"
        )


class ArraySummary:
    """Stands for an array in an estimator's repr: its shape and dtype, not its values."""

    def __init__(self, array):
        a = np.asarray(array)
        self.text = f"<array of shape {a.shape}, dtype {a.dtype}>"

    def __repr__(self):
        return self.text
