"""Significance of differences between methods: the bolding test of the report's tables.

Two-sided t-tests over runs (``paired``: ``scipy.stats.ttest_rel`` over runs matched by run
index, the default, since all methods of a run share one dataset; ``welch``:
``scipy.stats.ttest_ind(equal_var=False)``), the bolding of a column (the best method and
every method not significantly different from it at ``alpha``; by default no correction for
multiple comparisons, the paper's procedure, or the Holm-Bonferroni adjustment of the column's
p-values), and percentile-bootstrap confidence intervals of a mean, seeded per cell.
"""

from __future__ import annotations

import math
import warnings
import zlib
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

from orl_cli.errors import OrlError

TESTS = ("paired", "welch")
CORRECTIONS = ("none", "holm")
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20140101


def check_test(test: str) -> None:
    if test not in TESTS:
        raise OrlError(f"unknown test {test!r}: use one of {', '.join(TESTS)}")


def check_correction(correction: str) -> None:
    if correction not in CORRECTIONS:
        raise OrlError(f"unknown correction {correction!r}: use one of {', '.join(CORRECTIONS)}")


def correction_text(correction: str) -> str:
    """What the bolding note says of the correction (the clause after the test)."""
    check_correction(correction)
    if correction == "none":
        return "no correction for multiple comparisons"
    return (
        "the p-values of a column's comparisons with its best are Holm-Bonferroni adjusted "
        "(step-down, over the methods tested in that column) before the comparison with alpha, "
        "so more cells are bold than without, never fewer"
    )


def holm_adjust(p_values: dict[str, float]) -> dict[str, float]:
    """Holm-Bonferroni adjusted p-values of one family of comparisons.

    With the m p-values in ascending order p_(1) <= ... <= p_(m), the adjusted
    p~_(i) = max over j <= i of min(1, (m - j + 1) p_(j)): step-down, monotone in p, capped at 1.
    ``p~ < alpha`` is exactly Holm's procedure at ``alpha`` (reject H_(i) when every
    p_(j), j <= i, is below alpha / (m - j + 1)), which bounds the family-wise error rate.
    """
    order = sorted(p_values, key=p_values.__getitem__)  # ties: any order gives the same values
    m, running, out = len(order), 0.0, {}
    for i, key in enumerate(order):
        running = max(running, min(1.0, (m - i) * p_values[key]))
        out[key] = running
    return out


def check_alpha(alpha: float) -> None:
    if not (isinstance(alpha, int | float) and 0.0 < float(alpha) < 1.0):
        raise OrlError(f"alpha = {alpha} must lie strictly between 0 and 1")


def p_value(a: pd.Series, b: pd.Series, test: str = "paired") -> float | None:
    """Two-sided p-value of the difference between two samples of runs (index = run).

    ``paired``: ``scipy.stats.ttest_rel`` on the runs present (non-NaN) in both;
    ``welch``: ``scipy.stats.ttest_ind(equal_var=False)``. Returns None when the test is not
    possible (fewer than 2 values, or 2 shared runs for the paired test) and 1.0 for identical
    samples (no evidence of a difference).
    """
    check_test(test)
    a = pd.Series(a, dtype=float).dropna()
    b = pd.Series(b, dtype=float).dropna()
    if test == "paired":
        common = a.index.intersection(b.index).sort_values()
        if len(common) < 2:
            return None
        x, y = a.loc[common].to_numpy(), b.loc[common].to_numpy()
        if np.array_equal(x, y):
            return 1.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            p = stats.ttest_rel(x, y).pvalue
    else:
        if len(a) < 2 or len(b) < 2:
            return None
        x, y = a.sort_index().to_numpy(), b.sort_index().to_numpy()
        if np.array_equal(np.sort(x), np.sort(y)):
            return 1.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            p = stats.ttest_ind(x, y, equal_var=False).pvalue
    p = float(p)
    return 1.0 if math.isnan(p) else p  # NaN only when both samples are constant and equal


@dataclass
class ColumnMarks:
    """Bolding of one column: the best method, the bold ones, the p-values against the best
    (``p_values`` as the test gives them, ``adjusted`` the ones compared with alpha: the same
    without a correction)."""

    best: str | None
    bold: set[str]
    p_values: dict[str, float]
    untested: list[str]
    single_run: bool
    adjusted: dict[str, float] = field(default_factory=dict)


def mark_column(
    samples: dict[str, pd.Series],
    higher_is_better: bool,
    test: str = "paired",
    alpha: float = 0.001,
    correction: str = "none",
) -> ColumnMarks:
    """Bold the best method and every method not significantly different from it at alpha.

    ``samples`` maps method -> values indexed by run, in row order (ties on the mean go to
    the earlier method). ``correction``: ``none`` compares each p-value with alpha as it is
    (the paper's procedure), ``holm`` compares the column's Holm-adjusted p-values.
    """
    check_test(test)
    check_alpha(alpha)
    check_correction(correction)
    clean = {m: pd.Series(s, dtype=float).dropna() for m, s in samples.items()}
    means = {m: float(s.mean()) for m, s in clean.items() if len(s)}
    if not means:
        return ColumnMarks(None, set(), {}, [], False)
    sign = -1.0 if higher_is_better else 1.0
    best = min(means, key=lambda m: (sign * means[m], list(clean).index(m)))
    single = max(len(s) for s in clean.values()) <= 1
    pvals, untested = {}, []
    for m in means:
        if m == best:
            continue
        p = p_value(clean[m], clean[best], test)
        if p is None:
            untested.append(m)
        else:
            pvals[m] = p
    adjusted = holm_adjust(pvals) if correction == "holm" else dict(pvals)
    bold = {best} | {m for m, p in adjusted.items() if p >= alpha}
    return ColumnMarks(best, bold, pvals, untested, single, adjusted)


def smallest_rank_p(n_runs: int) -> float:
    """The smallest two-sided p-value any distribution-free paired test (the sign test, and
    Wilcoxon's signed-rank test) can give with ``n_runs`` pairs: every sign alike,
    2 * 0.5**n. When it is not below alpha, only the t-test's normality can resolve the
    column: no rank test could call any difference significant."""
    return min(1.0, 2.0 * 0.5 ** int(n_runs))


def detectable_difference(a, b, alpha: float) -> float | None:
    """The smallest mean paired difference the two-sided paired t-test at ``alpha`` calls
    significant, for the spread of these runs' differences: t_{1 - alpha/2, n - 1} * sd / sqrt(n)
    (None with fewer than 2 shared runs)."""
    a = pd.Series(a, dtype=float).dropna()
    b = pd.Series(b, dtype=float).dropna()
    common = a.index.intersection(b.index)
    if len(common) < 2:
        return None
    d = a.loc[common].to_numpy() - b.loc[common].to_numpy()
    n = len(d)
    return float(stats.t.ppf(1 - alpha / 2, n - 1) * d.std(ddof=1) / math.sqrt(n))


def bootstrap_ci(
    values, key: str = "", resamples: int = BOOTSTRAP_RESAMPLES, level: float = 0.95
) -> tuple[float, float] | None:
    """Percentile bootstrap CI of the mean; the generator is seeded from ``key``."""
    x = np.asarray(pd.Series(values, dtype=float).dropna(), dtype=float)
    if len(x) < 2:
        return None
    seed = np.random.SeedSequence([BOOTSTRAP_SEED, zlib.crc32(key.encode())])
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(means, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


GAP_FLAG = 0.05  # a bold row this far from the best (a fraction of the scale) is flagged


def sure_level(marks: ColumnMarks, alpha: float, correction: str) -> float:
    """The level at which a row's difference is surely called significant: alpha, or with
    Holm's correction alpha / m (m the column's tested rows), since any p below it is
    rejected whatever the column's other p-values."""
    return alpha / max(len(marks.p_values), 1) if correction == "holm" else alpha


def unresolved_bold(samples: dict, marks: ColumnMarks, alpha: float, scale: float) -> list:
    """(row, gap from the best, the smallest difference the paired t-test at ``alpha`` could
    detect) for each bold row farther than GAP_FLAG x ``scale`` from the best: bold that does
    not mean close, because the runs are too few or too spread to tell."""
    if marks.best is None or not scale:
        return []
    best = samples[marks.best]
    out = []
    for r in sorted(marks.bold - {marks.best}, key=list(samples).index):
        gap = abs(float(samples[r].mean()) - float(best.mean()))
        if gap > GAP_FLAG * scale:
            out.append((r, gap, detectable_difference(samples[r], best, alpha)))
    return out


def unresolved_item(flagged: list, decimals: int) -> str:
    """'2 bold, B up to 0.035 from the best; for B the test detects only differences above
    0.041' of one column's ``unresolved_bold`` rows (row, gap, detectable): the farthest row,
    with the detectable difference of that same row."""
    r, gap, d = max(flagged, key=lambda f: f[1])
    detect = (
        f"; for {r} the test detects only differences above {d:.{decimals}f}"
        if d is not None
        else ""
    )
    return f"{len(flagged)} bold, {r} up to {gap:.{decimals}f} from the best{detect}"
