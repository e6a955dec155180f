"""The order tables and figures list methods in: the paper's first, then the rest."""

from __future__ import annotations

import re

from orl_cli.errors import OrlError
from orl_cli.labels import PAPER_ORDER


def natural_key(text: str):
    """Sort key that orders numbers inside names by value ('reg=3' before 'reg=10')."""
    parts = re.split(r"(\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)", text)
    return tuple((0, float(p), p) if i % 2 else (1, 0.0, p) for i, p in enumerate(parts))


def order_methods(methods, preferred=PAPER_ORDER) -> list[str]:
    """Preferred (paper) order first, then the paper's other methods, then the rest sorted;
    a sweep of one method over one parameter (fig3a's reg, fig3b's sigma) in parameter order."""
    have = set(methods)
    swept = sweep_order(have)
    if swept:
        return swept
    first = [m for m in preferred if m in have]
    second = [m for m in PAPER_ORDER if m in have and m not in first]
    rest = sorted(have - set(first) - set(second), key=natural_key)
    return first + second + rest


def sweep_order(methods) -> list[str] | None:
    """The methods in the order of the one parameter they differ in, if they are 3 or more
    settings of one estimator (``Comp(2)`` is reg = 0.001 among ``Comp(M=2, reg=...)``)."""
    from orl_cli.estimators import parse_method  # lazily: scikit-learn costs ~1.5 s

    if len(methods) < 3:
        return None
    try:
        parsed = {m: parse_method(m) for m in methods}
    except OrlError:
        return None
    if len({p.cls for p in parsed.values()}) != 1:
        return None
    keys = set.union(*(set(p.params) for p in parsed.values()))
    numeric = [
        k for k in keys if all(isinstance(p.params.get(k), int | float) for p in parsed.values())
    ]
    varying = [k for k in numeric if len({p.params[k] for p in parsed.values()}) > 1]
    fixed = [k for k in keys if k not in varying]
    if len(varying) != 1 or any(
        len({repr(p.params.get(k)) for p in parsed.values()}) > 1 for k in fixed
    ):
        return None
    return sorted(methods, key=lambda m: parsed[m].params[varying[0]])
