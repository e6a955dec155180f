"""The previous compiled EM loop, in numba, kept as the peer of the C extension that replaced it
(issue 21): ``benchmarks/em_engines.py`` times the two side by side, with numba's compile on a
cold cache. Run-for-run the procedure of ``orl_cli/estimators/_emloop_core.h``; its ``run`` takes
the arguments of ``orl_cli.estimators.em_compiled.run``. Not part of the package: numba comes
with the dev extra (through QuantEcon), and this module is imported only by the benchmark.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

_OPTS = dict(
    cache=__import__("os").environ.get("ORL_EM_NOCACHE") is None,
    nogil=True,
    error_model="numpy",
    boundscheck=False,
)

# the loops that sum over regions: reassociation lets LLVM vectorise the reductions (their
# order of summation is then fixed by the compiled code, as BLAS's is by its own)
_SUMS = dict(_OPTS, fastmath={"contract", "reassoc"})

LOG2E = 1.4426950408889634
LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts (fdlibm): n * LN2_HI is exact
LN2_LO = 1.90821492927058770002e-10
SHIFTER = 6755399441055744.0  # 1.5 * 2**52: x + SHIFTER rounds x to an integer in its low bits
SHIFTER_BITS = 0x4338000000000000
EXP_UNDERFLOW = -745.1332191019412  # below: libm's exp is 0
# 1 / k!, k = 0..12: |r| <= ln 2 / 2 leaves a truncation error below 2e-16
_C = [1.0 / math.factorial(k) for k in range(13)]
C0, C1, C2, C3, C4, C5, C6, C7, C8, C9, C10, C11, C12 = _C


@njit(**_OPTS, fastmath={"contract"})  # FMA in the polynomial: same accuracy, 1.4x faster
def vexp(x, out, tbits, sbits, n):
    """out[:n] = exp(x[:n]) for 1-D float64 arrays (x may be out); tbits and sbits are int64
    scratch arrays of length >= n. Three passes LLVM vectorises: reduction and polynomial,
    the exponent bits (the int64 view of x * log2 e + SHIFTER), the scaling by 2^n in two
    factors (so results in the subnormal range come out right)."""
    tf = tbits.view(np.float64)
    for i in range(n):
        xi = x[i]
        xc = xi if xi > -746.0 else -746.0
        xc = xc if xc < 709.7 else 709.7
        t = xc * LOG2E + SHIFTER
        tf[i] = t
        k = t - SHIFTER
        r = (xc - k * LN2_HI) - k * LN2_LO
        p = C12
        p = p * r + C11
        p = p * r + C10
        p = p * r + C9
        p = p * r + C8
        p = p * r + C7
        p = p * r + C6
        p = p * r + C5
        p = p * r + C4
        p = p * r + C3
        p = p * r + C2
        p = p * r + C1
        p = p * r + C0
        out[i] = p if xi >= EXP_UNDERFLOW else 0.0
    for i in range(n):
        k = tbits[i] - SHIFTER_BITS
        k1 = k >> 1
        tbits[i] = (k1 + 1023) << 52
        sbits[i] = (k - k1 + 1023) << 52
    sf = sbits.view(np.float64)
    for i in range(n):
        out[i] = out[i] * tf[i] * sf[i]


@njit(**_SUMS)
def _sum_log(tot, w, U, block):
    """sum_u w_u log tot_u for tot in [1, cap], 0/1 weights: logs of products of ``block``
    values at a time, as ``gating.sum_log``."""
    s = 0.0
    lo = 0
    while lo < U:
        hi = min(lo + block, U)
        p = 1.0
        for u in range(lo, hi):
            x = tot[u] * w[u]
            p *= x if x > 1.0 else 1.0
        s += math.log(p)
        lo = hi
    return s


@njit(**_SUMS)
def _gate_at(alpha, XT, w, reg, z, p, tot, tb, sb, M, d, U, block):
    """gating._at for one problem: z = alpha X' with max_m z = 0 (in z), p = softmax (in p);
    returns (ln, lp), sum_u w_u log Z_u and the log-prior."""
    for m in range(M):
        for u in range(U):
            z[m * U + u] = 0.0
        for i in range(d):
            a = alpha[m, i]
            for u in range(U):
                z[m * U + u] += a * XT[i, u]
    for u in range(U):
        tot[u] = z[u]
    for m in range(1, M):
        for u in range(U):
            v = z[m * U + u]
            tot[u] = v if v > tot[u] else tot[u]
    for m in range(M):
        for u in range(U):
            z[m * U + u] -= tot[u]
    vexp(z, p, tb, sb, M * U)
    for u in range(U):
        tot[u] = p[u]
    for m in range(1, M):
        for u in range(U):
            tot[u] += p[m * U + u]
    for m in range(M):
        for u in range(U):
            p[m * U + u] /= tot[u]
    ln = _sum_log(tot, w, U, block)
    lp = 0.0
    for m in range(M):
        for i in range(1, d):
            lp += alpha[m, i] * alpha[m, i]
    return ln, -0.5 * reg * lp


@njit(**_SUMS)
def _evaluate(beta, cells, cTt, w, z, ln, lp, lam, R, jn, lb, top, tot, tb, sb, M, U, NC, block):
    """_EMState.evaluate for one problem: the posterior R (M, U) and the penalised objective
    at beta and the gate (z, ln, lp); jn is scratch (the exp does not vectorise in place)."""
    C = len(cells)
    slb = 0.0
    for m in range(M):
        for j in range(NC):
            v = math.log(beta[m, j])
            lb[m, j] = v
            slb += v
    for m in range(M):
        for u in range(U):
            R[m * U + u] = 0.0
        for c in range(C):
            a = lb[m, cells[c]]
            for u in range(U):
                R[m * U + u] += a * cTt[c, u]
        for u in range(U):
            R[m * U + u] += z[m * U + u]
    for u in range(U):
        top[u] = R[u]
    for m in range(1, M):
        for u in range(U):
            v = R[m * U + u]
            top[u] = v if v > top[u] else top[u]
    for m in range(M):
        for u in range(U):
            jn[m * U + u] = R[m * U + u] - top[u]
    vexp(jn, R, tb, sb, M * U)
    for u in range(U):
        tot[u] = R[u]
    for m in range(1, M):
        for u in range(U):
            tot[u] += R[m * U + u]
    wt = 0.0
    for u in range(U):
        wt += w[u] * top[u]
    ll = wt + _sum_log(tot, w, U, block) - ln
    for m in range(M):
        for u in range(U):
            R[m * U + u] /= tot[u]
    return ll + lp + lam * slb


@njit(**_SUMS)
def _m_step_beta(R, cells, cTt, lam, beta, M, U, A, K):
    """_EMState.m_step_beta for one problem: beta = smooth(R @ counts)."""
    C = len(cells)
    for m in range(M):
        for j in range(A * K):
            beta[m, j] = 0.0
        for c in range(C):
            s = 0.0
            for u in range(U):
                s += R[m * U + u] * cTt[c, u]
            beta[m, cells[c]] = s
        for a in range(A):
            t = 0.0
            for k in range(K):
                t += beta[m, a * K + k]
            t += K * lam
            for k in range(K):
                beta[m, a * K + k] = (beta[m, a * K + k] + lam) / t


@njit(**_OPTS)
def _solve(h, g, n, x):
    """x = h^-1 g by Gaussian elimination with partial pivoting (h and g overwritten);
    False where a pivot is exactly 0 (LAPACK's singular)."""
    for col in range(n):
        piv = col
        best = abs(h[col, col])
        for r in range(col + 1, n):
            v = abs(h[r, col])
            if v > best:
                best, piv = v, r
        if best == 0.0:
            return False
        if piv != col:
            for j in range(n):
                h[col, j], h[piv, j] = h[piv, j], h[col, j]
            g[col], g[piv] = g[piv], g[col]
        inv = 1.0 / h[col, col]
        for r in range(col + 1, n):
            f = h[r, col] * inv
            if f != 0.0:
                for j in range(col + 1, n):
                    h[r, j] -= f * h[col, j]
                g[r] -= f * g[col]
    for r in range(n - 1, -1, -1):
        s = g[r]
        for j in range(r + 1, n):
            s -= h[r, j] * x[j]
        x[r] = s / h[r, r]
    return True


@njit(**_SUMS)
def _gain(R, w, z_old, z_new, ln_old, ln_new, lp_old, lp_new, M, U):
    fit = 0.0
    for m in range(M):
        for u in range(U):
            fit += w[u] * R[m * U + u] * (z_new[m * U + u] - z_old[m * U + u])
    return fit - (ln_new - ln_old) + lp_new - lp_old


@njit(**_SUMS)
def _gate_m_step(R, X, XT, XXT, ti, tj, w, reg, step, alpha, z, p, ln, lp, ws, M, d, U, block):
    """SoftmaxGating.m_step for one problem: alpha, z, p updated in place; returns (ln, lp)."""
    grad, anew, atry, h, g, delta, s, z2, p2, tot, tb, sb = ws
    K = M - 1
    D = K * d
    T = len(ti)
    # gradient of Q
    for m in range(M):
        for u in range(U):
            z2[u] = w[u] * (R[m * U + u] - p[m * U + u])  # z2: scratch until _gate_at
        for i in range(d):
            acc = 0.0
            for u in range(U):
                acc += z2[u] * XT[i, u]
            grad[m, i] = acc - (alpha[m, i] * reg if i > 0 else 0.0)
    # the reduced Hessian's weights s (K K, U)
    if M == 2:
        for u in range(U):
            s[0, u] = 4.0 * w[u] * p[u] * p[U + u]
    else:
        for k in range(K):
            for q in range(K):
                for u in range(U):
                    dk = p[k * U + u] - p[K * U + u]
                    dq = p[q * U + u] - p[K * U + u]
                    v = -w[u] * dk * dq + w[u] * p[K * U + u]
                    if k == q:
                        v += w[u] * p[k * U + u]
                    s[k * K + q, u] = v
    for k in range(K):
        for q in range(k, K):
            for t in range(T):
                acc = 0.0
                for u in range(U):
                    acc += s[k * K + q, u] * XXT[t, u]
                i, j = ti[t], tj[t]
                h[k * d + i, q * d + j] = acc
                h[k * d + j, q * d + i] = acc
                h[q * d + i, k * d + j] = acc
                h[q * d + j, k * d + i] = acc
    for k in range(K):
        for q in range(K):
            f = reg * (2.0 if k == q else 1.0)
            for i in range(1, d):
                h[k * d + i, q * d + i] += f
    sd = 0.0
    for r in range(D):
        sd += h[r, r]
    ridge = (1e-10 / D) * sd + 1e-12
    for r in range(D):
        h[r, r] += ridge
    for k in range(K):
        for i in range(d):
            g[k * d + i] = grad[k, i] - grad[K, i]
    ok = _solve(h, g, D, delta)
    for m in range(M):
        for i in range(d):
            anew[m, i] = alpha[m, i]
    if ok:
        for i in range(d):
            sdel = 0.0
            for k in range(K):
                anew[k, i] += delta[k * d + i]
                sdel += delta[k * d + i]
            anew[K, i] -= sdel
    ln2, lp2 = _gate_at(anew, XT, w, reg, z2, p2, tot, tb, sb, M, d, U, block)
    if _gain(R, w, z, z2, ln, ln2, lp, lp2, M, U) > 0.0:
        for m in range(M):
            for i in range(d):
                alpha[m, i] = anew[m, i]
        z[: M * U] = z2[: M * U]
        p[: M * U] = p2[: M * U]
        return ln2, lp2
    # shorter steps: 1/2, 1/4, 1/8 of the Newton step, then the bound step
    for attempt in range(4):
        for m in range(M):
            for i in range(d):
                if attempt < 3:
                    frac = 0.5 / (1 << attempt)
                    atry[m, i] = alpha[m, i] + frac * (anew[m, i] - alpha[m, i])
                else:
                    acc = 0.0
                    for j in range(d):
                        acc += grad[m, j] * step[i, j]
                    atry[m, i] = alpha[m, i] + acc
        ln2, lp2 = _gate_at(atry, XT, w, reg, z2, p2, tot, tb, sb, M, d, U, block)
        if _gain(R, w, z, z2, ln, ln2, lp, lp2, M, U) > 0.0:
            for m in range(M):
                for i in range(d):
                    alpha[m, i] = atry[m, i]
            z[: M * U] = z2[: M * U]
            p[: M * U] = p2[: M * U]
            return ln2, lp2
    return ln, lp


@njit(**_OPTS)
def _theta(beta, alpha, out, M, NC, d):
    """components.theta for one problem: log beta, then alpha, flat."""
    for m in range(M):
        for j in range(NC):
            out[m * NC + j] = math.log(beta[m, j])
    o = M * NC
    for m in range(M):
        for i in range(d):
            out[o + m * d + i] = alpha[m, i]


@njit(**_OPTS)
def fit_problems(
    cT,
    cTt,
    cells,
    w_fold,
    X,
    XT,
    XXT,
    ti,
    tj,
    fold,
    regs,
    steps,
    tol_abs,
    R0,
    beta0,
    alpha0,
    warm,
    lam,
    n_actions,
    max_iter,
    record,
    beta_out,
    alpha_out,
    R_out,
    obj_out,
    conv_out,
    n_iter_out,
    hist,
):
    """Run EM on every problem b: fold ``fold[b]`` (cT (F, U, C) counts of the seen
    ``cells``, cTt its transpose, w_fold (F, U) data masks), gating strength ``regs[b]``,
    bound-step matrix ``steps[b]``; from R0[b % len(R0)] (cold) or beta0[b], alpha0[b]
    (``warm``). Writes the final parameters, posterior, objective, convergence and number
    of iterations per problem, and (``record``) the objective per iteration in hist."""
    B = len(fold)
    U = cT.shape[1]
    M = beta_out.shape[1]
    NC = beta_out.shape[2]
    d = X.shape[1]
    A = n_actions
    K = NC // A
    K1 = M - 1 if M > 1 else 1
    D = K1 * d
    n = M * U
    block = max(1, int(1000 // max(math.log2(M), 1.0)))
    z = np.empty(n)
    p = np.empty(n)
    R = np.empty(n)
    Rt = np.empty(n)
    jn = np.empty(n)
    top = np.empty(max(U, 1))
    tot = np.empty(max(U, 1))
    nb = max(n, M * NC)
    tb = np.empty(nb, np.int64)
    sb = np.empty(nb, np.int64)
    lb = np.empty((M, NC))
    beta = np.empty((M, NC))
    beta2 = np.empty((M, NC))
    alpha = np.empty((M, d))
    alpha2 = np.empty((M, d))
    z_s = np.empty(n)
    p_s = np.empty(n)
    P = M * NC + M * d
    th0 = np.empty(P)
    th1 = np.empty(P)
    th2 = np.empty(P)
    flat = np.empty(P)
    ws = (
        np.empty((M, d)),
        np.empty((M, d)),
        np.empty((M, d)),
        np.empty((D, D)),
        np.empty(D),
        np.empty(D),
        np.empty((K1 * K1, max(U, 1))),
        np.empty(n),
        np.empty(n),
        np.empty(max(U, 1)),
        np.empty(nb, np.int64),
        np.empty(nb, np.int64),
    )
    for b in range(B):
        f = fold[b]
        w = w_fold[f]
        reg = regs[b]
        cTtf = cTt[f]
        tol = tol_abs[b]
        if warm:
            for m in range(M):
                for j in range(NC):
                    beta[m, j] = beta0[b, m, j]
                for i in range(d):
                    alpha[m, i] = alpha0[b, m, i]
            ln, lp = _gate_at(alpha, XT, w, reg, z, p, tot, tb, sb, M, d, U, block)
        else:
            r0 = R0[b % len(R0)]
            for m in range(M):
                for u in range(U):
                    R[m * U + u] = r0[m, u]
            _m_step_beta(R, cells, cTtf, lam, beta, M, U, A, K)
            alpha[:, :] = 0.0
            ln, lp = _gate_at(alpha, XT, w, reg, z, p, tot, tb, sb, M, d, U, block)
            if M > 1:
                ln, lp = _gate_m_step(
                    R, X, XT, XXT, ti, tj, w, reg, steps[b], alpha, z, p, ln, lp, ws, M, d, U,
                    block,
                )  # fmt: skip
        obj = -np.inf
        converged = False
        it = 0
        for it in range(1, max_iter + 1):
            new = _evaluate(beta, cells, cTtf, w, z, ln, lp, lam, R, jn, lb, top, tot, tb, sb, M, U,
                            NC, block)  # fmt: skip
            done = new - obj < tol
            obj = new
            if record:
                hist[it - 1, b] = obj
            if done:
                converged = True
                break
            if it == max_iter:
                break
            if it % 3 == 0:  # SQUAREM from th0 -> th1 -> the current parameters
                _theta(beta, alpha, th2, M, NC, d)
                sr = 0.0
                sv = 0.0
                for q in range(P):
                    rq = th1[q] - th0[q]
                    vq = th2[q] - th1[q] - rq
                    sr += rq * rq
                    sv += vq * vq
                st = -math.sqrt(sr / sv)
                if st != st:
                    st = -1.0
                st = st if st > -64.0 else -64.0
                st = st if st < -1.0 else -1.0
                sane = True
                for q in range(P):
                    rq = th1[q] - th0[q]
                    vq = th2[q] - th1[q] - rq
                    flat[q] = th0[q] - 2.0 * st * rq + st * st * vq
                    if not math.isfinite(flat[q]):
                        sane = False
                # normalize_beta: a softmax over outcomes per (component, action) row
                for m in range(M):
                    for a in range(A):
                        o = m * NC + a * K
                        mx = flat[o]
                        for k in range(1, K):
                            mx = flat[o + k] if flat[o + k] > mx else mx
                        for k in range(K):
                            beta2[m, a * K + k] = flat[o + k] - mx
                b2 = beta2.reshape(M * NC)
                e2 = lb.reshape(M * NC)  # lb: scratch here
                e2[:] = b2
                vexp(e2, b2, tb, sb, M * NC)
                for m in range(M):
                    for a in range(A):
                        t = 0.0
                        for k in range(K):
                            t += beta2[m, a * K + k]
                        for k in range(K):
                            beta2[m, a * K + k] /= t
                            if not beta2[m, a * K + k] > 0.0:
                                sane = False
                if st < -1.0 and sane:
                    o = M * NC
                    for m in range(M):
                        for i in range(d):
                            alpha2[m, i] = flat[o + m * d + i]
                    ln2, lp2 = _gate_at(alpha2, XT, w, reg, z_s, p_s, tot, tb, sb, M, d, U,
                                        block)  # fmt: skip
                    new = _evaluate(beta2, cells, cTtf, w, z_s, ln2, lp2, lam, Rt, jn, lb, top,
                                    tot, tb, sb, M, U, NC, block)  # fmt: skip
                    if new > obj:
                        obj = new
                        beta[:, :] = beta2
                        alpha[:, :] = alpha2
                        z[:] = z_s
                        p[:] = p_s
                        ln, lp = ln2, lp2
                        R[:] = Rt
            elif it % 3 == 1:
                _theta(beta, alpha, th0, M, NC, d)
            else:
                _theta(beta, alpha, th1, M, NC, d)
            _m_step_beta(R, cells, cTtf, lam, beta, M, U, A, K)
            if M > 1:
                ln, lp = _gate_m_step(
                    R, X, XT, XXT, ti, tj, w, reg, steps[b], alpha, z, p, ln, lp, ws, M, d, U,
                    block,
                )  # fmt: skip
        if record:
            for j in range(it, max_iter):
                hist[j, b] = obj
        for m in range(M):
            for j in range(NC):
                beta_out[b, m, j] = beta[m, j]
            for i in range(d):
                alpha_out[b, m, i] = alpha[m, i]
            for u in range(U):
                R_out[b, m, u] = R[m * U + u]
        obj_out[b] = obj
        conv_out[b] = converged
        n_iter_out[b] = it


def _c(a, dtype=np.float64):
    """a as a C-contiguous, writeable array of dtype: the one signature the cache holds."""
    return np.require(a, dtype, ["C_CONTIGUOUS", "WRITEABLE"])


def run(cT, w_fold, X, fold, regs, steps, tol_abs, lam, n_actions, M, n_cells, max_iter, *,
        R0=None, beta0=None, alpha0=None, record=False):  # fmt: skip
    """The arrays of every problem after EM (see ``fit_problems``): (beta, alpha, R, obj,
    converged, n_iter, hist). cT (F, U, n_cells) counts of the regions with data in some
    fold, X (U, d) their design (intercept first)."""
    F, U, _ = cT.shape
    cells = np.flatnonzero(cT.any(axis=(0, 1))).astype(np.int64)
    c = _c(cT[..., cells])
    ct = np.ascontiguousarray(np.swapaxes(c, -1, -2))
    X = _c(X)
    d = X.shape[1]
    ti, tj = np.triu_indices(d)
    XXT = np.ascontiguousarray((X[:, ti] * X[:, tj]).T)
    B = len(fold)
    warm = R0 is None
    if warm:
        R0 = np.zeros((1, M, U))
    else:
        beta0, alpha0 = np.zeros((1, M, n_cells)), np.zeros((1, M, d))
    out = (
        np.empty((B, M, n_cells)),
        np.empty((B, M, d)),
        np.empty((B, M, U)),
        np.empty(B),
        np.zeros(B, dtype=np.bool_),
        np.zeros(B, dtype=np.int64),
        np.empty((max_iter if record else 1, B)),
    )
    fit_problems(
        c,
        ct,
        cells,
        _c(w_fold),
        X,
        np.ascontiguousarray(X.T),
        XXT,
        ti.astype(np.int64),
        tj.astype(np.int64),
        _c(fold, np.int64),
        _c(regs),
        _c(steps),
        _c(tol_abs),
        _c(R0),
        _c(beta0),
        _c(alpha0),
        bool(warm),
        float(lam),
        int(n_actions),
        int(max_iter),
        bool(record),
        *out,
    )
    return out


def warm_cache() -> None:
    """Compile (or load) the kernel once on a small problem: ``make install`` runs this."""
    rng = np.random.default_rng(0)
    U, M, d = 6, 2, 3
    cT = rng.integers(0, 3, size=(1, U, 36)).astype(float)
    X = np.hstack([np.ones((U, 1)), rng.normal(size=(U, d - 1))])
    R0 = rng.dirichlet(np.ones(M), size=(2, U)).swapaxes(-1, -2)
    steps = np.tile(np.eye(d), (2, 1, 1))
    args = (cT, np.ones((1, U)), X, np.zeros(2, int), np.ones(2), steps, np.full(2, 1e-5))
    run(*args, 0.25, 4, M, 36, 20, R0=R0)
    vexp(np.zeros(4), np.empty(4), np.empty(4, np.int64), np.empty(4, np.int64), 4)


if __name__ == "__main__":
    import time

    t0 = time.process_time()
    warm_cache()
    cpu = time.process_time() - t0
    print(f"em_compiled: kernel compiled or loaded from the cache in {cpu:.1f} s CPU")
    sys.exit(0)
