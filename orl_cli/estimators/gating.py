"""Gating models P(m | phi(u), alpha) of component-based ORL (paper eq. 6 and 7).

Both are batched: every array has a leading problem axis B (one problem = one fold, grid point
and restart), so that a whole cross-validation runs in the same arrays; the component axis
comes before the region axis, (B, M, U), so sums over components are fast. Each offers the
hooks the EM loop in ``components.py`` calls: ``init``, ``log_gate`` with ``log_norm``,
``m_step``, ``log_prior``, ``predictive_log_gate``, ``weights``, ``take`` (a subset of
problems), ``param_fields`` (what ``params`` saves and ``set_params`` restores) and, for
SQUAREM, ``theta``, ``normalize_theta`` and ``set_theta``.
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np

from orl_cli.errors import OrlError


def mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for a stack a (..., k) and one matrix b (k, n), as a single BLAS call."""
    s = a.shape  # an empty a (no region has data) cannot reshape to (-1, 0)
    flat = a.reshape(-1, s[-1]) if a.size else a.reshape(math.prod(s[:-1]), s[-1])
    return np.dot(flat, b).reshape(s[:-1] + (b.shape[-1],))


def where_active(active: np.ndarray, new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """new for the active problems (leading axis), old for the frozen ones."""
    if active.all():  # the usual case between compactions: no copy
        return new
    return np.where(active.reshape(-1, *([1] * (new.ndim - 1))), new, old)


def log_softmax(z: np.ndarray, axis: int = -2) -> tuple[np.ndarray, np.ndarray]:
    """(log p, p) of the softmax of z along ``axis``, sharing one exp."""
    z = z - z.max(axis=axis, keepdims=True)
    e = np.exp(z)
    tot = e.sum(axis=axis, keepdims=True)
    z -= np.log(tot)
    e /= tot
    return z, e


def sum_log(x: np.ndarray, w: np.ndarray, cap: float) -> np.ndarray:
    """sum_u w_u log x_u per problem, (B, 1, U) -> (B,), for x in [1, cap] and 0/1 weights w.

    Computed as the logs of products of blocks of x, each short enough that its product
    stays below 2**1000, so U / block logs are taken instead of U: without AVX-512, NumPy's
    float64 log is scalar libm (about 6 ns per element here, a product about 1.5 ns).
    The relative rounding error grows to about block x 1e-16.
    """
    x = np.maximum(x * w, 1.0).reshape(len(x), -1)  # log 1 = 0 where w = 0
    block = max(1, int(1000 // max(math.log2(cap), 1.0)))
    B, U = x.shape
    if U <= block:  # the usual case: one product per problem
        return np.log(x.prod(axis=-1))
    n = U // block
    out = np.log(x[:, : n * block].reshape(B, n, block).prod(axis=-1)).sum(axis=-1)
    return out + np.log(x[:, n * block :].prod(axis=-1))


NEWTON_FRACTIONS = (0.5, 0.25, 0.125)  # of a Newton step that would lower Q, tried in turn


class SoftmaxGating:
    """Multinomial logistic regression with intercept and L2 penalty (eq. 7), continuous obs.

    The M-step raises ``Q(alpha) = sum_u w_u sum_m R_mu log P(m | phi(u)) - reg/2 |W|^2`` by
    one Newton step; where that would not raise Q, by a half, quarter or eighth of it, and
    failing those by a minorise-maximise step with Boehning's curvature bound
    ``1/2 X'WX + reg D`` (a fixed matrix per fold and reg, inverted once, whose step can
    never lower Q); only a step that raises Q is taken, so EM stays monotone (a generalized EM).
    Only regions with data in some fold are fitted (weight 0 where a fold has none).
    """

    uses_all_regions = False
    param_fields = ("alpha", "_z", "_p", "_ln", "_lp")  # alpha and what follows from it
    batch_fields = ("w", "reg", "step", "h_pen", "g_pen", "lp_pen", *param_fields)

    def __init__(self, obs, regs, has_data, fold, n_components):
        """obs (U, K); regs (B,); has_data (F, U) each fold's data mask; fold (B,) each
        problem's fold."""
        self.X = self._design(obs)
        self.M = n_components
        self.reg = np.asarray(regs, dtype=float)[:, None, None]  # (B, 1, 1)
        self.w = has_data.astype(float)[fold, None, :]  # (B, 1, U)
        d = self.X.shape[1]
        self._hessian_layout(d)  # also self.pen, the (d, d) penalty: intercepts free
        self.g_pen = self.reg * np.diag(self.pen)  # (B, 1, d) the penalty's gradient factor
        self.lp_pen = -0.5 * self.reg[:, 0, 0]  # (B,) and its log-prior factor
        xx = (self.X[:, :, None] * self.X[:, None, :]).reshape(len(obs), d * d)
        xtwx = (has_data.astype(float) @ xx).reshape(-1, d, d)[fold]  # one X'WX per fold
        self.step = np.linalg.inv(0.5 * xtwx + self.reg * self.pen + 1e-10 * np.eye(d))
        self.alpha = np.zeros((len(self.reg), n_components, d))
        self._z = self._p = self._ln = self._lp = None

    def _hessian_layout(self, d):
        """Index maps for Newton steps in the coordinates of the first M-1 classes.

        The likelihood is unchanged by adding one vector to every alpha_m, and every step
        (Newton or bound) keeps sum_m alpha_m = 0 from the start alpha = 0; so the steps live
        in that subspace, alpha_M = -sum_{m<M} alpha_m, where the Hessian is (M-1) d square
        (nonsingular when reg > 0 and X'WX has full rank; a small ridge covers the rest). Its
        blocks H'_{mn} = H_mn - H_mM - H_Mn + H_MM are each X' diag(s) X with x x'
        symmetric: only the distinct entries of x x' are built (``xx_tri``), and ``h_src``
        maps (block m n, entry) to the (m d + i, n d + j) place of the (M-1) d matrix.
        """
        xi, xj, self.h_src, self.pen, penalty, self.to_full = _reduced_layout(d, self.M - 1)
        self.xx_tri = self.X[:, xi] * self.X[:, xj]  # (U, d(d+1)/2)
        self.h_pen = penalty * self.reg  # per problem

    def take(self, idx):
        return take(self, idx)

    @staticmethod
    def _design(obs):
        return np.hstack([np.ones((len(obs), 1)), np.asarray(obs, dtype=float)])

    @property
    def weights(self):
        return self.w  # (B, 1, U)

    def _at(self, alpha):
        """(alpha, z, p, ln, lp), the ``param_fields`` at alpha: log P(m | phi(u)) = z - log Z_u
        with max_m z = 0, P itself, ln = sum_u w_u log Z_u (the E-step and Q need log Z only
        in that sum, so it is never formed per region: ``sum_log``) and the log-prior."""
        z = mm(alpha, self.X.T)  # (B, M, U)
        z -= z.max(axis=-2, keepdims=True)
        p = np.exp(z)
        tot = p.sum(axis=-2, keepdims=True)
        p /= tot
        w = alpha[..., 1:]
        lp = self.lp_pen * (w * w).sum((-2, -1))
        return alpha, z, p, sum_log(tot, self.w, self.M), lp

    def log_gate(self):
        """log P(m | phi(u)) up to a constant per region; ``log_norm`` sums the constants."""
        return self._z

    def log_norm(self):
        return self._ln

    def predictive_log_gate(self, obs):
        return log_softmax(mm(self.alpha, self._design(obs).T))[0]

    def init(self, R):
        set_params(self, self._at(self.alpha))
        self.m_step(R, np.ones(len(R), dtype=bool))

    def _gain(self, R, old, new):
        """Q(new) - Q(old) for two ``_at`` tuples; sum_m R_mu = 1 turns the per-region
        log Z_u into ``ln``."""
        fit = (self.w * R * (new[1] - old[1])).sum((-2, -1)) - (new[3] - old[3])
        return fit + new[4] - old[4]

    def _grad(self, alpha, R, p):
        return mm(self.w * (R - p), self.X) - alpha * self.g_pen

    def _hessian_weights(self, p):
        """(B, K K, U) weights s of the reduced Hessian's blocks, H'_mn = X' diag(s_mn) X.

        s_mn = w p_m (delta_mn - p_n) reduced, s_mn - s_mM - s_Mn + s_MM, is
        w p_m delta_mn + w p_M - w d_m d_n with d_m = p_m - p_M; for M = 2, 4 w p_1 p_2.
        """
        B, M, U = p.shape
        if M == 2:  # the common case, in a third of the operations
            return 4.0 * self.w * p[:, :1] * p[:, 1:]
        K = M - 1
        dev = p[:, :K] - p[:, -1:]
        s = (-self.w * dev)[:, :, None] * dev[:, None]  # (B, K, K, U)
        s += (self.w * p[:, -1:])[:, None]
        s = s.reshape(B, K * K, U)
        s[:, :: K + 1] += self.w * p[:, :K]  # the diagonal blocks m = n
        return s

    def _newton(self, alpha, grad, p):
        """alpha + H^{-1} grad with the exact Hessian of Q, in the sum-to-zero coordinates."""
        B, M, _ = p.shape
        K, d = M - 1, self.X.shape[1]
        h = mm(self._hessian_weights(p), self.xx_tri)  # (B, K K, d(d+1)/2)
        h = h.reshape(B, -1)[:, self.h_src].reshape(B, K * d, K * d)
        h += self.h_pen
        # a ridge relative to the Hessian's scale (reg = 0 with separable or collinear data
        # leaves the likelihood Hessian singular; badly scaled observations make it huge)
        diag = h.reshape(B, -1)[:, :: K * d + 1]  # a view of each diagonal
        diag += (1e-10 / (K * d)) * diag.sum(axis=1, keepdims=True) + 1e-12
        g = (self.to_full.T @ grad).reshape(B, K * d, 1)  # the gradient in reduced coordinates
        try:
            delta = np.linalg.solve(h, g).reshape(B, K, d)
        except np.linalg.LinAlgError:  # still singular somewhere: no Newton step, the bound
            return alpha.copy()  # step of m_step takes over for every problem
        return alpha + self.to_full @ delta

    def m_step(self, R, active):
        """One Newton step on Q; where it would lower Q, a shorter one (``_shorter_step``)."""
        if self.M == 1:  # the gate is the constant 1
            return
        now = params(self)
        grad = self._grad(self.alpha, R, self._p)
        new = self._at(self._newton(self.alpha, grad, self._p))
        up = self._gain(R, now, new) > 0
        if not up.all():  # rare: a shorter step where it lowers Q (frozen ones: discarded)
            self._replace_by_shorter_steps(R, now, new, grad, active & ~up)
        set_params(self, new, active)

    def _replace_by_shorter_steps(self, R, now, new, grad, bad):
        """Write ``_shorter_step`` into the ``new`` tuple for the problems in ``bad``."""
        if not bad.any():
            return
        old = tuple(x[bad] for x in now)
        fallback = take(self, bad)._shorter_step(R[bad], old, new[0][bad], grad[bad])
        for x, b in zip(new, fallback, strict=True):
            x[bad] = b

    def _shorter_step(self, R, old, newton, grad):
        """Where the full Newton step would lower Q: the first of 1/2, 1/4, 1/8 of it that
        raises Q (Q is concave, so a short enough step along it does), else the bound step,
        which cannot lower Q, else no step. Returns the ``_at`` tuple per problem."""
        tries = [old[0] + t * (newton - old[0]) for t in NEWTON_FRACTIONS]
        tries.append(old[0] + grad @ np.swapaxes(self.step, -1, -2))
        best, todo = old, np.ones(len(R), dtype=bool)
        for alpha in tries:
            cand = self._at(alpha)
            ok = todo & (self._gain(R, old, cand) > 0)
            best = tuple(where_active(ok, c, b) for c, b in zip(cand, best, strict=True))
            todo &= ~ok
            if not todo.any():
                break
        return best

    def log_prior(self):
        return self._lp

    def theta(self):
        return [self.alpha]

    @staticmethod
    def normalize_theta(theta):
        return theta

    def set_theta(self, theta, mask):
        """Set alpha where ``mask`` (problems), with the gate that goes with it; the arrays
        are replaced, not written into, so ``params`` taken before stay valid."""
        if not mask.any():
            return
        if mask.all():
            set_params(self, self._at(theta[0]))
            return
        new = tuple(x.copy() for x in params(self))
        for x, sub in zip(new, take(self, mask)._at(theta[0][mask]), strict=True):
            x[mask] = sub
        set_params(self, new)


@functools.cache
def _reduced_layout(d: int, K: int):
    """(xi, xj, h_src, pen, penalty, to_full) of ``SoftmaxGating._hessian_layout`` for d
    design columns and K = M - 1 reduced classes; the same for every fit of that shape."""
    xi, xj = np.triu_indices(d)
    entry_id = np.zeros((d, d), dtype=np.intp)
    entry_id[xi, xj] = entry_id[xj, xi] = np.arange(len(xi))
    m, i = np.divmod(np.arange(K * d), d)
    src = (m[:, None] * K + m[None, :]) * len(xi) + entry_id[i[:, None], i[None, :]]
    pen = np.eye(d)
    pen[0, 0] = 0.0  # intercepts are not penalised
    # penalty reg/2 (sum_{m<M} |w_m|^2 + |sum_{m<M} w_m|^2)
    penalty = np.kron(np.eye(K) + 1.0, pen)
    to_full = np.vstack([np.eye(K), -np.ones((1, K))])  # alpha = to_full @ reduced
    for a in (xi, xj, src, pen, penalty, to_full):
        a.flags.writeable = False  # shared between fits
    return xi, xj, src.ravel(), pen, penalty, to_full


class NaiveBayesGating:
    """Naive Bayes gating for integer-coded observations (eq. 6).

    ``P(m, o) = alpha_m0 prod_k alpha_{m,k,o_k}``; EM climbs the joint likelihood of every
    region's observation and data, so regions without transitions inform the alpha tables too.
    ``reg`` is the Dirichlet pseudo-count added to every alpha table entry (closed-form M-step,
    and ``log_prior`` is the matching Dirichlet log-density up to a constant).
    """

    uses_all_regions = True
    param_fields = ("log_pi", "log_alpha")
    batch_fields = ("w", "reg", *param_fields)

    def __init__(self, obs, regs, has_data, fold, n_components):
        obs = integer_levels(obs)
        self.reg = np.asarray(regs, dtype=float)
        if (self.reg <= 0).any():
            raise OrlError("Naive Bayes gating needs reg > 0 (its pseudo-count)")
        self.M, self.K = n_components, obs.shape[1]
        self.levels = obs.max(axis=0) + 1 if obs.size else np.ones(self.K, int)
        self.V = int(self.levels.max()) if self.K else 1
        self.mask = (np.arange(self.V)[None, :] < self.levels[:, None]).astype(float)  # (K, V)
        self.onehot = self._onehot(obs)
        B = len(self.reg)
        self.w = np.ones((B, 1, len(obs)))
        self.log_pi = np.full((B, n_components, 1), -np.log(n_components))
        self.log_alpha = np.zeros((B, n_components, self.K * self.V))

    def take(self, idx):
        return take(self, idx)

    def _onehot(self, obs):
        obs = integer_levels(obs)
        if (obs >= self.levels).any():
            raise OrlError("observations hold a level the Naive Bayes gating never saw")
        out = np.zeros((len(obs), self.K * self.V))
        for k in range(self.K):
            out[np.arange(len(obs)), k * self.V + obs[:, k]] = 1.0
        return out

    @property
    def weights(self):
        return self.w

    def log_gate(self, onehot=None):
        onehot = self.onehot if onehot is None else onehot
        return self.log_pi + mm(self.log_alpha, onehot.T)  # (B, M, U)

    def log_norm(self):
        return 0.0  # log_gate is the joint log P(m, phi(u)) itself

    def predictive_log_gate(self, obs):
        return log_softmax(self.log_gate(self._onehot(obs)))[0]

    def init(self, R):
        self.m_step(R, np.ones(len(R), dtype=bool))

    def m_step(self, R, active):
        reg = self.reg[:, None, None]
        nm = R.sum(axis=-1, keepdims=True)  # (B, M, 1)
        log_pi = np.log(nm + reg) - np.log(nm.sum(-2, keepdims=True) + self.M * reg)
        nkv = mm(R, self.onehot).reshape(*R.shape[:2], self.K, self.V)
        nkv = nkv + self.reg[:, None, None, None] * self.mask
        log_a = np.log(np.maximum(nkv, 1e-300) / nkv.sum(axis=-1, keepdims=True))
        log_a = np.where(self.mask > 0, log_a, 0.0).reshape(*R.shape[:2], self.K * self.V)
        self.log_pi = where_active(active, log_pi, self.log_pi)
        self.log_alpha = where_active(active, log_a, self.log_alpha)

    def log_prior(self):
        masked = self.log_alpha * self.mask.reshape(1, -1)
        return self.reg * (self.log_pi.sum((-2, -1)) + masked.sum(axis=(-2, -1)))

    def theta(self):
        return [self.log_pi, self.log_alpha]

    def normalize_theta(self, theta):
        """Log tables that are distributions again: pi over components, alpha over levels."""
        log_pi, log_a = theta
        log_pi = log_softmax(log_pi, axis=-2)[0]
        B, M, _ = log_a.shape
        z = np.where(self.mask > 0, log_a.reshape(B, M, self.K, self.V), -np.inf)
        z = log_softmax(z, axis=-1)[0]  # masked levels stay -inf, then 0 as stored
        return [log_pi, np.where(self.mask > 0, z, 0.0).reshape(B, M, -1)]

    def set_theta(self, theta, mask):
        m = mask[:, None, None]
        self.log_pi = np.where(m, theta[0], self.log_pi)
        self.log_alpha = np.where(m, theta[1], self.log_alpha)


def integer_levels(obs) -> np.ndarray:
    """Observations as integer levels for Naive Bayes: integer arrays, or float arrays of
    whole numbers (a float column among integer ones in a hand-made file)."""
    obs = np.asarray(obs)
    if obs.dtype.kind == "f" and np.array_equal(obs, np.round(obs)):
        obs = obs.astype(np.int64)
    if obs.dtype.kind not in "iub" or (obs.size and obs.min() < 0):
        raise OrlError(
            "Naive Bayes gating needs non-negative integer-coded observations (whole numbers "
            "0, 1, 2, ...): code them as integers, or use gating='softmax'"
        )
    return obs


def take(gate, idx):
    """A shallow copy of a batched gating holding only problems ``idx``."""
    sub = copy.copy(gate)
    for name in gate.batch_fields:
        value = getattr(gate, name)
        if value is not None:
            setattr(sub, name, value[idx])
    return sub


def params(gate) -> tuple:
    """The gating's current parameters (``param_fields``), to restore with ``set_params``."""
    return tuple(getattr(gate, name) for name in gate.param_fields)


def set_params(gate, values, mask=None):
    """Set the ``param_fields`` to ``values``, only for the problems in ``mask`` if given."""
    every = mask is None or mask.all()
    for name, new in zip(gate.param_fields, values, strict=True):
        setattr(gate, name, new if every else where_active(mask, new, getattr(gate, name)))


def put(gate, idx, sub):
    """Write the parameters of ``sub`` (from ``take(gate, idx)``) back into ``gate``."""
    for name in gate.batch_fields:
        value = getattr(sub, name)
        if value is not None and getattr(gate, name) is not None:
            getattr(gate, name)[idx] = value


GATINGS = ("auto", "softmax", "naive-bayes")
_ALIASES = {"naive_bayes": "naive-bayes"}  # the name used before the parameter was public


def check_gating(kind) -> str:
    """The canonical name of a gating parameter value, or an OrlError listing them."""
    name = _ALIASES.get(kind, kind) if isinstance(kind, str) else kind
    if name not in GATINGS:
        raise OrlError(f"unknown gating {kind!r}: use {', '.join(GATINGS)}")
    return name


def resolve_gating(kind: str, obs: np.ndarray) -> str:
    """'softmax' or 'naive-bayes': 'auto' is Naive Bayes for integer-typed observations
    (eq. 6) and softmax otherwise (eq. 7), decided by the array's dtype alone."""
    name = check_gating(kind)
    if name == "auto":
        return "naive-bayes" if np.asarray(obs).dtype.kind in "iub" else "softmax"
    return name


def gating_class(kind: str, obs: np.ndarray):
    """The gating class of a parameter value ('auto' resolved for ``obs``)."""
    name = resolve_gating(kind, obs)
    return SoftmaxGating if name == "softmax" else NaiveBayesGating
