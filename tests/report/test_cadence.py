"""The cadence table's ratios: Single task's steps to 5 % over a method's, as bounds where runs
were cut short (report/online_aggregate.py)."""

import numpy as np
import pytest

from orl_cli.report.online_aggregate import ratio_cell
from orl_cli.report.render import _cell_parts, latex_escape

Y = np.array([18000.0, 20000.0, 16000.0])  # Single task: mean 18000
X = np.array([500.0, 700.0, 600.0])  # a method: mean 600


def test_the_ratio_of_means_with_a_bootstrap_interval_around_it():
    c = ratio_cell(Y, 0, X, 0, "k", reps=500)
    assert c.mean == pytest.approx(30.0) and c.prefix == "" and c.text is None
    lo, hi = c.ci
    assert lo <= 30.0 <= hi and lo >= 16000 / 700 - 1e-9 and hi <= 20000 / 500 + 1e-9
    assert ratio_cell(Y, 0, X, 0, "k", reps=500).ci == c.ci  # seeded by its key


def test_single_task_cut_short_makes_the_ratio_a_lower_bound():
    c = ratio_cell(Y, 1, X, 0, "k", reps=50)
    assert c.prefix == "≥ " and _cell_parts(c)[0] == "≥ 30.0"


def test_the_method_cut_short_makes_it_an_upper_bound():
    c = ratio_cell(Y, 0, X, 2, "k", reps=50)
    assert c.prefix == "≤ " and _cell_parts(c)[0] == "≤ 30.0"


def test_a_method_that_never_got_there_is_bounded_by_its_budget():
    """None of its runs within 5 % by its budget B: it needs more than B steps, so the ratio
    is at most Single task's mean / B (18000 / 5000), with no interval."""
    c = ratio_cell(Y, 0, np.full(3, 5000.0), 3, "k", reps=50)
    assert c.text == "≤ 3.6 (none within by 5000)" and c.ci is None
    assert _cell_parts(c) == ("≤ 3.6 (none within by 5000)", "", "")
    assert ratio_cell(Y, 1, np.full(3, 5000.0), 3, "k", reps=50).text == "n/a (both cut short)"


def test_both_cut_short_is_no_bound_at_all():
    assert ratio_cell(Y, 1, X, 1, "k", reps=50).text == "n/a (both cut short)"


def test_latex_spells_the_bounds():
    assert latex_escape("≥ ") == "$\\geq$ " and latex_escape("≤") == "$\\leq$"


def test_a_row_names_the_r_max_threshold_when_a_spec_sets_another():
    from types import SimpleNamespace

    from orl_cli.online.exploration import KNOWN_COUNT
    from orl_cli.report.online_aggregate import _known_text

    assert _known_text(SimpleNamespace(spec={})) == ""
    assert _known_text(SimpleNamespace(spec={"known_count": KNOWN_COUNT})) == ""
    assert _known_text(SimpleNamespace(spec={"known_count": 1.0})) == ", known_count 1"


def test_rows_of_other_settings_never_share_a_label():
    """Two groups that differ in a setting the label does not name (obs_dim, base_seed) get
    labels of their own, so that neither's cells overwrite the other's."""
    from types import SimpleNamespace

    from orl_cli.report.online_aggregate import _row_labels, _setting

    def table(dim, seed, name):
        return SimpleNamespace(spec={"base_seed": seed, "name": name}, obs_dim=dim)

    tables = [table(2, 1, "a"), table(10, 1, "b"), table(2, 7, "c")]
    slot = lambda e: {"Single task": (X, 0, 100, e), "Sim(CV)": (X, 0, 100, e)}  # noqa: E731
    kept = [((_setting(t), 10, "optimistic"), slot(t.spec["name"])) for t in tables]
    labels = _row_labels(tables, kept)
    assert len(set(labels)) == 3
    assert labels[1] == "refit every 10, optimistic, 10-D"
    assert labels[0] == "refit every 10, optimistic, 2-D (a)"
    assert labels[2] == "refit every 10, optimistic, 2-D (c)"
    alone = _row_labels(tables[:1], kept[:1])
    assert alone == ["refit every 10, optimistic"]
