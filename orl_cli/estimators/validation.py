"""Input validation of the estimators, worded as scikit-learn words it.

``X`` rows are transitions ``(task, action)``: two integer columns, ids from 0, actions
0..3; ``y`` is the outcome index 0..8. Generic problems (sparse or complex data, NaN or
infinity, an empty X, a 1-D X, a y of another length) get the messages of scikit-learn's
``check_array`` and ``validate_data``, so that ``sklearn.utils.estimator_checks`` recognises
them; problems proper to transitions get ours. Every error is an ``OrlError`` (the CLI's
one-line errors), a TypeError too where scikit-learn raises one.

Nothing here imports scikit-learn (about 1.4 s at start-up): ``NotFittedError`` becomes a
subclass of scikit-learn's own the first time it is needed (``not_fitted_error``).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

X_COLUMNS = ("task", "action")


class InputTypeError(OrlError, TypeError):
    """Input of a kind the estimators cannot take (sparse, non-numeric entries): a
    TypeError, as in scikit-learn, and an OrlError."""


@functools.cache
def not_fitted_error() -> type:
    """``NotFittedError``: scikit-learn's NotFittedError (a ValueError and AttributeError)
    and an OrlError, so that scikit-learn and the CLI both recognise it. Made on first use,
    so that importing the estimators does not import scikit-learn."""
    from sklearn.exceptions import NotFittedError as SklearnNotFittedError

    class NotFittedError(OrlError, SklearnNotFittedError):
        """``predict_proba`` before ``fit``."""

    NotFittedError.__module__ = __name__
    return NotFittedError


def __getattr__(name):  # validation.NotFittedError, made on first use
    if name == "NotFittedError":
        return not_fitted_error()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _numeric(value, name: str, ensure_2d: bool) -> np.ndarray:
    """``value`` as a finite numeric array, or check_array's error for it."""
    if hasattr(value, "tocsr") or type(value).__module__.startswith("scipy.sparse"):
        raise InputTypeError(
            f"Sparse data was passed for {name}, but dense data is required. Use '.toarray()' "
            "to convert to a dense numpy array."
        )
    arr = np.asarray(value)
    if np.iscomplexobj(arr):
        raise OrlError(f"Complex data not supported: {name} must hold real numbers")
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            cls = InputTypeError if isinstance(exc, TypeError) else OrlError
            raise cls(f"{name} must be numeric: {' '.join(str(exc).split())}") from None
    if ensure_2d and arr.ndim != 2:
        raise OrlError(
            f"Expected 2D array, got {arr.ndim}D array instead: {name} has shape {arr.shape}; "
            "give one row (task, action) per transition"
        )
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        what = (
            "NaN" if np.isnan(arr).any() else "infinity or a value too large for dtype('float64')"
        )
        raise OrlError(f"Input {name} contains {what}.")
    if ensure_2d and arr.shape[1] == 0:
        raise OrlError(
            f"Found array with 0 feature(s) (shape={arr.shape}) while a minimum of 1 is required."
        )
    return arr


def _feature_names(X) -> np.ndarray | None:
    """A DataFrame's column names, when they are all strings (scikit-learn's rule)."""
    cols = getattr(X, "columns", None)
    if cols is None or not all(isinstance(c, str) for c in cols):
        return None
    return np.asarray(list(cols), dtype=object)


def _check_feature_names(est, X) -> None:
    """After fit: X's column names against ``feature_names_in_``, as scikit-learn does."""
    fitted, names = getattr(est, "feature_names_in_", None), _feature_names(X)
    if fitted is None and names is not None:
        warnings.warn(
            f"X has feature names, but {type(est).__name__} was fitted without feature names",
            UserWarning,
            stacklevel=4,
        )
    elif fitted is not None and names is None:
        warnings.warn(
            f"X does not have valid feature names, but {type(est).__name__} was fitted with "
            "feature names",
            UserWarning,
            stacklevel=4,
        )
    elif fitted is not None and list(names) != list(fitted):
        raise OrlError(
            f"The feature names should match those that were passed during fit: "
            f"{', '.join(fitted)} (X has {', '.join(names)})"
        )


def check_X(est, X, reset: bool) -> np.ndarray:
    """(n, 2) int64 transitions. At fit (``reset``) sets ``n_features_in_`` (and
    ``feature_names_in_`` for a DataFrame) once X is valid; afterwards checks X against
    them first, as scikit-learn's ``validate_data`` does."""
    arr = _numeric(X, "X", ensure_2d=True)
    if not reset:
        if arr.shape[1] != est.n_features_in_:
            raise OrlError(
                f"X has {arr.shape[1]} features, but {type(est).__name__} is expecting "
                f"{est.n_features_in_} features as input."
            )
        _check_feature_names(est, X)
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
    n_actions = int(getattr(est, "n_actions", N_ACTIONS))
    if arr.size and arr[:, 1].max() >= n_actions:
        raise OrlError(f"X column 'action' must be in 0..{n_actions - 1}")
    if reset:
        est.n_features_in_ = arr.shape[1]
        names = _feature_names(X)
        if names is not None:
            est.feature_names_in_ = names
        elif hasattr(est, "feature_names_in_"):
            del est.feature_names_in_
    return arr


def require_y(est, y) -> None:
    """scikit-learn's error for a missing y (checked first, as ``validate_data`` does)."""
    if y is None:
        raise OrlError(
            f"This {type(est).__name__} estimator requires y to be passed, but the target y "
            "is None: give the outcome (0..8) of every transition"
        )


def check_y(est, y, n: int) -> np.ndarray:
    """(n,) int64 outcome indices 0..8."""
    require_y(est, y)
    arr = _numeric(y, "y", ensure_2d=False)
    if arr.ndim == 2 and arr.shape[1] == 1:
        warnings.warn(
            "A column-vector y was passed when a 1d array was expected. Please change the "
            "shape of y to (n_samples, ), for example using ravel().",
            UserWarning,
            stacklevel=3,
        )
        arr = arr.ravel()
    if arr.ndim != 1:
        raise OrlError(f"y should be a 1d array, got an array of shape {arr.shape} instead.")
    if len(arr) != n:
        raise OrlError(
            f"Found input variables with inconsistent numbers of samples: [{n}, {len(arr)}]"
        )
    K = int(getattr(est, "n_outcomes", N_OUTCOMES))
    if arr.size and (np.any(arr % 1) or arr.min() < 0 or arr.max() >= K):
        raise OrlError(f"y must hold outcome indices 0..{K - 1}")
    return arr.astype(np.int64)


def check_fitted(est) -> None:
    """scikit-learn's NotFittedError (an OrlError too) unless ``est`` is fitted."""
    if not est.__sklearn_is_fitted__():
        raise not_fitted_error()(
            f"This {type(est).__name__} instance is not fitted yet: call fit(X, y) first"
        )


class ArraySummary:
    """Stands for an array in an estimator's repr: its shape and dtype, not its values."""

    def __init__(self, array):
        a = np.asarray(array)
        self.text = f"<array of shape {a.shape}, dtype {a.dtype}>"

    def __repr__(self):
        return self.text
