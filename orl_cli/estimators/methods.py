"""Method names (the paper's table labels and parameterised forms), parsed in one place.

Accepted, case-insensitive: ``Single task``, ``Comp(1)``, ``Comp(M)``, ``Comp(CV)``,
``Comp(M=2, reg=0.1)``, ``Sim(fixed)``, ``Sim(CV)``, ``Sim(sigma=3)``, ``Sim(3)``, and the
posterior-gating extension ``Comp-post(M)``, ``Comp-post(CV)``, ``Comp-post(M=2, reg=0.1)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ..errors import OrlError
from ..labels import VALID_FORMS
from .components import ComponentModel
from .crossval import ComponentCV, SimilarityCV
from .similarity import Similarity
from .single import Pooled, SingleTask

SIM_FIXED_SIGMA = 2.5
COMP_FIXED_REG = 1e-3


@dataclass(frozen=True)
class Method:
    """A parsed method: its canonical label, estimator class and parameters."""

    label: str
    cls: type
    params: dict = field(default_factory=dict)

    def make(self, observations, n_tasks=None, seed=None, **overrides):
        """A fresh estimator for these observations (seeded where the method is random)."""
        params = dict(self.params, observations=observations, n_tasks=n_tasks, **overrides)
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
    return x


def _kwargs(body: str, name: str, allowed: set[str]) -> dict:
    out = {}
    for part in filter(None, (p.strip() for p in body.split(","))):
        key, sep, val = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in allowed:
            raise _unknown(name)
        out[key] = _number(val.strip(), name)
    return out


def _fmt(x: float) -> str:
    return f"{x:g}"


def _comp(name: str, body: str, posterior: bool) -> Method:
    extra = {"predictive": "posterior"} if posterior else {}
    head = "Comp-post" if posterior else "Comp"
    if body == "cv":
        return Method(f"{head}(CV)", ComponentCV, extra)
    if re.fullmatch(r"\d+", body):
        m, reg = int(body), COMP_FIXED_REG
    else:
        kw = _kwargs(body, name, {"m", "reg"})
        if "m" not in kw:
            raise _unknown(name)
        m, reg = kw["m"], kw.get("reg", COMP_FIXED_REG)
        if m != int(m):
            raise OrlError(f"{name!r}: M = {_fmt(m)} must be a whole number of components")
        m = int(m)
    if m < 1:
        raise OrlError(f"{name!r}: M = {m} must be at least 1")
    if reg < 0:
        raise OrlError(f"{name!r}: reg = {_fmt(reg)} must be non-negative")
    if m == 1 and not posterior:
        return Method("Comp(1)", Pooled)
    label = f"{head}({m})" if reg == COMP_FIXED_REG else f"{head}(M={m}, reg={_fmt(reg)})"
    return Method(label, ComponentModel, dict(n_components=m, reg=reg, **extra))


def _sim(name: str, body: str) -> Method:
    if body == "cv":
        return Method("Sim(CV)", SimilarityCV)
    if body == "fixed":
        return Method("Sim(fixed)", Similarity, {"sigma": SIM_FIXED_SIGMA})
    kw = {"sigma": _number(body, name)} if "=" not in body else _kwargs(body, name, {"sigma"})
    sigma = kw.get("sigma")
    if sigma is None:
        raise _unknown(name)
    if not sigma > 0:
        raise OrlError(f"{name!r}: sigma = {_fmt(sigma)} must be positive")
    return Method(f"Sim(sigma={_fmt(sigma)})", Similarity, {"sigma": sigma})


def parse_method(name: str) -> Method:
    """Parse a method name; raise OrlError listing the valid forms otherwise."""
    text = " ".join(str(name).strip().lower().split())
    if text in ("single task", "single-task", "single"):
        return Method("Single task", SingleTask)
    m = re.fullmatch(r"(comp-post|comp|sim)\s*\((.*)\)", text)
    if not m:
        raise _unknown(name)
    head, body = m.group(1), m.group(2).strip()
    if head == "sim":
        return _sim(name, body)
    return _comp(name, body, posterior=head == "comp-post")
