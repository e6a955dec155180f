"""The section of ``orl report`` after the tables: the settings fitted to the paper
(``fitted.py``), the calibration (``calibration.py``) and the paper's claims (``claims.py``),
rendered or as JSON."""

from __future__ import annotations

from collections.abc import Callable

from .calibration import calibration_rows, choose, pooled_rows, render_calibration
from .claims import evaluate_claims, render_claims
from .fitted import fitted_json, render_fitted
from .tables import paper_like


def claims_text(df, manifest, published, fmt: str, alpha: float, test: str) -> str:
    """The fitted settings, the claims and the calibration table of a store, rendered ('' when
    none apply)."""
    return claims_section(df, manifest, published, alpha, test)(fmt)


def claims_section(df, manifest, published, alpha: float, test: str) -> Callable[[str], str]:
    """``claims_text`` of a store as a function of the format: the claims and calibration
    are tested once, however many formats ``orl report`` writes (each test costs about 0.5 s
    on the paper's store)."""
    claims = evaluate_claims(df, paper_like(manifest), alpha, test)
    calib = calibration_rows(df, manifest, published, alpha, test)
    pooled = pooled_rows(df, manifest, published, alpha, test)

    def rendered(fmt: str) -> str:
        parts = [
            render_fitted(manifest, fmt) if published is not None else "",
            render_calibration(calib, fmt, pooled),
            render_claims(claims, fmt, alpha, test),
        ]
        return "\n".join(p for p in parts if p)

    return rendered


def claims_json(df, manifest, published, alpha: float, test: str) -> dict:
    """The claims and calibration rows as JSON-ready dicts (``orl report --json``)."""
    from dataclasses import asdict

    claims = evaluate_claims(df, paper_like(manifest), alpha, test)
    pooled = pooled_rows(df, manifest, published, alpha, test)
    return {
        "claims": [asdict(c) for c in claims],
        "calibration": calibration_rows(df, manifest, published, alpha, test),
        "calibration_pooled": pooled,
        "calibration_choice": (choose(pooled) or {}).get("setting"),
        "fitted_settings": fitted_json(manifest) if published is not None else [],
    }
