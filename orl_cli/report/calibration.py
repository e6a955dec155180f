"""Calibration of a setting the paper does not publish (the observation std) against Table 1.

A spec file with ``vary`` (``data/experiments/calibrate-*.toml``) gives one experiment per
value, held to paper-2d by ``compare_with``. Per experiment, and pooled per setting over all of
the store's experiments of that setting (e.g. two held-out base seeds), the report gives:

- the mean absolute difference of our Table 1 means from the published ones over the cells
  present in both (``agreement.mean_abs_diff``), and Kendall's tau-b of the method order per N
  (``agreement.kendall_tau``);
- claims 1-3 (``claims.py``): claim 1 as written (Comp(2) the best), else whether Comp(2) is
  at least not significantly worse than the best ("not sig. worse").

The choice, by the criterion the held-out specs declare before they run
(``calibrate-heldout-a.toml``): the setting with the lowest pooled mean |diff|; settings within
``TIE`` of it are decided by the highest mean tau over N. Significance verdicts are reported,
never used to choose. The reporting seed of paper-2d (base seed 20140101) must not be among the
calibration seeds for the choice to be held out; ``orl report`` says which base seeds it used.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .agreement import kendall_tau, mean_abs_diff
from .claims import (
    _ns,
    _samples,
    claim_comp2_best,
    claim_cv_close,
    claim_orl_beats_single,
    comp2_not_worse,
)
from .tables import TABLE1_ORDER

TIE = 0.002  # mean |diff| within this of the lowest: decided by Kendall's tau
REPORTING_SEED = 20140101  # paper-2d's base seed: the published tables are reported on it


def _variants(manifest: dict) -> list[dict]:
    out = []
    for entry in manifest.get("experiments", {}).values():
        spec = entry.get("spec", {}) if isinstance(entry, dict) else {}
        if spec.get("variant") and spec.get("compare_with") == "paper-2d":
            out.append(spec)
    return out


def _row(s: dict, pub: dict | None, alpha, test) -> dict:
    row = {}
    if pub is not None:
        row["mad"] = mean_abs_diff((v.mean(), pub[k]) for k, v in sorted(s.items()) if k in pub)
        for n in _ns(s):
            ms = [m for m in TABLE1_ORDER if (m, n) in s and (m, n) in pub]
            if len(ms) > 1:
                row[f"tau_{n}"] = kendall_tau(
                    [s[(m, n)].mean() for m in ms], [pub[(m, n)] for m in ms]
                )
    for num, fn in ((1, claim_comp2_best), (2, claim_orl_beats_single), (3, claim_cv_close)):
        held = fn(s, alpha, test)[0]
        row[f"claim{num}"] = None if held is None else bool(held)
    row["claim1_weak"] = comp2_not_worse(s, alpha, test)
    return row


def _published(paper: pd.DataFrame | None) -> dict | None:
    if paper is None:
        return None
    pub = paper[paper["table"] == 1]
    return {(r.method, int(r.N)): float(r.mean) for r in pub.itertuples()}


def calibration_rows(df: pd.DataFrame, manifest: dict, paper: pd.DataFrame | None, alpha, test):
    """One row per variant experiment held to paper-2d (e.g. calibrate-obs-std0.75): its
    setting, base seed, the mean |ours - paper| over Table 1's cells, Kendall's tau per N,
    claims 1-3."""
    pub = _published(paper)
    rows = []
    for spec in _variants(manifest):
        s = _samples(df, spec["name"], 2, "kl")
        if s:
            row = {"experiment": spec["name"], "setting": spec["variant"]}
            row["base_seed"] = spec.get("base_seed")
            rows.append({**row, **_row(s, pub, alpha, test)})
    return sorted(rows, key=lambda r: (r["setting"], r["experiment"]))


def pooled_rows(df: pd.DataFrame, manifest: dict, paper: pd.DataFrame | None, alpha, test):
    """One row per setting, its experiments' runs pooled (run index made unique per
    experiment, so the paired test still matches the methods of one dataset)."""
    pub = _published(paper)
    by_setting: dict[str, list[dict]] = {}
    for spec in _variants(manifest):
        by_setting.setdefault(spec["variant"], []).append(spec)
    rows = []
    for setting, specs in sorted(by_setting.items()):
        pooled: dict = {}
        for i, spec in enumerate(sorted(specs, key=lambda sp: sp["name"])):
            for k, v in _samples(df, spec["name"], 2, "kl").items():
                v = v.copy()
                v.index = v.index + i * 1_000_000
                pooled[k] = pd.concat([pooled[k], v]) if k in pooled else v
        if pooled:
            seeds = sorted({int(sp["base_seed"]) for sp in specs if "base_seed" in sp})
            runs = max(len(v) for v in pooled.values())
            row = {"setting": setting, "base_seeds": seeds, "runs": runs}
            rows.append({**row, **_row(pooled, pub, alpha, test)})
    return rows


def choose(rows: list[dict]) -> dict | None:
    """The criterion: the lowest mean |diff|; within TIE of it, the highest mean tau."""
    have = [r for r in rows if r.get("mad") is not None]
    if not have:
        return None
    low = min(r["mad"] for r in have)
    near = [r for r in have if r["mad"] <= low + TIE]

    def mean_tau(r):
        taus = [v for k, v in r.items() if k.startswith("tau_") and not math.isnan(v)]
        return float(np.mean(taus)) if taus else -math.inf

    return max(near, key=lambda r: (mean_tau(r), -r["mad"]))


def _claim1(r: dict) -> str:
    if r["claim1"] is None:
        return "-"
    if r["claim1"]:
        return "held"
    return "not sig. worse" if r.get("claim1_weak") else "not held"


def _table(rows: list[dict], first: str, label) -> tuple[list[str], list[list[str]]]:
    taus = sorted({k for r in rows for k in r if k.startswith("tau_")}, key=lambda k: int(k[4:]))
    head = [first, "mean abs. diff. (Table 1)", *[f"tau N = {k[4:]}" for k in taus]]
    head += ["claim 1", "claim 2", "claim 3"]
    yn = {True: "held", False: "not held", None: "-"}
    body = []
    for r in rows:
        mad = f"{r['mad']:.3f}" if r.get("mad") is not None else "-"
        cells = [label(r), mad, *[f"{r[k]:.2f}" if k in r else "-" for k in taus]]
        body.append(cells + [_claim1(r), yn[r["claim2"]], yn[r["claim3"]]])
    return head, body


def render_calibration(rows: list[dict], fmt: str, pooled: list[dict] | None = None) -> str:
    """The per-experiment table; with experiments sharing a setting, the pooled table and
    the setting the criterion chooses."""
    if not rows:
        return ""
    from .claims import _tex

    multi = pooled and any(
        len([r for r in rows if r["setting"] == p["setting"]]) > 1 for p in pooled
    )
    tables = []
    if multi:
        tables.append(_table(rows, "experiment", lambda r: r["experiment"]))
        tables.append(_table(pooled, "setting (pooled)", lambda r: r["setting"]))
    else:
        tables.append(_table(rows, "setting", lambda r: r["setting"]))
    out = []
    for head, body in tables:
        if fmt == "latex":
            spec = "l" + "r" * (len(head) - 1)
            lines = [f"\\begin{{tabular}}{{{spec}}}", "\\toprule", " & ".join(head) + r" \\"]
            lines += ["\\midrule"] + [" & ".join(_tex(c) for c in b) + r" \\" for b in body]
            out.append("\n".join(lines + ["\\bottomrule", "\\end{tabular}"]) + "\n")
        else:
            lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            out.append("\n".join(lines + ["| " + " | ".join(b) + " |" for b in body]) + "\n")
    note = ""
    if multi:
        pick = choose(pooled)
        seeds = sorted({s for p in pooled for s in p["base_seeds"]})
        held_out = REPORTING_SEED not in seeds
        note = (
            f"Criterion (declared in the spec before the run): the lowest pooled mean abs. "
            f"diff. to Table 1, ties within {TIE:g} by the mean Kendall tau. Base seeds "
            f"{', '.join(map(str, seeds))} ("
            + ("disjoint from" if held_out else "INCLUDING")
            + f" the reporting seed {REPORTING_SEED}). Chosen: {pick['setting']}.\n"
        )
        if fmt == "latex":
            note = _tex(note)
    if fmt == "latex":
        return "\n".join(out) + note
    head = "### Calibration: Table 1 against the paper per setting"
    return "\n".join([head, "", *out]) + ("\n" + note if note else "")
