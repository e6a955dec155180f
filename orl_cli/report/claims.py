"""The paper's qualitative claims (section 5), tested on the results of a store.

Numbers close to the published ones do not make a reproduction if the paper's conclusions do
not follow from them, so ``orl report`` lists each claim with held / not held and the test
behind it. A claim is *held* only when the paper's sentence holds as written; where a weaker
reading holds (e.g. "not significantly worse than the best" for "the best") the verdict is
*not held* and the evidence says what does hold. Significance: the table's bolding test
(``significance.p_value``, two-sided, paired over runs by default) at ``alpha``. The claims
(section 5, Tables 1-4, Figure 3(a)), in the paper's words:

1. "Comp(2) is performing the best overall with 100 or more samples" (Table 1): at every
   N >= 100, Comp(2) has the lowest mean KL. When it has not, the evidence says whether it is
   at least not significantly worse than the best.
2. "All ORL methods outperform the Single task ... even with just 50 samples" (Table 1): at
   every N, every method but Single task has a lower mean KL, significantly.
3. "Comp(CV) is performing almost as well as the best fixed parameter version" (Table 1): at
   every N, Comp(CV)'s mean KL is within 10 % of the best of Comp(1), Comp(2), Comp(3) and
   Sim(fixed), or not significantly worse than it.
4. "The two ORL methods have similar performance and obtain significantly higher value than
   unified task ('Comp(1)') and single task. They are quite close to the value of optimal
   policy" (Table 2), all three parts: (a) at every N, Comp(CV) and Sim(CV) values do not
   differ significantly; (b) at every N, both are significantly above Comp(1) and Single task;
   (c) at the largest N, both are within 10 % of the optimal value.
5. "The similarity-based approach has worsened more than the component-based approach" in 10-D
   (Tables 3 vs 1): at every N >= 100 (the paper's own numbers show it from N = 100 on), the KL
   increase from 2-D to 10-D of Sim(CV) exceeds that of Comp(CV), significantly (paired over
   runs, which share their datasets).
6. "If the regularization is not too big the component-based ORL has good performance"
   (Figure 3(a)): at each N, Comp(2)'s KL at the largest reg swept is significantly above its
   smallest KL over the sweep (too big a reg hurts).
7. "The component-based method slightly outperforms similarity-based method, significantly
   only for N = 100" (Table 4): at every N >= 100 (the paper's own Table 4 has Sim(CV) ahead at
   N = 50), Comp(CV)'s mean value is above Sim(CV)'s; the difference is significant at
   N = 100 and at no larger N.

Experiments are held to the paper's tables by name (paper-2d, paper-10d) or by their spec's
``compare_with``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pandas as pd

from .significance import p_value

FIXED = ("Comp(1)", "Comp(2)", "Comp(3)", "Sim(fixed)")
CLOSE = 0.10  # "almost as well": within 10 % (claim 3); "quite close to optimal" (claim 4)
ORL = ("Comp(CV)", "Sim(CV)")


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
    4: "the two ORL methods have similar values, significantly above Comp(1) and Single task, "
    "near the optimum (Table 2)",
    5: "Sim degrades more than Comp in 10-D at N >= 100 (Tables 3 vs 1)",
    6: "too large a gating regularisation hurts Comp(2) (Figure 3(a))",
    7: "Comp beats Sim on value in 10-D, significantly only at N = 100 (Table 4)",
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


def _p(a, b, test) -> str:
    """'p = 0.0012' (two significant digits), or 'p n/a' when the test is not possible."""
    p = p_value(a, b, test)
    return "p n/a" if p is None else f"p = {p:.2g}"


def comp2_not_worse(s, alpha, test) -> bool | None:
    """Claim 1's weaker reading: at every N >= 100 Comp(2) is the best or not significantly
    worse than the best (the bolding test). None when Comp(2) is missing."""
    ns = [n for n in _ns(s) if n >= 100]
    if not ns or not all(("Comp(2)", n) in s for n in ns):
        return None
    ok = True
    for n in ns:
        best = _best(s, n, [m for m, k in s if k == n])
        ok &= best == "Comp(2)" or not _significant(s[("Comp(2)", n)], s[(best, n)], alpha, test)
    return ok


def claim_comp2_best(s, alpha, test):
    ns = [n for n in _ns(s) if n >= 100]
    if not ns or not all(("Comp(2)", n) in s for n in ns):
        return None, "needs Comp(2) at some N >= 100"
    parts, held = [], True
    for n in ns:
        best = _best(s, n, [m for m, k in s if k == n])
        c2, b = s[("Comp(2)", n)], s[(best, n)]
        if best == "Comp(2)":
            parts.append(f"N = {n}: Comp(2) {c2.mean():.3f}, the best")
            continue
        held = False
        sig = _significant(c2, b, alpha, test)
        parts.append(
            f"N = {n}: Comp(2) {c2.mean():.3f}, best {best} {b.mean():.3f} "
            f"({_p(c2, b, test)}, {'significant' if sig else 'not significant'})"
        )
    if held:
        return True, "; ".join(parts)
    weak = comp2_not_worse(s, alpha, test)
    lead = (
        "Comp(2) is not the best, but not significantly worse than the best at every N >= 100"
        if weak
        else "Comp(2) is not the best, and significantly worse than the best at some N >= 100"
    )
    return False, lead + ": " + "; ".join(parts)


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
        if cv.mean() <= b.mean():
            why = "lower"
        elif cv.mean() <= (1 + CLOSE) * b.mean():
            why = "within 10 %"
        elif not _significant(cv, b, alpha, test):
            why = f"not significantly worse, {_p(cv, b, test)}"
        else:
            held, why = False, f"more than 10 % worse, significantly, {_p(cv, b, test)}"
        parts.append(f"N = {n}: Comp(CV) {cv.mean():.3f} vs {best} {b.mean():.3f} ({why})")
    return held, "; ".join(parts)


def claim_values(s, optimal: dict, alpha, test):
    """Claim 4, the paper's whole sentence on Table 2: similar, above the baselines, near."""
    need = ("Comp(CV)", "Sim(CV)", "Comp(1)")
    ns = [n for n in _ns(s) if all((m, n) in s for m in need)]
    if not ns or not optimal:
        return None, "needs Comp(CV), Sim(CV), Comp(1) values and the optimal value"
    # (a) "the two ORL methods have similar performance": no significant difference at any N
    differ = []
    for n in ns:
        a, b = s[("Comp(CV)", n)], s[("Sim(CV)", n)]
        if _significant(a, b, alpha, test):
            differ.append(f"{n} ({a.mean():.3f} vs {b.mean():.3f}, {_p(a, b, test)})")
    similar = (
        "Comp(CV) and Sim(CV) similar (no significant difference) at every N"
        if not differ
        else "Comp(CV) and Sim(CV) differ significantly at N = " + ", ".join(differ)
    )
    # (b) "significantly higher value than unified task ('Comp(1)') and single task"
    below = []
    for n in ns:
        for base in ("Comp(1)", "Single task"):
            if (base, n) not in s:
                continue
            for m in ORL:
                a, b = s[(m, n)], s[(base, n)]
                if not (a.mean() > b.mean() and _significant(a, b, alpha, test)):
                    below.append(f"{m} not significantly above {base} at N = {n}")
    bases = "Comp(1) and Single task" if any(k[0] == "Single task" for k in s) else "Comp(1)"
    above = f"both significantly above {bases} at every N" if not below else "; ".join(below)
    # (c) "quite close to the value of optimal policy": within 10 % at the largest N
    top = max(ns)
    opt = optimal.get(top)
    near = {m: s[(m, top)].mean() for m in ORL}
    close = all(v >= (1 - CLOSE) * opt for v in near.values()) if opt and opt > 0 else False
    text = (
        f"N = {top}: Comp(CV) {near['Comp(CV)']:.3f}, Sim(CV) {near['Sim(CV)']:.3f}, "
        f"Comp(1) {s[('Comp(1)', top)].mean():.3f}, optimal {opt:.3f} "
        f"({'both' if close else 'not both'} within 10 % of it)"
    )
    held = not differ and not below and close
    return held, f"{similar}; {above}; {text}"


def claim_sim_degrades(s2, s10, alpha, test):
    both = ("Sim(CV)", "Comp(CV)")
    ns = [n for n in _ns(s2) if n >= 100 and all((m, n) in s2 and (m, n) in s10 for m in both)]
    if not ns:
        return None, "needs Sim(CV) and Comp(CV) KL in 2-D and 10-D"
    parts, held = [], True
    for n in ns:
        d_sim = s10[("Sim(CV)", n)] - s2[("Sim(CV)", n)]
        d_comp = s10[("Comp(CV)", n)] - s2[("Comp(CV)", n)]
        more = d_sim.mean() > d_comp.mean()
        sig = _significant(d_sim, d_comp, alpha, test)
        held &= more and sig
        verdict = (
            "Sim more, significantly"
            if more and sig
            else ("Sim more, not significantly" if more else "Comp more")
        )
        parts.append(
            f"N = {n}: +{d_sim.mean():.3f} (Sim) against +{d_comp.mean():.3f} (Comp), "
            f"{_p(d_sim, d_comp, test)}, {verdict}"
        )
    return held, "; ".join(parts)


def claim_comp_beats_sim_10d(s, alpha, test):
    """Claim 7 on Table 4: Comp(CV) above Sim(CV) at N >= 100, significantly only at 100."""
    ns = [n for n in _ns(s) if n >= 100 and all((m, n) in s for m in ORL)]
    if 100 not in ns:
        return None, "needs Comp(CV) and Sim(CV) values at N = 100"
    parts, held = [], True
    for n in ns:
        a, b = s[("Comp(CV)", n)], s[("Sim(CV)", n)]
        above = a.mean() > b.mean()
        sig = _significant(a, b, alpha, test)
        held &= above and (sig if n == 100 else not sig)
        state = "significant" if sig else "not significant"
        parts.append(
            f"N = {n}: Comp(CV) {a.mean():.3f} vs Sim(CV) {b.mean():.3f} "
            f"({_p(a, b, test)}, {state})"
        )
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
    if "value" in df.columns:
        for e in ten:
            val = _samples(df, e, 10, "value")
            if val:
                out.append(Claim(7, TEXTS[7], e, *claim_comp_beats_sim_10d(val, alpha, test)))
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
        f"alpha = {alpha:g}. A claim is held only when the paper's sentence holds as written; "
        "a weaker reading that holds is stated in the evidence of a claim not held."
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
