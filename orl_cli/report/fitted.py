"""The settings fitted to the paper's numbers, and on which seeds (DESIGN.md, issue 20).

The paper publishes neither its observation distributions nor its smoothing; three settings
were therefore fitted to its Table 1, and every report that uses them says so, with what the
store's experiments actually used (the manifest's ``observation_classes``, written by
``Spec.to_dict``):

- the observation std of the two Gaussian classes: chosen by the held-out calibration
  (``calibrate-heldout-a``/``-b``, their base seeds read from the shipped specs, disjoint from
  the reporting seed), by the criterion the spec files declare before the run;
- the classes' means (1, 1) and (4, 4): fixed by DESIGN.md from the paper's Figure 2, not fitted;
- the smoothing lambda = 0.25 per outcome with the 9-outcome coding: fitted while planning,
  on seeds that were not recorded, so not held out.
"""

from __future__ import annotations

import math

from orl_cli.estimators.base import SMOOTHING
from orl_cli.world.observations import GAUSS_MEANS, GAUSS_STD

from .calibration import REPORTING_SEED

HELDOUT_SPECS = ("calibrate-heldout-a", "calibrate-heldout-b")
# the experiments reported against the paper (its tables and Figure 3); any spec that names
# one of them in compare_with, or runs on the paper's layout, is stated too
PAPER_EXPERIMENTS = ("paper-2d", "paper-10d", "fig3a", "fig3b")
HEAD = ("setting", "value in this store", "fitted to", "on which seeds")


def calibration_seeds() -> list[int]:
    """The base seeds of the shipped held-out calibration specs."""
    from orl_cli.experiments.specs import load_specs

    return sorted({int(s.base_seed) for name in HELDOUT_SPECS for s in load_specs(name)})


def _on_the_papers_world(spec: dict) -> bool:
    """A paper experiment, a variant held to one, or any spec (online ones too) on the paper's
    default layout with its Gaussian classes."""
    if spec["name"] in PAPER_EXPERIMENTS or spec.get("compare_with"):
        return True
    own = spec.get("world_file") or spec.get("random_size") is not None or spec.get("dataset")
    return spec.get("layout") == "default" and not own


def _number(x) -> float | None:
    ok = isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
    return float(x) if ok else None


def _records(manifest: dict) -> dict[str, dict]:
    """paper experiment -> the classes its observations were drawn from, as far as the
    manifest tells: ``{"std": ..., "means": ..., "how": ...}``; ``how`` is "default", "spec",
    "old default" (the default of an orl that had another), "unrecorded" (a store written
    before manifests recorded the classes, with no std in its spec) or "unreadable"."""
    out = {}
    for entry in manifest.get("experiments", {}).values():
        spec = entry.get("spec") if isinstance(entry, dict) else None
        if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
            continue
        if not _on_the_papers_world(spec) or spec.get("obs_kind", "gaussian") != "gaussian":
            continue
        out[spec["name"]] = _record(spec)
    return {k: v for k, v in out.items() if v is not None}


def _record(spec: dict) -> dict | None:
    if "observation_classes" not in spec:  # written before manifests recorded the classes
        std = _number(spec.get("obs_std"))
        return {"std": std, "means": None, "how": "spec" if std is not None else "unrecorded"}
    rec = spec["observation_classes"]
    if rec is None:
        return None  # no Gaussian classes apply
    if not isinstance(rec, dict) or _number(rec.get("std")) is None:
        return {"std": None, "means": None, "how": "unreadable"}
    std, means = _number(rec["std"]), _means(rec.get("means"))
    if rec.get("default_std") is True:
        how = "default" if std == GAUSS_STD else "old default"
    else:
        how = "spec"
    return {"std": std, "means": means, "how": how}


def _means(m) -> str | None:
    """'(1, 1) and (4, 4)' of two recorded mean vectors; None when they are not that."""
    ok = isinstance(m, list) and len(m) == 2 and all(isinstance(v, list) and v for v in m)
    if not ok or any(_number(x) is None for v in m for x in v):
        return None
    return " and ".join("(" + ", ".join(f"{float(x):g}" for x in v) + ")" for v in m)


HOW = {
    "default": "(the fitted default)",
    "spec": "(set by the spec)",
    "old default": "(the default of the orl that wrote it, not today's)",
}


def _std_text(records: dict) -> str:
    """'0.75 (the fitted default): paper-2d, paper-10d; 1 (set by the spec): x' and so on."""
    groups: dict[str, list[str]] = {}
    for name, rec in sorted(records.items()):
        if rec["how"] == "unrecorded":
            key = "not recorded (a store written before orl recorded it)"
        elif rec["how"] == "unreadable":
            key = "unreadable (the manifest's observation_classes edited by hand?)"
        else:
            key = f"{rec['std']:g} {HOW[rec['how']]}"
        groups.setdefault(key, []).append(name)
    return "; ".join(f"{k}: {', '.join(v)}" for k, v in groups.items())


def _means_text(records: dict, default: str) -> str:
    """The means each experiment used; the default's where the manifest does not say."""
    groups: dict[str, list[str]] = {}
    for name, rec in sorted(records.items()):
        groups.setdefault(rec["means"] or default, []).append(name)
    if len(groups) == 1:
        return next(iter(groups))
    return "; ".join(f"{k}: {', '.join(v)}" for k, v in groups.items())


def fitted_rows(manifest: dict) -> list[list[str]]:
    """The table's rows; [] when no experiment of the store is held to the paper."""
    records = _records(manifest)
    if not records:
        return []
    seeds = calibration_seeds()
    held_out = REPORTING_SEED not in seeds
    means = _means_text(records, _means(GAUSS_MEANS.tolist()))
    return [
        [
            "observation std (both classes, every informative dimension)",
            _std_text(records),
            f"Table 1 (default {GAUSS_STD:g}): the lowest pooled mean abs. diff., ties by Kendall"
            f" tau (criterion declared in {', '.join(HELDOUT_SPECS)} before the run)",
            f"base seeds {', '.join(map(str, seeds))}, "
            + ("disjoint from" if held_out else "INCLUDING")
            + f" the reporting seed {REPORTING_SEED}",
        ],
        ["observation means (normal, slippery)", means, "not fitted: DESIGN.md, Figure 2", "none"],
        [
            "smoothing lambda per outcome, 9-outcome coding",
            f"{SMOOTHING:g}",
            "Single task and Comp(1) near Table 1, while planning",
            "not recorded: not held out",
        ],
    ]


def render_fitted(manifest: dict, fmt: str) -> str:
    """The table in ``fmt`` (md, latex or terminal); '' when it does not apply."""
    rows = fitted_rows(manifest)
    if not rows:
        return ""
    if fmt == "latex":
        from .render import latex_escape

        lines = ["\\paragraph{Settings fitted to the paper.}", "\\begin{tabular}{llll}"]
        lines += ["\\toprule", " & ".join(HEAD) + r" \\", "\\midrule"]
        lines += [" & ".join(latex_escape(c) for c in r) + r" \\" for r in rows]
        return "\n".join(lines + ["\\bottomrule", "\\end{tabular}"]) + "\n"
    if fmt == "md":
        lines = ["### Settings fitted to the paper, and on which seeds", ""]
        lines += ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows]) + "\n"
    lines = ["Settings fitted to the paper, and on which seeds", ""]
    return (
        "\n".join(
            lines
            + ["  " + "; ".join(f"{h}: {c}" for h, c in zip(HEAD, r, strict=True)) for r in rows]
        )
        + "\n"
    )


def fitted_json(manifest: dict) -> list[dict]:
    return [dict(zip(HEAD, r, strict=True)) for r in fitted_rows(manifest)]
