/* The EM loop itself, included by _emloop.c once per instruction set (ISA(name) gives each
 * copy its own names): see _emloop.c. */

/* out[:n] = exp(x[:n]): Cody-Waite reduction, degree-12 Taylor (|r| <= ln 2 / 2 leaves a
 * truncation error below 2e-16), the power of two 2^k built in the exponent bits in two
 * factors (so results in the subnormal range come out right). Branch-free, so it vectorises:
 * NumPy's exp is scalar libm on machines without AVX-512. */
INLINE void ISA(vexp)(const double *restrict x, double *restrict out, Py_ssize_t n) {
    SIMD
    for (Py_ssize_t i = 0; i < n; i++) {
        double xi = x[i];
        double xc = xi > -746.0 ? xi : -746.0;
        xc = xc < 709.7 ? xc : 709.7;
        double t = xc * LOG2E + SHIFTER;
        double k = t - SHIFTER;
        double r = (xc - k * LN2_HI) - k * LN2_LO;
        double p = 1.0 / 479001600.0;
        p = p * r + 1.0 / 39916800.0;
        p = p * r + 1.0 / 3628800.0;
        p = p * r + 1.0 / 362880.0;
        p = p * r + 1.0 / 40320.0;
        p = p * r + 1.0 / 5040.0;
        p = p * r + 1.0 / 720.0;
        p = p * r + 1.0 / 120.0;
        p = p * r + 1.0 / 24.0;
        p = p * r + 1.0 / 6.0;
        p = p * r + 0.5;
        p = p * r + 1.0;
        p = p * r + 1.0;
        int64_t tb;
        memcpy(&tb, &t, 8);
        int64_t kk = tb - SHIFTER_BITS;
        int64_t k1 = kk >> 1;
        int64_t e1 = (k1 + 1023) << 52, e2 = (kk - k1 + 1023) << 52;
        double s1, s2;
        memcpy(&s1, &e1, 8);
        memcpy(&s2, &e2, 8);
        p = xi >= EXP_UNDERFLOW ? p : 0.0;
        out[i] = p * s1 * s2;
    }
}

/* sum_u w_u log tot_u for tot in [1, cap], 0/1 weights: logs of products of ``block`` values
 * at a time, as gating.sum_log. */
INLINE double ISA(sum_log)(const double *tot, const double *w, int U, int block) {
    double s = 0.0;
    for (int lo = 0; lo < U; lo += block) {
        int hi = lo + block < U ? lo + block : U;
        double p = 1.0;
        SIMD_PROD(p)
        for (int u = lo; u < hi; u++) {
            double x = tot[u] * w[u];
            p *= x > 1.0 ? x : 1.0;
        }
        s += log(p);
    }
    return s;
}

/* column-wise max over m of a (M, U) array into top, then out = a - top */
INLINE void ISA(shift_by_max)(const double *a, double *out, double *top, int M, int U) {
    memcpy(top, a, sizeof(double) * U);
    for (int m = 1; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) {
            double v = a[m * U + u];
            top[u] = v > top[u] ? v : top[u];
        }
    }
    for (int m = 0; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) out[m * U + u] = a[m * U + u] - top[u];
    }
}

/* column sums of a (M, U) array into tot; then, with ``divide``, a /= tot */
INLINE void ISA(column_sums)(double *a, double *tot, int M, int U, int divide) {
    memcpy(tot, a, sizeof(double) * U);
    for (int m = 1; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) tot[u] += a[m * U + u];
    }
    if (!divide) return;
    for (int m = 0; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) a[m * U + u] /= tot[u];
    }
}

/* gating._at for one problem: z = alpha X' with max_m z = 0 (in z), p = softmax (in p);
 * returns sum_u w_u log Z_u, the log-prior in *lp. */
INLINE double ISA(gate_at)(const double *alpha, const double *XT, const double *w, double reg,
                      double *z, double *p, double *tot, int M, int d, int U, int block,
                      double *lp) {
    for (int m = 0; m < M; m++) {
        double *zm = z + (Py_ssize_t)m * U;
        memset(zm, 0, sizeof(double) * U);
        for (int i = 0; i < d; i++) {
            double a = alpha[m * d + i];
            const double *xi = XT + (Py_ssize_t)i * U;
            SIMD
            for (int u = 0; u < U; u++) zm[u] += a * xi[u];
        }
    }
    ISA(shift_by_max)(z, z, tot, M, U);
    ISA(vexp)(z, p, (Py_ssize_t)M * U);
    ISA(column_sums)(p, tot, M, U, 1);
    double ln = ISA(sum_log)(tot, w, U, block);
    double s = 0.0;
    for (int m = 0; m < M; m++)
        for (int i = 1; i < d; i++) s += alpha[m * d + i] * alpha[m * d + i];
    *lp = -0.5 * reg * s;
    return ln;
}

/* _EMState.evaluate for one problem: the posterior R (M, U) and the penalised objective at
 * beta and the gate (z, ln, lp); jn is scratch (the exp does not vectorise in place). */
INLINE double ISA(evaluate)(const double *beta, const int64_t *cells, int C, const double *cTt,
                       const double *w, const double *z, double ln, double lp, double lam,
                       double *R, double *jn, double *lb, double *top, double *tot, int M,
                       int U, int NC, int block) {
    double slb = 0.0;
    for (int j = 0; j < M * NC; j++) {
        double v = log(beta[j]);
        lb[j] = v;
        slb += v;
    }
    for (int m = 0; m < M; m++) {
        double *Rm = R + (Py_ssize_t)m * U;
        memset(Rm, 0, sizeof(double) * U);
        for (int c = 0; c < C; c++) {
            double a = lb[m * NC + cells[c]];
            const double *ct = cTt + (Py_ssize_t)c * U;
            SIMD
            for (int u = 0; u < U; u++) Rm[u] += a * ct[u];
        }
        const double *zm = z + (Py_ssize_t)m * U;
        SIMD
        for (int u = 0; u < U; u++) Rm[u] += zm[u];
    }
    ISA(shift_by_max)(R, jn, top, M, U);
    ISA(vexp)(jn, R, (Py_ssize_t)M * U);
    ISA(column_sums)(R, tot, M, U, 0);
    double wt = 0.0;
    SIMD_SUM(wt)
    for (int u = 0; u < U; u++) wt += w[u] * top[u];
    double ll = wt + ISA(sum_log)(tot, w, U, block) - ln;
    for (int m = 0; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) R[m * U + u] /= tot[u];
    }
    return ll + lp + lam * slb;
}

/* _EMState.m_step_beta for one problem: beta = smooth(R @ counts) */
INLINE void ISA(m_step_beta)(const double *R, const int64_t *cells, int C, const double *cTt,
                        double lam, double *beta, int M, int U, int A, int K) {
    for (int m = 0; m < M; m++) {
        double *bm = beta + (Py_ssize_t)m * A * K;
        memset(bm, 0, sizeof(double) * A * K);
        const double *Rm = R + (Py_ssize_t)m * U;
        for (int c = 0; c < C; c++) {
            const double *ct = cTt + (Py_ssize_t)c * U;
            double s = 0.0;
            SIMD_SUM(s)
            for (int u = 0; u < U; u++) s += Rm[u] * ct[u];
            bm[cells[c]] = s;
        }
        for (int a = 0; a < A; a++) {
            double t = 0.0;
            for (int k = 0; k < K; k++) t += bm[a * K + k];
            t += K * lam;
            for (int k = 0; k < K; k++) bm[a * K + k] = (bm[a * K + k] + lam) / t;
        }
    }
}

/* x = h^-1 g by Gaussian elimination with partial pivoting (h and g overwritten); 0 where a
 * pivot is exactly 0 (LAPACK's singular). */
INLINE int ISA(solve)(double *h, double *g, int n, double *x) {
    for (int col = 0; col < n; col++) {
        int piv = col;
        double best = fabs(h[col * n + col]);
        for (int r = col + 1; r < n; r++) {
            double v = fabs(h[r * n + col]);
            if (v > best) {
                best = v;
                piv = r;
            }
        }
        if (best == 0.0) return 0;
        if (piv != col) {
            for (int j = 0; j < n; j++) {
                double t = h[col * n + j];
                h[col * n + j] = h[piv * n + j];
                h[piv * n + j] = t;
            }
            double t = g[col];
            g[col] = g[piv];
            g[piv] = t;
        }
        double inv = 1.0 / h[col * n + col];
        for (int r = col + 1; r < n; r++) {
            double f = h[r * n + col] * inv;
            if (f != 0.0) {
                for (int j = col + 1; j < n; j++) h[r * n + j] -= f * h[col * n + j];
                g[r] -= f * g[col];
            }
        }
    }
    for (int r = n - 1; r >= 0; r--) {
        double s = g[r];
        for (int j = r + 1; j < n; j++) s -= h[r * n + j] * x[j];
        x[r] = s / h[r * n + r];
    }
    return 1;
}

INLINE double ISA(gain)(const double *R, const double *w, const double *z_old, const double *z_new,
                   double ln_old, double ln_new, double lp_old, double lp_new, int M, int U) {
    double fit = 0.0;
    for (int m = 0; m < M; m++) {
        const double *Rm = R + (Py_ssize_t)m * U, *zo = z_old + (Py_ssize_t)m * U;
        const double *zn = z_new + (Py_ssize_t)m * U;
        SIMD_SUM(fit)
        for (int u = 0; u < U; u++) fit += w[u] * Rm[u] * (zn[u] - zo[u]);
    }
    return fit - (ln_new - ln_old) + lp_new - lp_old;
}

/* accept a trial alpha (z2, p2 computed) when it raises Q */
INLINE int ISA(try_alpha)(const Gate *G, GateWork *W, const double *R, const double *trial,
                     double *alpha, double *z, double *p, double *ln, double *lp) {
    int M = G->M, d = G->d, U = G->U;
    double lp2, ln2 = ISA(gate_at)(trial, G->XT, G->w, G->reg, W->z2, W->p2, W->tot, M, d, U,
                              G->block, &lp2);
    if (!(ISA(gain)(R, G->w, z, W->z2, *ln, ln2, *lp, lp2, M, U) > 0.0)) return 0;
    memcpy(alpha, trial, sizeof(double) * M * d);
    memcpy(z, W->z2, sizeof(double) * M * U);
    memcpy(p, W->p2, sizeof(double) * M * U);
    *ln = ln2;
    *lp = lp2;
    return 1;
}

/* the reduced Hessian (sum-to-zero coordinates, its distinct entries only) and gradient */
INLINE void ISA(gate_newton_system)(const Gate *G, GateWork *W, const double *R, const double *p,
                               const double *alpha) {
    int M = G->M, d = G->d, U = G->U, K = M - 1, D = K * d, T = G->T;
    const double *w = G->w;
    double *z2 = W->z2, *s = W->s, *h = W->h;
    for (int m = 0; m < M; m++) {
        SIMD
        for (int u = 0; u < U; u++) z2[u] = w[u] * (R[m * U + u] - p[m * U + u]);
        for (int i = 0; i < d; i++) {
            const double *xi = G->XT + (Py_ssize_t)i * U;
            double acc = 0.0;
            SIMD_SUM(acc)
            for (int u = 0; u < U; u++) acc += z2[u] * xi[u];
            W->grad[m * d + i] = acc - (i > 0 ? alpha[m * d + i] * G->reg : 0.0);
        }
    }
    if (M == 2) {
        SIMD
        for (int u = 0; u < U; u++) s[u] = 4.0 * w[u] * p[u] * p[U + u];
    } else {
        const double *pK = p + (Py_ssize_t)K * U;
        for (int k = 0; k < K; k++)
            for (int q = 0; q < K; q++) {
                double *sk = s + (Py_ssize_t)(k * K + q) * U;
                SIMD
                for (int u = 0; u < U; u++) {
                    double dk = p[k * U + u] - pK[u], dq = p[q * U + u] - pK[u];
                    double v = -w[u] * dk * dq + w[u] * pK[u];
                    if (k == q) v += w[u] * p[k * U + u];
                    sk[u] = v;
                }
            }
    }
    for (int k = 0; k < K; k++)
        for (int q = k; q < K; q++) {
            const double *sk = s + (Py_ssize_t)(k * K + q) * U;
            for (int t = 0; t < T; t++) {
                const double *xx = G->XXT + (Py_ssize_t)t * U;
                double acc = 0.0;
                SIMD_SUM(acc)
                for (int u = 0; u < U; u++) acc += sk[u] * xx[u];
                int i = (int)G->ti[t], j = (int)G->tj[t];
                h[(k * d + i) * D + q * d + j] = acc;
                h[(k * d + j) * D + q * d + i] = acc;
                h[(q * d + i) * D + k * d + j] = acc;
                h[(q * d + j) * D + k * d + i] = acc;
            }
        }
    for (int k = 0; k < K; k++)
        for (int q = 0; q < K; q++) {
            double f = G->reg * (k == q ? 2.0 : 1.0);
            for (int i = 1; i < d; i++) h[(k * d + i) * D + q * d + i] += f;
        }
    double sd = 0.0;
    for (int r = 0; r < D; r++) sd += h[r * D + r];
    double ridge = (1e-10 / D) * sd + 1e-12;
    for (int r = 0; r < D; r++) h[r * D + r] += ridge;
    for (int k = 0; k < K; k++)
        for (int i = 0; i < d; i++) W->g[k * d + i] = W->grad[k * d + i] - W->grad[K * d + i];
}

/* SoftmaxGating.m_step for one problem: one Newton step on Q from alpha, else 1/2, 1/4, 1/8
 * of it, else the Boehning bound step, else none; alpha, z, p, ln, lp updated in place. */
INLINE void ISA(gate_m_step)(const Gate *G, GateWork *W, const double *R, double *alpha, double *z,
                        double *p, double *ln, double *lp) {
    int M = G->M, d = G->d, K = M - 1;
    ISA(gate_newton_system)(G, W, R, p, alpha);
    int ok = ISA(solve)(W->h, W->g, K * d, W->delta);
    memcpy(W->anew, alpha, sizeof(double) * M * d);
    if (ok)
        for (int i = 0; i < d; i++) {
            double sdel = 0.0;
            for (int k = 0; k < K; k++) {
                W->anew[k * d + i] += W->delta[k * d + i];
                sdel += W->delta[k * d + i];
            }
            W->anew[K * d + i] -= sdel;
        }
    if (ISA(try_alpha)(G, W, R, W->anew, alpha, z, p, ln, lp)) return;
    for (int attempt = 0; attempt < 4; attempt++) {
        for (int m = 0; m < M; m++)
            for (int i = 0; i < d; i++) {
                double v;
                if (attempt < 3) {
                    double frac = 0.5 / (double)(1 << attempt);
                    v = alpha[m * d + i] + frac * (W->anew[m * d + i] - alpha[m * d + i]);
                } else {
                    double acc = 0.0;
                    for (int j = 0; j < d; j++) acc += W->grad[m * d + j] * G->step[i * d + j];
                    v = alpha[m * d + i] + acc;
                }
                W->atry[m * d + i] = v;
            }
        if (ISA(try_alpha)(G, W, R, W->atry, alpha, z, p, ln, lp)) return;
    }
}

/* components.theta for one problem: log beta, then alpha, flat */
INLINE void ISA(theta)(const double *beta, const double *alpha, double *out, int M, int NC, int d) {
    for (int j = 0; j < M * NC; j++) out[j] = log(beta[j]);
    memcpy(out + M * NC, alpha, sizeof(double) * M * d);
}

/* the SQUAREM step from th0 -> th1 -> the current parameters (th2), kept where it raises the
 * objective: returns the objective, the state updated in place where it was kept */
INLINE double ISA(squarem)(const Call *c, const Gate *G, Work *W, const double *cTt, double obj,
                      double *ln, double *lp) {
    int M = c->M, NC = c->NC, d = c->d, U = c->U, A = c->A, K = NC / A;
    int P = M * NC + M * d;
    ISA(theta)(W->beta, W->alpha, W->th2, M, NC, d);
    double sr = 0.0, sv = 0.0;
    for (int q = 0; q < P; q++) {
        double rq = W->th1[q] - W->th0[q], vq = W->th2[q] - W->th1[q] - rq;
        sr += rq * rq;
        sv += vq * vq;
    }
    double st = -sqrt(sr / sv);
    if (st != st) st = -1.0;
    st = st > -64.0 ? st : -64.0;
    st = st < -1.0 ? st : -1.0;
    int sane = 1;
    for (int q = 0; q < P; q++) {
        double rq = W->th1[q] - W->th0[q], vq = W->th2[q] - W->th1[q] - rq;
        W->flat[q] = W->th0[q] - 2.0 * st * rq + st * st * vq;
        if (!isfinite(W->flat[q])) sane = 0;
    }
    /* normalize_beta: a softmax over outcomes per (component, action) row */
    for (int m = 0; m < M; m++)
        for (int a = 0; a < A; a++) {
            int o = m * NC + a * K;
            double mx = W->flat[o];
            for (int k = 1; k < K; k++) mx = W->flat[o + k] > mx ? W->flat[o + k] : mx;
            for (int k = 0; k < K; k++) W->lb[o + k] = W->flat[o + k] - mx; /* lb: scratch */
        }
    ISA(vexp)(W->lb, W->beta2, (Py_ssize_t)M * NC);
    for (int r = 0; r < M * A; r++) {
        double t = 0.0, *b2 = W->beta2 + (Py_ssize_t)r * K;
        for (int k = 0; k < K; k++) t += b2[k];
        for (int k = 0; k < K; k++) {
            b2[k] /= t;
            if (!(b2[k] > 0.0)) sane = 0;
        }
    }
    if (!(st < -1.0 && sane)) return obj;
    memcpy(W->alpha2, W->flat + M * NC, sizeof(double) * M * d);
    double lp2, ln2 = ISA(gate_at)(W->alpha2, G->XT, G->w, G->reg, W->z_s, W->p_s, W->tot, M, d, U,
                              G->block, &lp2);
    double new = ISA(evaluate)(W->beta2, c->cells, c->C, cTt, G->w, W->z_s, ln2, lp2, c->lam, W->Rt,
                          W->jn, W->lb, W->top, W->tot, M, U, NC, G->block);
    if (!(new > obj)) return obj;
    memcpy(W->beta, W->beta2, sizeof(double) * M * NC);
    memcpy(W->alpha, W->alpha2, sizeof(double) * M * d);
    memcpy(W->z, W->z_s, sizeof(double) * M * U);
    memcpy(W->p, W->p_s, sizeof(double) * M * U);
    memcpy(W->R, W->Rt, sizeof(double) * M * U);
    *ln = ln2;
    *lp = lp2;
    return new;
}

/* EM on problem b, from R0 (cold) or beta0, alpha0 (warm), to its own convergence */
INLINE void ISA(fit_one)(const Call *c, Work *W, int b, int block) {
    int M = c->M, NC = c->NC, d = c->d, U = c->U, A = c->A, K = NC / A, max_iter = c->max_iter;
    int64_t f = c->fold[b];
    const double *cTt = c->cTt + f * (Py_ssize_t)c->C * U;
    Gate G = {c->XT, c->XXT, c->w_fold + f * (Py_ssize_t)U, c->steps + (Py_ssize_t)b * d * d,
              c->ti, c->tj, c->regs[b], M, d, U, c->T, block};
    double tol = c->tol_abs[b], ln, lp;
    if (c->warm) {
        memcpy(W->beta, c->beta0 + (Py_ssize_t)b * M * NC, sizeof(double) * M * NC);
        memcpy(W->alpha, c->alpha0 + (Py_ssize_t)b * M * d, sizeof(double) * M * d);
        ln = ISA(gate_at)(W->alpha, G.XT, G.w, G.reg, W->z, W->p, W->tot, M, d, U, block, &lp);
    } else {
        memcpy(W->R, c->R0 + (Py_ssize_t)(b % c->nR0) * M * U, sizeof(double) * M * U);
        ISA(m_step_beta)(W->R, c->cells, c->C, cTt, c->lam, W->beta, M, U, A, K);
        memset(W->alpha, 0, sizeof(double) * M * d);
        ln = ISA(gate_at)(W->alpha, G.XT, G.w, G.reg, W->z, W->p, W->tot, M, d, U, block, &lp);
        if (M > 1) ISA(gate_m_step)(&G, &W->gw, W->R, W->alpha, W->z, W->p, &ln, &lp);
    }
    double obj = -INFINITY;
    int converged = 0, it = 0;
    for (it = 1; it <= max_iter; it++) {
        double new = ISA(evaluate)(W->beta, c->cells, c->C, cTt, G.w, W->z, ln, lp, c->lam, W->R,
                              W->jn, W->lb, W->top, W->tot, M, U, NC, block);
        int done = new - obj < tol;
        obj = new;
        if (c->record) c->hist[(Py_ssize_t)(it - 1) * c->B + b] = obj;
        if (done) {
            converged = 1;
            break;
        }
        if (it == max_iter) break;
        if (it % 3 == 0)
            obj = ISA(squarem)(c, &G, W, cTt, obj, &ln, &lp);
        else
            ISA(theta)(W->beta, W->alpha, it % 3 == 1 ? W->th0 : W->th1, M, NC, d);
        ISA(m_step_beta)(W->R, c->cells, c->C, cTt, c->lam, W->beta, M, U, A, K);
        if (M > 1) ISA(gate_m_step)(&G, &W->gw, W->R, W->alpha, W->z, W->p, &ln, &lp);
    }
    if (it > max_iter) it = max_iter;
    if (c->record)
        for (int j = it; j < max_iter; j++) c->hist[(Py_ssize_t)j * c->B + b] = obj;
    memcpy(c->beta_out + (Py_ssize_t)b * M * NC, W->beta, sizeof(double) * M * NC);
    memcpy(c->alpha_out + (Py_ssize_t)b * M * d, W->alpha, sizeof(double) * M * d);
    memcpy(c->R_out + (Py_ssize_t)b * M * U, W->R, sizeof(double) * M * U);
    c->obj_out[b] = obj;
    c->conv_out[b] = (uint8_t)converged;
    c->n_iter_out[b] = it;
}

/* carve one problem's working arrays out of one allocation */
INLINE double *ISA(work_alloc)(Work *W, const Call *c) {
    int M = c->M, U = c->U > 1 ? c->U : 1, NC = c->NC, d = c->d;
    int K1 = M > 1 ? M - 1 : 1, D = K1 * d, n = M * U, P = M * NC + M * d;
    Py_ssize_t sizes[] = {n, n, n, n, n, U, U, M * NC, M * NC, M * NC, M * d, M * d, n, n, P, P,
                          P, P, M * d, M * d, M * d, (Py_ssize_t)D * D, D, D,
                          (Py_ssize_t)K1 * K1 * U, n, n, U};
    double **slots[] = {&W->z, &W->p, &W->R, &W->Rt, &W->jn, &W->top, &W->tot, &W->lb,
                        &W->beta, &W->beta2, &W->alpha, &W->alpha2, &W->z_s, &W->p_s,
                        &W->th0, &W->th1, &W->th2, &W->flat, &W->gw.grad, &W->gw.anew,
                        &W->gw.atry, &W->gw.h, &W->gw.g, &W->gw.delta, &W->gw.s, &W->gw.z2,
                        &W->gw.p2, &W->gw.tot};
    int ns = (int)(sizeof(sizes) / sizeof(sizes[0]));
    Py_ssize_t total = 0;
    for (int i = 0; i < ns; i++) total += (sizes[i] + 7) / 8 * 8 + 8; /* 64-byte aligned */
    double *mem = aligned_alloc(64, sizeof(double) * (size_t)total);
    if (mem == NULL) return NULL;
    Py_ssize_t off = 0;
    for (int i = 0; i < ns; i++) {
        *slots[i] = mem + off;
        off += (sizes[i] + 7) / 8 * 8 + 8;
    }
    return mem;
}

static int ISA(fit_problems)(const Call *c) {
    Work W;
    double *mem = ISA(work_alloc)(&W, c);
    if (mem == NULL) return -1;
    int block = (int)(1000.0 / fmax(log2((double)c->M), 1.0));
    block = block > 1 ? block : 1;
    for (int b = 0; b < c->B; b++) ISA(fit_one)(c, &W, b, block);
    free(mem);
    return 0;
}
