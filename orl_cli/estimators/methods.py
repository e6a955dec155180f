"""Method names (the paper's table labels and parameterised forms), parsed in one place.

Accepted, case-insensitive: ``Single task``, ``Comp(1)``, ``Comp(M)``, ``Comp(CV)``,
``Comp(M=2, reg=0.1)``, ``Sim(fixed)``, ``Sim(CV)``, ``Sim(sigma=3)``, ``Sim(3)``, and the
posterior-gating extension ``Comp-post(M)``, ``Comp-post(CV)``, ``Comp-post(M=2, reg=0.1)``.

Comp takes ``gating=auto|softmax|naive-bayes``. CV methods take their folds and grids:
``Comp(CV, folds=3, M=1..4, reg=[0.01, 1])``, ``Sim(CV, sigma=[1, 2, 4])`` (DESIGN.md's grids
and 5 folds by default). A value is a number, a list ``[a, b, ...]`` or, for M, a range
``a..b``. The canonical label names every non-default setting, in the order folds, M, reg
(sigma), gating, so a report shows it, and is the same for every spelling of one method.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from orl_cli.errors import OrlError
from orl_cli.labels import VALID_FORMS
from orl_cli.utils.limits import check_seed

from .components import ComponentModel
from .crossval import M_GRID, N_FOLDS, REG_GRID, SIGMA_GRID, ComponentCV, SimilarityCV
from .gating import check_gating
from .similarity import Similarity
from .single import Pooled, SingleTask

SIM_FIXED_SIGMA = 2.5
COMP_FIXED_REG = 1e-3
RANGE = re.compile(r"([0-9]+)\s*\.\.\s*([0-9]+)")
MAX_GRID = 100  # values in one CV grid: every one is fitted on every fold
MAX_COMPONENTS = 1000  # more components than that are never worth their memory
# sigma**2 and reg stay normal floats: the kernel exp(-d / sigma**2) is never 0/0 (NaN)
SIGMA_RANGE = (1e-150, 1e150)
REG_MAX = 1e150
# a plain ASCII decimal: no '1_0', no full-width digits (what float() takes beyond that)
NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)


@dataclass(frozen=True)
class Method:
    """A parsed method: its canonical label, estimator class and parameters."""

    label: str
    cls: type
    params: dict = field(default_factory=dict)

    def make(self, observations, n_tasks=None, seed=None, world=None, **overrides):
        """A fresh estimator for these observations (seeded where the method is random), its
        tables sized by ``world``'s actions and outcomes where one is given."""
        if seed is not None:
            check_seed(seed, "seed")
        params = dict(self.params, observations=observations, n_tasks=n_tasks, **overrides)
        if world is not None:
            params.update(n_actions=world.n_actions, n_outcomes=world.n_outcomes)
        if "random_state" in self.cls().get_params():
            params["random_state"] = seed
        return self.cls(**params)


def _unknown(name: str) -> OrlError:
    return OrlError(f"unknown method {name!r}: valid forms are {VALID_FORMS}")


def _number(text: str, name: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise _unknown(name) from None
    if not math.isfinite(x):
        raise OrlError(f"{name!r}: {text} is not a finite number; give e.g. {VALID_FORMS}")
    if not NUMBER.fullmatch(text):
        raise OrlError(
            f"{name!r}: {text!r} is not a plain decimal number (digits 0-9, e.g. 0.5 or 1e-3)"
        )
    return x


def _split(body: str, name: str) -> list[str]:
    """The comma-separated parts of a label's body; commas inside [...] stay in their part."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(body):
        depth += {"[": 1, "]": -1}.get(ch, 0)
        if depth not in (0, 1):
            raise _unknown(name)
        if ch == "," and depth == 0:
            parts.append(body[start:i])
            start = i + 1
    if depth:
        raise _unknown(name)
    parts.append(body[start:])
    return [p.strip() for p in parts]


def _items(body: str, name: str, allowed: set[str]) -> tuple[str, dict[str, str]]:
    """(the leading positional part or '', {key: value text}) of a label's body."""
    parts = _split(body, name)
    head = "" if "=" in parts[0] else parts.pop(0)
    out = {}
    for part in parts:
        key, sep, val = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in allowed or not val.strip():
            raise _unknown(name)
        if key in out:
            raise OrlError(f"{name!r}: {key} is given twice; give each parameter once")
        out[key] = val.strip()
    return head, out


def _grid(text: str, key: str, name: str, ranges: bool = False) -> tuple[float, ...]:
    """A grid value: a number, [a, b, ...] or (``ranges``) a..b; sorted, each value once."""
    m = RANGE.fullmatch(text)
    if m:
        lo, hi = int(m.group(1)), int(m.group(2))
        if not ranges or lo > hi:
            what = "a range a..b with a <= b" if ranges else "a number or a list [a, b, ...]"
            raise OrlError(f"{name!r}: {key} = {text} is invalid: give {what}")
        if hi - lo >= MAX_GRID:
            raise OrlError(f"{name!r}: {key} = {text} is too long a grid: at most {MAX_GRID}")
        return tuple(float(v) for v in range(lo, hi + 1))
    inner = text[1:-1] if text.startswith("[") and text.endswith("]") else text
    values = [_number(v.strip(), name) for v in inner.split(",")] if inner.strip() else []
    if not values:
        raise OrlError(f"{name!r}: {key} = {text} is an empty grid: give at least one value")
    if len(values) > MAX_GRID:
        raise OrlError(f"{name!r}: {key} = {text} is too long a grid: at most {MAX_GRID}")
    if len(set(values)) != len(values):
        raise OrlError(f"{name!r}: {key} = {text} lists a value twice; give each once")
    return tuple(sorted(values))


def _fmt(x: float) -> str:
    """A number of a canonical label: ``%g`` (0.001, 10000, 1e-05) where that gives x back,
    else its shortest exact form, so two different values never share a label (and a stored
    row of one is never taken for the other)."""
    x = float(x) + 0.0  # -0 is 0: one label
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


def label_before_exact_numbers(label: str) -> str:
    """The label an orl before exact label numbers wrote for ``label`` (every number as %g,
    six significant digits): how a stored row of this method may be named."""
    return re.sub(r"\d+\.\d+(?:[eE][-+]?\d+)?", lambda m: f"{float(m.group(0)):g}", label)


def _fmt_grid(values, key: str) -> str:
    """``key=v`` for one value, ``key=a..b`` for consecutive integers (M), else a list."""
    if len(values) == 1:
        return f"{key}={_fmt(values[0])}"
    ints = key == "M" and list(values) == list(range(int(values[0]), int(values[-1]) + 1))
    if ints:
        return f"{key}={int(values[0])}..{int(values[-1])}"
    return f"{key}=[{', '.join(_fmt(v) for v in values)}]"


def _check_m(m: float, name: str) -> int:
    if m != int(m):
        raise OrlError(f"{name!r}: M = {_fmt(m)} must be a whole number of components")
    if m < 1:
        raise OrlError(f"{name!r}: M = {int(m)} must be at least 1")
    if m > MAX_COMPONENTS:
        raise OrlError(
            f"{name!r}: M = {_fmt(m)} is too many components: use at most {MAX_COMPONENTS}"
        )
    return int(m)


def _check_reg(reg: float, name: str) -> float:
    if reg < 0:
        raise OrlError(f"{name!r}: reg = {_fmt(reg)} must be non-negative")
    if reg > REG_MAX:
        raise OrlError(f"{name!r}: reg = {_fmt(reg)} is too large: use at most {_fmt(REG_MAX)}")
    return reg


def _check_sigma(sigma: float, name: str) -> float:
    if not sigma > 0:
        raise OrlError(f"{name!r}: sigma = {_fmt(sigma)} must be positive")
    lo, hi = SIGMA_RANGE
    if not lo <= sigma <= hi:
        raise OrlError(f"{name!r}: sigma = {_fmt(sigma)} must be between {_fmt(lo)} and {_fmt(hi)}")
    return sigma


def _folds(kw: dict, name: str) -> dict:
    """{'n_folds': K} for a non-default ``folds=K``, else {}."""
    if "folds" not in kw:
        return {}
    k = _number(kw["folds"], name)
    if k != int(k) or k < 2:
        raise OrlError(f"{name!r}: folds = {kw['folds']} must be a whole number of at least 2")
    return {} if int(k) == N_FOLDS else {"n_folds": int(k)}


def _gating(kw: dict, name: str) -> str:
    try:
        return check_gating(kw.get("gating", "auto"))
    except OrlError as exc:
        raise OrlError(f"{name!r}: {exc}") from None


def _comp_cv(name: str, kw: dict, head: str, extra: dict) -> Method:
    params, shown = dict(extra), []
    folds = _folds(kw, name)
    params.update(folds)
    if folds:
        shown.append(f"folds={folds['n_folds']}")
    grids = (("M", "m", "n_components_grid", M_GRID), ("reg", "reg", "regs", REG_GRID))
    for label_key, key, param, default in grids:
        if key not in kw:
            continue
        values = _grid(kw[key], label_key, name, ranges=key == "m")
        check = _check_m if key == "m" else _check_reg
        values = tuple(check(v, name) for v in values)
        if values != tuple(sorted(default)):
            params[param] = values
            shown.append(_fmt_grid(values, label_key))
    gating = _gating(kw, name)
    if gating != "auto":
        params["gating"] = gating
        shown.append(f"gating={gating}")
    return Method(f"{head}({', '.join(['CV', *shown])})", ComponentCV, params)


def _comp(name: str, body: str, posterior: bool) -> Method:
    extra = {"predictive": "posterior"} if posterior else {}
    head = "Comp-post" if posterior else "Comp"
    pos, kw = _items(body, name, {"m", "reg", "gating", "folds"})
    if pos == "cv":
        return _comp_cv(name, kw, head, extra)
    if "folds" in kw:
        raise OrlError(f"{name!r}: folds is a setting of Comp(CV)")
    if pos and ("m" in kw or not re.fullmatch(r"[0-9]+", pos)):
        raise _unknown(name)
    if not pos and "m" not in kw:
        raise _unknown(name)
    m = _check_m(float(pos) if pos else _number(kw["m"], name), name)
    reg = _check_reg(_number(kw["reg"], name), name) if "reg" in kw else COMP_FIXED_REG
    gating = _gating(kw, name)
    if m == 1 and not posterior:
        return Method("Comp(1)", Pooled)  # one component: no gating, no penalty
    shown = [] if reg == COMP_FIXED_REG else [f"reg={_fmt(reg)}"]
    shown += [] if gating == "auto" else [f"gating={gating}"]
    label = f"{head}({m})" if not shown else f"{head}({', '.join([f'M={m}', *shown])})"
    params = dict(n_components=m, reg=reg, **extra)
    if gating != "auto":
        params["gating"] = gating
    return Method(label, ComponentModel, params)


def _sim(name: str, body: str) -> Method:
    pos, kw = _items(body, name, {"sigma", "folds"})
    if pos == "cv":
        params, shown = _folds(kw, name), []
        if params:
            shown.append(f"folds={params['n_folds']}")
        if "sigma" in kw:
            sigmas = tuple(_check_sigma(s, name) for s in _grid(kw["sigma"], "sigma", name))
            if sigmas != tuple(sorted(SIGMA_GRID)):
                params["sigmas"] = sigmas
                shown.append(_fmt_grid(sigmas, "sigma"))
        return Method(f"Sim({', '.join(['CV', *shown])})", SimilarityCV, params)
    if "folds" in kw:
        raise OrlError(f"{name!r}: folds is a setting of Sim(CV)")
    if pos == "fixed" and not kw:
        return Method("Sim(fixed)", Similarity, {"sigma": SIM_FIXED_SIGMA})
    if bool(pos) == ("sigma" in kw):  # exactly one of Sim(3) and Sim(sigma=3)
        raise _unknown(name)
    sigma = _check_sigma(_number(pos or kw["sigma"], name), name)
    return Method(f"Sim(sigma={_fmt(sigma)})", Similarity, {"sigma": sigma})


def parse_method(name: str) -> Method:
    """Parse a method name; raise OrlError listing the valid forms otherwise."""
    text = " ".join(str(name).strip().lower().split())
    if text in ("single task", "single-task", "single"):
        return Method("Single task", SingleTask)
    m = re.fullmatch(r"(comp-post|comp|sim)\s*\((.*)\)", text)
    if not m or not m.group(2).strip():
        raise _unknown(name)
    head, body = m.group(1), m.group(2).strip()
    if head == "sim":
        return _sim(name, body)
    return _comp(name, body, posterior=head == "comp-post")
