"""Agreement of our means with the published ones: the two numbers every comparison uses.

- The mean absolute difference of means, ``sum |ours - paper| / cells``, over the cells present
  in both (the arithmetic mean, not the median: one far cell must move it).
- Kendall's tau-b between our means and the paper's over the methods of one column
  (``scipy.stats.kendalltau``, variant b: ties in either ranking are corrected for), +1 when the
  two orders agree, -1 when one is the other reversed; NaN when it is undefined (fewer than two
  methods, or one side constant).

Both the report's notes under each table (``tables.py``) and the calibration
(``calibration.py``) call these, so that a change here shows in both.
"""

from __future__ import annotations

import math
import warnings

from scipy import stats


def mean_abs_diff(pairs) -> float | None:
    """Mean of |ours - paper| over ``pairs`` of (ours, paper); None when there is none."""
    diffs = [abs(float(a) - float(b)) for a, b in pairs]
    return sum(diffs) / len(diffs) if diffs else None


def kendall_tau(ours, paper) -> float:
    """Kendall's tau-b of two equally long sequences of means (same methods, same order)."""
    ours, paper = list(map(float, ours)), list(map(float, paper))
    if len(ours) != len(paper):
        raise ValueError("kendall_tau: the two sequences differ in length")
    if len(ours) < 2:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(stats.kendalltau(ours, paper).statistic)
