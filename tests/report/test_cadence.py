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


def test_a_method_that_never_got_there_has_no_ratio():
    c = ratio_cell(Y, 0, np.full(3, 5000.0), 3, "k", reps=50)
    assert c.text == "never" and _cell_parts(c) == ("never", "", "")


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
