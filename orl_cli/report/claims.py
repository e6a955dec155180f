"""The paper's qualitative claims (section 5), tested on the results of a store.

Numbers close to the published ones do not make a reproduction if the paper's conclusions do
not follow from them, so ``orl report`` lists each claim with held / not held and the test
behind it. The claims (section 5, Tables 1-4):

1. "Comp(2) is performing the best overall with 100 or more samples" (Table 1): at every
   N >= 100, Comp(2) has the lowest mean KL or is not significantly worse than the method that
   has (the table's bolding test).
2. "All ORL methods outperform the Single task ... even with just 50 samples" (Table 1): at
   every N, every method but Single task has a lower mean KL, significantly.
3. "Comp(CV) is performing almost as well as the best fixed parameter version" (Table 1): at
   every N, Comp(CV)'s mean KL is within 10 % of the best of Comp(1), Comp(2), Comp(3) and
   Sim(fixed), or not significantly worse than it.
4. ORL values "quite close to the value of optimal policy" while Comp(1) is far below
   (Table 2): at the largest N, Comp(CV) and Sim(CV) are within 10 % of the optimal value, and
   at every N >= 100 both are significantly above Comp(1).
5. "The similarity-based approach has worsened more than the component-based approach" in 10-D
   (Tables 3 vs 1): at every N >= 100 (the paper's own numbers show it from N = 100 on), the KL
   increase from 2-D to 10-D of Sim(CV) exceeds that of Comp(CV), significantly (paired over
   runs, which share their datasets).
6. "If the regularization is not too big the component-based ORL has good performance"
   (Figure 3(a)): at each N, Comp(2)'s KL at the largest reg swept is significantly above its
   smallest KL over the sweep (too big a reg hurts).

Experiments are held to the paper's tables by name (paper-2d, paper-10d) or by their spec's
``compare_with``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .significance import p_value
from .tables import TABLE1_ORDER

FIXED = ("Comp(1)", "Comp(2)", "Comp(3)", "Sim(fixed)")
CLOSE = 0.10  # "almost as well": within 10 % (claim 3); "quite close to optimal" (claim 4)


@dataclass
class Claim:
    number: int
    text: str
    experiment: str
    held: bool | None  # None: the store lacks what the claim needs
    evidence: str

    def __post_init__(self):
        self.held = None if self.held is None else bool(self.held)


TEXTS = {
    1: "Comp(2) is the best method with N >= 100 (Table 1)",
    2: "all ORL methods beat Single task at every N (Table 1)",
    3: "Comp(CV) is almost as good as the best fixed-parameter method (Table 1)",
    4: "ORL values are near the optimum while Comp(1) is far below (Table 2)",
    5: "Sim degrades more than Comp in 10-D at N >= 100 (Tables 3 vs 1)",
    6: "too large a gating regularisation hurts Comp(2) (Figure 3(a))",
}
REG = re.compile(r"Comp\(M=2, reg=([0-9.e+-]+)\)|Comp\(2\)")


def _samples(df: pd.DataFrame, exp: str, obs_dim: int, metric: str) -> dict:
    """{(method, n): runs -> value} of one experiment's main run id."""
    g = df[(df["experiment"] == exp) & (df["obs_dim"] == obs_dim) & df[metric].notna()]
    if "run_id" in g.columns and (g["run_id"] == "main").any():
        g = g[g["run_id"] == "main"]
    return {
        (str(m), int(n)): grp.set_index("run")[metric].astype(float).sort_index()
        for (m, n), grp in g.groupby(["method", "n"])
    }


def _ns(s: dict) -> list[int]:
    return sorted({n for _, n in s})


def _best(s: dict, n: int, methods, higher=False) -> str | None:
    cand = [m for m in methods if (m, n) in s]
    if not cand:
        return None
    key = (lambda m: -s[(m, n)].mean()) if higher else (lambda m: s[(m, n)].mean())
    return min(cand, key=key)


def _significant(a, b, alpha, test) -> bool:
    p = p_value(a, b, test)
    return p is not None and p < alpha


def claim_comp2_best(s, alpha, test):
    ns = [n for n in _ns(s) if n >= 100]
    if not ns or not all(("Comp(2)", n) in s for n in ns):
        return None, "needs Comp(2) at some N >= 100"
    parts, held = [], True
    for n in ns:
        best = _best(s, n, [m for m, k in s if k == n])
        c2, b = s[("Comp(2)", n)], s[(best, n)]
        ok = best == "Comp(2)" or not _significant(c2, b, alpha, test)
        held &= ok
        vs = "best" if best == "Comp(2)" else f"best {best} {b.mean():.3f}"
        parts.append(f"N = {n}: Comp(2) {c2.mean():.3f}, {vs}{'' if ok else ' (significant)'}")
    return held, "; ".join(parts)


def claim_orl_beats_single(s, alpha, test):
    ns = [n for n in _ns(s) if ("Single task", n) in s]
    if not ns:
        return None, "needs Single task"
    worst = []
    held = True
    for n in ns:
        single = s[("Single task", n)]
        for m in [m for m, k in s if k == n and m != "Single task"]:
            x = s[(m, n)]
            ok = x.mean() < single.mean() and _significant(x, single, alpha, test)
            held &= ok
            if not ok:
                worst.append(f"{m} at N = {n} ({x.mean():.3f} vs {single.mean():.3f})")
    if held:
        return (
            True,
            f"every method below Single task, significantly, at N = {', '.join(map(str, ns))}",
        )
    return False, "not below Single task: " + "; ".join(worst)


def claim_cv_close(s, alpha, test):
    ns = [n for n in _ns(s) if ("Comp(CV)", n) in s]
    if not ns:
        return None, "needs Comp(CV)"
    parts, held = [], True
    for n in ns:
        best = _best(s, n, FIXED)
        if best is None:
            return None, "needs a fixed-parameter method"
        cv, b = s[("Comp(CV)", n)], s[(best, n)]
        ok = cv.mean() <= (1 + CLOSE) * b.mean() or not _significant(cv, b, alpha, test)
        held &= ok
        parts.append(f"N = {n}: Comp(CV) {cv.mean():.3f} vs {best} {b.mean():.3f}")
    return held, "; ".join(parts)


def claim_values(s, optimal: dict, alpha, test):
    need = ("Comp(CV)", "Sim(CV)", "Comp(1)")
    ns = [n for n in _ns(s) if all((m, n) in s for m in need)]
    if not ns or not optimal:
        return None, "needs Comp(CV), Sim(CV), Comp(1) values and the optimal value"
    top = max(ns)
    opt = optimal.get(top)
    near = {m: s[(m, top)].mean() for m in ("Comp(CV)", "Sim(CV)")}
    held = all(v >= (1 - CLOSE) * opt for v in near.values()) if opt and opt > 0 else False
    below = []
    for n in [n for n in ns if n >= 100]:
        for m in ("Comp(CV)", "Sim(CV)"):
            a, b = s[(m, n)], s[("Comp(1)", n)]
            if not (a.mean() > b.mean() and _significant(a, b, alpha, test)):
                held = False
                below.append(f"{m} not above Comp(1) at N = {n}")
    text = (
        f"N = {top}: Comp(CV) {near['Comp(CV)']:.3f}, Sim(CV) {near['Sim(CV)']:.3f}, "
        f"Comp(1) {s[('Comp(1)', top)].mean():.3f}, optimal {opt:.3f}"
    )
    return held, text + ("; " + "; ".join(below) if below else "")


def claim_sim_degrades(s2, s10, alpha, test):
    both = ("Sim(CV)", "Comp(CV)")
    ns = [n for n in _ns(s2) if n >= 100 and all((m, n) in s2 and (m, n) in s10 for m in both)]
    if not ns:
        return None, "needs Sim(CV) and Comp(CV) KL in 2-D and 10-D"
    parts, held = [], True
    for n in ns:
        d_sim = s10[("Sim(CV)", n)] - s2[("Sim(CV)", n)]
        d_comp = s10[("Comp(CV)", n)] - s2[("Comp(CV)", n)]
        ok = d_sim.mean() > d_comp.mean() and _significant(d_sim, d_comp, alpha, test)
        held &= ok
        parts.append(f"N = {n}: +{d_sim.mean():.3f} against +{d_comp.mean():.3f}")
    return held, "; ".join(parts)


def claim_reg_hurts(s, alpha, test):
    """Claim 6 on a reg sweep of Comp(2) (the fig3a experiment)."""
    regs = {}
    for m, n in s:
        hit = REG.fullmatch(m)
        if hit:
            regs.setdefault(n, {})[float(hit.group(1) or 1e-3)] = s[(m, n)]
    ns = [n for n in sorted(regs) if len(regs[n]) >= 3]
    if not ns:
        return None, "needs a sweep of Comp(M=2, reg=...) over 3 or more values"
    parts, held = [], True
    for n in ns:
        curve = regs[n]
        top = max(curve)
        low = min(curve, key=lambda r: curve[r].mean())
        ok = curve[top].mean() > curve[low].mean() and _significant(
            curve[top], curve[low], alpha, test
        )
        held &= ok
        parts.append(
            f"N = {n}: KL {curve[low].mean():.3f} at reg = {low:g}, "
            f"{curve[top].mean():.3f} at reg = {top:g}"
        )
    return held, "; ".join(parts)


def evaluate_claims(df: pd.DataFrame, like: dict[str, str], alpha=0.001, test="paired"):
    """Every claim that the store's experiments can test, as a list of Claim."""
    if df.empty:
        return []
    exps = sorted(df["experiment"].astype(str).unique())
    held_to = {e: like.get(e, e) for e in exps}
    two = [e for e in exps if held_to[e] == "paper-2d"]
    ten = [e for e in exps if held_to[e] == "paper-10d"]
    out = []
    for e in two:
        kl = _samples(df, e, 2, "kl")
        for num, fn in ((1, claim_comp2_best), (2, claim_orl_beats_single), (3, claim_cv_close)):
            if kl:
                out.append(Claim(num, TEXTS[num], e, *fn(kl, alpha, test)))
        if "value" in df.columns:
            val = _samples(df, e, 2, "value")
            if val:
                opt = _optimal(df, e)
                out.append(Claim(4, TEXTS[4], e, *claim_values(val, opt, alpha, test)))
    for e in [e for e in exps if e == "fig3a"]:
        kl = _samples(df, e, 2, "kl")
        if kl:
            out.append(Claim(6, TEXTS[6], e, *claim_reg_hurts(kl, alpha, test)))
    for e2 in two:
        for e10 in ten:
            s2, s10 = _samples(df, e2, 2, "kl"), _samples(df, e10, 10, "kl")
            if s2 and s10:
                held, ev = claim_sim_degrades(s2, s10, alpha, test)
                out.append(Claim(5, TEXTS[5], f"{e2} vs {e10}", held, ev))
    return sorted(out, key=lambda c: (c.number, c.experiment))


def _optimal(df, exp) -> dict[int, float]:
    g = df[(df["experiment"] == exp) & df.get("optimal_value", pd.Series(dtype=float)).notna()]
    return {int(n): float(v) for n, v in g.groupby("n")["optimal_value"].mean().items()}


def render_claims(claims: list[Claim], fmt: str, alpha: float, test: str) -> str:
    """The claims as a Markdown list, LaTeX itemize or plain text."""
    if not claims:
        return ""
    how = (
        f"Significance: two-sided {'paired' if test == 'paired' else 'Welch'} t-test, "
        f"alpha = {alpha:g}."
    )
    mark = {True: "held", False: "NOT held", None: "not testable"}
    if fmt == "latex":
        items = "\n".join(
            f"  \\item {_tex(c.text)} ({_tex(c.experiment)}): \\textbf{{{mark[c.held]}}}. "
            f"{_tex(c.evidence)}."
            for c in claims
        )
        return (
            "\\paragraph{The paper's claims.} "
            + _tex(how)
            + "\n\\begin{itemize}\n"
            + items
            + "\n\\end{itemize}\n"
        )
    head = "### The paper's claims, tested on this store" if fmt == "md" else "The paper's claims"
    bullet = "- " if fmt == "md" else "  "
    lines = [head, "", how, ""]
    for c in claims:
        verdict = f"**{mark[c.held]}**" if fmt == "md" else mark[c.held]
        lines.append(f"{bullet}{c.number}. {c.text} ({c.experiment}): {verdict}. {c.evidence}.")
    return "\n".join(lines) + "\n"


def _tex(text: str) -> str:
    from .render import latex_escape

    return latex_escape(text)


# --- calibration: the variants of one spec file against the paper ---------------------------
def calibration_rows(df: pd.DataFrame, manifest: dict, paper: pd.DataFrame | None, alpha, test):
    """One row per variant experiment held to paper-2d (e.g. calibrate-obs-std0.75): its
    setting, the mean |ours - paper| over Table 1's cells, Kendall's tau per N, claims 1-3."""
    from scipy import stats

    rows = []
    for entry in manifest.get("experiments", {}).values():
        spec = entry.get("spec", {}) if isinstance(entry, dict) else {}
        if not spec.get("variant") or spec.get("compare_with") != "paper-2d":
            continue
        exp = spec["name"]
        s = _samples(df, exp, 2, "kl")
        if not s:
            continue
        row = {"experiment": exp, "setting": spec["variant"]}
        if paper is not None:
            pub = paper[paper["table"] == 1]
            pub = {(r.method, int(r.N)): float(r.mean) for r in pub.itertuples()}
            diffs = [abs(v.mean() - pub[k]) for k, v in s.items() if k in pub]
            row["mad"] = float(np.mean(diffs)) if diffs else None
            for n in _ns(s):
                ms = [m for m in TABLE1_ORDER if (m, n) in s and (m, n) in pub]
                if len(ms) > 1:
                    tau = stats.kendalltau(
                        [s[(m, n)].mean() for m in ms], [pub[(m, n)] for m in ms]
                    )
                    row[f"tau_{n}"] = float(tau.statistic)
        for num, fn in ((1, claim_comp2_best), (2, claim_orl_beats_single), (3, claim_cv_close)):
            held = fn(s, alpha, test)[0]
            row[f"claim{num}"] = None if held is None else bool(held)
        rows.append(row)
    return sorted(rows, key=lambda r: r["setting"])


def render_calibration(rows: list[dict], fmt: str) -> str:
    if not rows:
        return ""
    taus = sorted({k for r in rows for k in r if k.startswith("tau_")}, key=lambda k: int(k[4:]))
    head = ["setting", "mean abs. diff. (Table 1)", *[f"tau N = {k[4:]}" for k in taus]]
    head += ["claim 1", "claim 2", "claim 3"]
    yn = {True: "held", False: "not held", None: "-"}
    body = []
    for r in rows:
        mad = f"{r['mad']:.3f}" if r.get("mad") is not None else "-"
        cells = [r["setting"], mad, *[f"{r[k]:.2f}" if k in r else "-" for k in taus]]
        body.append(cells + [yn[r[f"claim{i}"]] for i in (1, 2, 3)])
    if fmt == "latex":
        spec = "l" + "r" * (len(head) - 1)
        lines = [
            f"\\begin{{tabular}}{{{spec}}}",
            "\\toprule",
            " & ".join(head) + r" \\",
            "\\midrule",
        ]
        lines += [" & ".join(_tex(c) for c in b) + r" \\" for b in body]
        return "\n".join(lines + ["\\bottomrule", "\\end{tabular}"]) + "\n"
    lines = ["### Calibration: Table 1 against the paper per setting", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(b) + " |" for b in body]
    return "\n".join(lines) + "\n"


def claims_text(df, manifest, published, fmt: str, alpha: float, test: str) -> str:
    """The claims and the calibration table of a store, rendered ('' when none apply)."""
    from .tables import paper_like

    claims = evaluate_claims(df, paper_like(manifest), alpha, test)
    calib = calibration_rows(df, manifest, published, alpha, test)
    parts = [render_calibration(calib, fmt), render_claims(claims, fmt, alpha, test)]
    return "\n".join(p for p in parts if p)


def claims_json(df, manifest, published, alpha: float, test: str) -> dict:
    """The claims and calibration rows as JSON-ready dicts (``orl report --json``)."""
    from dataclasses import asdict

    from .tables import paper_like

    claims = evaluate_claims(df, paper_like(manifest), alpha, test)
    return {
        "claims": [asdict(c) for c in claims],
        "calibration": calibration_rows(df, manifest, published, alpha, test),
    }
