"""The scikit-learn estimator checks the transition estimators are expected to fail, and why.

Every estimator passes the checks of ``sklearn.utils.estimator_checks`` that do not need a
fit on scikit-learn's random data: cloning, parameters, tags, repr, NotFittedError before
fit, and the messages for sparse, complex, NaN/inf, empty and one-feature input. The rest
fit on random float data (``categorical`` and ``positive_only`` tags make it non-negative
integers), which is not transitions: X is two columns, task and action, with actions 0..3,
so those fits are refused with a one-line error, as a user's such data would be.
``tests/test_sklearn_checks.py`` runs the checks with this list (strict: a check that starts
passing must leave it) and tests the same properties on real transitions.

Use::

    from sklearn.utils.estimator_checks import check_estimator
    check_estimator(Similarity(obs), expected_failed_checks=expected_failed_checks(est))
"""

from __future__ import annotations

WIDE = "fits on random data of 3 or more columns; X is 2 columns, task and action"
ACTIONS = "fits on random 2-column ids whose action column exceeds the 4 actions (0..3)"

EXPECTED_FAILED_CHECKS = {
    "check_fit_score_takes_y": WIDE,
    "check_dont_overwrite_parameters": WIDE,
    "check_n_features_in_after_fitting": WIDE,
    "check_estimators_dtypes": WIDE,
    "check_dtype_object": WIDE,
    "check_pipeline_consistency": WIDE,
    "check_estimators_nan_inf": WIDE + " (its NaN and inf part passes)",
    "check_estimators_pickle": WIDE,
    "check_f_contiguous_array_estimator": WIDE,
    "check_methods_sample_order_invariance": WIDE,
    "check_methods_subset_invariance": WIDE,
    "check_dict_unchanged": WIDE,
    "check_fit2d_predict1d": WIDE,
    "check_fit2d_1sample": "X of 1 row and 10 columns is refused for its columns, not its row",
    "check_estimators_overwrite_params": ACTIONS,
    "check_estimators_fit_returns_self": ACTIONS,
    "check_readonly_memmap_input": ACTIONS,
    "check_fit_idempotent": ACTIONS,
    "check_fit_check_is_fitted": ACTIONS,
    "check_n_features_in": ACTIONS,
}


def expected_failed_checks(estimator) -> dict[str, str]:
    """``{check name: reason}`` for ``check_estimator`` / ``parametrize_with_checks``: the
    same for every transition estimator."""
    return dict(EXPECTED_FAILED_CHECKS)
