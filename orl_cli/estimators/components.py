"""Component-based ORL (paper section 4.2, eq. 4-10): a mixture of M transition models with
observation-based gating, fitted by (generalized) EM with random restarts.

The latent component z is per region: all transitions of a region share it. EM climbs

    sum_u w_u log sum_m P(m | phi(u)) prod_{t in D_u} beta_m[a_t, o_t]
        + log prior(alpha) + lambda sum_m,a,o log beta_m[a, o]

(the Dirichlet log-prior matches the pseudo-count lambda; see ``gating.py`` for the gating's
part). ``em_fit`` runs one EM loop over batched arrays with leading axes (F, P): F data folds
(one for a plain fit) and P = grid points x restarts, so that cross-validation costs one loop.
Every third iteration is a SQUAREM extrapolation (Varadhan and Roland 2008), kept only where
it raises the objective: about 30% fewer iterations, and the objective still never decreases.
The default ``tol`` (1e-5 per transition) is 100 times stricter than scikit-learn's mixtures'
1e-3 per sample; ``benchmarks/bench.py`` times both.
"""

from __future__ import annotations

import copy
import inspect
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orl_cli.errors import OrlError
from orl_cli.utils.threads import one_thread
from orl_cli.world.terrains import N_ACTIONS, N_OUTCOMES

from .base import (
    SMOOTHING,
    TransitionEstimator,
    check_observations,
    check_positive,
    single_task_rows,
    smooth,
    with_own_rows,
)
from .gating import (
    SoftmaxGating,
    check_gating,
    gating_class,
    log_softmax,
    mm,
    params,
    put,
    resolve_gating,
    set_params,
    sum_log,
    where_active,
)

PREDICTIVES = ("prior", "posterior")
# EM defaults shared by Comp(M), Comp(CV) and em_fit
N_INIT, TOL, MAX_ITER = 10, 1e-5, 100
COMPACT_BELOW = 0.8
SQUAREM_CYCLE = 3  # every third iteration extrapolates from the two EM steps before it
SQUAREM_MAX_STEP = 64.0


@dataclass
class EMInit:
    """A start point of EM per (fold, grid point), leading axes (F, G): component models and
    the gating's parameters (its ``theta()``). A fit from one (``em_fit(init=...)``) runs a
    single EM problem per fold and grid point instead of ``n_init`` random restarts."""

    beta: np.ndarray  # (F, G, M, 36)
    theta: list  # the gating's theta arrays, each (F, G, ...)

    def select(self, folds, grid) -> EMInit:
        """The start points of the given fold and grid indices (slices keep the axes)."""
        return EMInit(self.beta[folds, grid], [t[folds, grid] for t in self.theta])

    def fits(self, F: int, G: int, M: int, theta_shapes) -> bool:
        """Whether it can start a fit of F folds, G grid points and M components."""
        shapes = [t.shape[2:] for t in self.theta]
        return self.beta.shape[:3] == (F, G, M) and shapes == list(theta_shapes)


@dataclass
class EMResult:
    """Best restart per (fold, grid point): arrays with leading axes (F, G)."""

    beta: np.ndarray  # (F, G, M, 36) component models
    log_gate: np.ndarray  # (F, G, M, U) predictive (prior) gating log P(m | phi(u))
    posterior: np.ndarray  # (F, G, M, U) P(m | phi(u), D_u)
    lower_bound: np.ndarray  # (F, G) penalised log-likelihood
    converged: np.ndarray  # (F, G)
    n_iter: np.ndarray  # (F, G)
    history: list  # objective per iteration, (F, P) arrays (for monotonicity checks)
    theta: list  # the gating's parameters, each (F, G, ...)

    @property
    def solution(self) -> EMInit:
        """The fitted parameters as the start point of a warm-started refit."""
        return EMInit(self.beta, self.theta)

    def region_tables(self, predictive: str) -> np.ndarray:
        """(F, G, U, 36) eq. 4 mixture per observed region: sum_m beta_m P(m | .)."""
        gate = np.exp(self.log_gate) if predictive == "prior" else self.posterior
        return np.swapaxes(gate, -1, -2) @ self.beta


def initial_responsibilities(seed, n_init: int, n_regions: int, n_components: int):
    """(n_init, M, U) random responsibilities, a function of (seed, U, M) only, so that a
    batched fit and a one-by-one fit on the same data start from the same points."""
    rng = np.random.default_rng(seed)
    r = rng.dirichlet(np.ones(n_components), size=(n_init, n_regions))
    return np.swapaxes(r, -1, -2)


def em_fit(
    counts,
    obs,
    n_components,
    regs,
    *,
    gating="auto",
    lam=SMOOTHING,
    n_init=N_INIT,
    tol=TOL,
    max_iter=MAX_ITER,
    seed=None,
    record=False,
    init: EMInit | None = None,
    n_outcomes: int = N_OUTCOMES,
    engine: str | None = None,
) -> EMResult:
    """Fit Comp(M) by EM on every fold and grid point at once.

    Parameters
    ----------
    counts : (F, U, A * K) transition counts of the observed regions in each fold.
    obs : (U, K) observations phi(u).
    regs : sequence of G gating regularisation strengths.
    tol : stop a restart when its objective gains less than ``tol`` per transition.
    init : start every (fold, grid point) from these parameters (a warm start: one problem
        each, no random restarts) instead of ``n_init`` random responsibilities.
    n_outcomes : K, the outcomes of each action (a grid world's 9 displacements).
    engine : 'compiled' (the C loop of ``em_compiled.py``: softmax gating only) or 'numpy'
        (the reference loop below); by default the environment variable ``ORL_EM``, else
        'compiled' where it applies (the extension built, softmax gating, smoothing > 0).

    Every (fold, grid point, restart) is one problem on a shared leading axis; a converged
    problem is frozen, and the working arrays shrink as problems finish, so the result of
    each problem is the same as fitting it alone.
    """
    F, U, _ = counts.shape
    M, regs = int(n_components), np.asarray(regs, dtype=float)
    if M == 1 or init is not None:  # M = 1: every restart starts (and ends) at R = 1
        n_init = 1
    G, P = len(regs), len(regs) * n_init
    cls = gating_class(gating, obs)
    rows = np.ones(U, bool) if cls.uses_all_regions else counts.sum(axis=(0, 2)) > 0
    fold = np.repeat(np.arange(F), P)  # problems are fold-major: one BLAS call per fold
    cT = np.ascontiguousarray(counts[:, rows])  # (F, Uf, 36)
    gate = cls(obs[rows], np.tile(np.repeat(regs, n_init), F), cT.sum(-1) > 0, fold, M)
    if init is None:
        R0 = initial_responsibilities(seed, n_init, U, M)[..., rows]
    else:  # responsibilities come from the first E-step at the start parameters
        R0 = np.zeros((1, M, int(rows.sum())))
    tol_abs = tol * np.maximum(counts.sum(axis=(1, 2)), 1.0)[fold]
    K = int(n_outcomes)
    if use_compiled(engine, cls, lam):
        return _em_fit_compiled(cT, obs, rows, gate, fold, R0, init, tol_abs, lam, (M, K),
                                (F, G, n_init), max_iter, record)  # fmt: skip
    R0 = np.tile(R0, (F * G, 1, 1))
    st = _EMState(R=R0, fold=fold, cT=cT, tol_abs=tol_abs, lam=lam, M=M, K=K)
    if init is None:
        st.beta = st.m_step_beta()
        gate.init(st.R)
    else:
        _warm_start(st, gate, init, F * G)
    full, full_gate, ids = st, gate, np.arange(F * P)
    history, snaps = [], []
    for it in range(1, max_iter + 1):
        st.e_step(gate, it)
        if record:
            h = full.obj.copy()
            h[ids] = st.obj
            history.append(h.reshape(F, P))
        if not st.active.any() or it == max_iter:  # no M-step after the last E-step: the
            break  # returned parameters are those the objective and posterior were taken at
        if it % SQUAREM_CYCLE == 0:  # two plain EM steps since the last cycle: extrapolate
            squarem_step(st, gate, *snaps)
            snaps = []
        elif not snaps and st.active.mean() < COMPACT_BELOW:  # shrink, between cycles
            full.put(ids, st)
            put(full_gate, ids, gate)
            keep = np.flatnonzero(st.active)
            ids, st, gate = ids[keep], st.take(keep), gate.take(keep)
        if it % SQUAREM_CYCLE:
            snaps.append(theta(st, gate))
        st.beta = where_active(st.active, st.m_step_beta(), st.beta)
        gate.m_step(st.R, st.active)
    full.put(ids, st)
    put(full_gate, ids, gate)
    log_gate = full_gate.predictive_log_gate(obs)  # (B, M, U), every region
    post = np.exp(log_gate)
    post[..., rows] = full.R
    return _best_restart(full, log_gate, post, (F, G, n_init), history, full_gate.theta())


ENGINES = ("compiled", "numpy")


def use_compiled(engine, cls, lam) -> bool:
    """Whether em_fit runs the compiled loop: ``engine`` (else ``ORL_EM``, else 'compiled')
    asks for it, the gating is softmax, smoothing is positive and the extension was built."""
    engine = engine or os.environ.get("ORL_EM") or "compiled"
    if engine not in ENGINES:
        raise OrlError(f"unknown EM engine {engine!r}: use {' or '.join(ENGINES)}")
    if engine == "numpy" or cls is not SoftmaxGating or not lam > 0:
        return False
    from . import em_compiled

    return em_compiled.available()


def _em_fit_compiled(cT, obs, rows, gate, fold, R0, init, tol_abs, lam, MK, shape, max_iter,
                     record) -> EMResult:  # fmt: skip
    """em_fit's loop in ``em_compiled.fit_problems`` (every problem to its own end), then
    the same tail: the best restart per (fold, grid point) and its predictive gate."""
    from .em_compiled import run

    F, G, n_init = shape
    (M, K), B, n_cells = MK, len(fold), cT.shape[-1]
    kw = dict(record=record)
    if init is None:
        kw["R0"] = R0
    else:
        kw["beta0"] = np.asarray(init.beta, dtype=float).reshape(B, M, n_cells)
        kw["alpha0"] = np.asarray(init.theta[0], dtype=float).reshape(B, M, -1)
    w_fold = (cT.sum(-1) > 0).astype(float)
    beta, alpha, R, obj, conv, n_iter, hist = run(
        cT, w_fold, gate.X, fold, gate.reg[:, 0, 0], gate.step, tol_abs, lam, n_cells // K, M,
        n_cells, max_iter, **kw,
    )  # fmt: skip
    history = []
    if record:
        history = [h.reshape(F, G * n_init) for h in hist[: int(n_iter.max(initial=0))]]
    best = obj.reshape(F, G, n_init).argmax(axis=-1)  # first best restart on ties
    sel = np.arange(F * G) * n_init + best.ravel()
    gate.alpha = alpha[sel]
    log_gate = gate.predictive_log_gate(obs)  # (F G, M, U), every region
    post = np.exp(log_gate)
    post[..., rows] = R[sel]
    done = _Solved(beta=beta[sel], obj=obj[sel], converged=conv[sel], n_iter=n_iter[sel])
    return _best_restart(done, log_gate, post, (F, G, 1), history, [gate.alpha])


@dataclass
class _Solved:
    """The arrays of ``_best_restart``'s first argument, from the compiled loop."""

    beta: np.ndarray
    obj: np.ndarray
    converged: np.ndarray
    n_iter: np.ndarray


def _warm_start(st, gate, init: EMInit, B: int):
    """Set the EM state and the gating to the start point ``init`` (one problem per row)."""
    st.beta = np.array(init.beta, dtype=float).reshape(B, st.M, -1)
    theta = [np.asarray(t, dtype=float).reshape(B, *t.shape[2:]) for t in init.theta]
    gate.set_theta(theta, np.ones(B, dtype=bool))


class _EMState:
    """Per-problem EM arrays (leading axis B) and the E- and M-steps shared by all gatings."""

    fields = ("R", "fold", "tol_abs", "beta", "obj", "active", "converged", "n_iter")

    def __init__(self, R, fold, cT, tol_abs, lam, M, K=N_OUTCOMES):
        """cT (F, Uf, A * K) counts per fold; only the cells seen in some fold enter the
        products with R and log beta (about 2 outcomes of 9 per action in a grid world)."""
        B = len(R)
        self.R, self.fold, self.tol_abs, self.lam, self.M = R, fold, tol_abs, lam, M
        self.K, self.n_cells = K, cT.shape[-1]
        self.cells = np.flatnonzero(cT.any(axis=(0, 1)))
        self.cT = np.ascontiguousarray(cT[..., self.cells])  # (F, Uf, C)
        self.cT_t = np.ascontiguousarray(np.swapaxes(self.cT, -1, -2))
        self.beta = None
        self.obj = np.full(B, -np.inf)
        self.active = np.ones(B, dtype=bool)
        self.converged = np.zeros(B, dtype=bool)
        self.n_iter = np.zeros(B, dtype=np.int64)

    def m_step_beta(self):
        c = np.zeros((len(self.R), self.M, self.n_cells))
        c[..., self.cells] = fold_matmul(self.R, self.fold, self.cT)
        c = smooth(c.reshape(-1, self.M, self.n_cells // self.K, self.K), self.lam)
        return c.reshape(len(self.R), self.M, self.n_cells)

    def evaluate(self, gate):
        """(posterior over components, penalised objective) at the current parameters."""
        log_beta = np.log(self.beta)
        joint = fold_matmul(log_beta[..., self.cells], self.fold, self.cT_t)  # (B, M, Uf)
        joint += gate.log_gate()  # up to a constant per region, summed in log_norm
        top = joint.max(axis=-2, keepdims=True)  # logsumexp over components, by hand: hot path
        joint -= top
        e = np.exp(joint, out=joint)
        tot = e.sum(axis=-2, keepdims=True)  # in [1, M]
        w = gate.weights
        ll = (w * top).sum((-2, -1)) + sum_log(tot, w, self.M) - gate.log_norm()
        e /= tot
        return e, ll + gate.log_prior() + self.lam * log_beta.sum((-2, -1))

    def e_step(self, gate, it):
        """E-step at the current parameters; problems that gained less than tol converge."""
        R, obj = self.evaluate(gate)
        a = self.active
        if not a.all():  # between compactions: the frozen keep theirs
            obj, R = np.where(a, obj, self.obj), where_active(a, R, self.R)
        done = a & (obj - self.obj < self.tol_abs)
        self.converged |= done
        self.n_iter[a] = it
        self.active = a & ~done
        self.R, self.obj = R, obj

    def take(self, idx):
        sub = copy.copy(self)
        for f in self.fields:
            setattr(sub, f, getattr(self, f)[idx])
        return sub

    def put(self, idx, sub):
        for f in self.fields:
            getattr(self, f)[idx] = getattr(sub, f)


def theta(st, gate) -> np.ndarray:
    """(B, P) the parameters in unconstrained coordinates, one row per problem: log beta,
    then the gating's (``split_theta`` takes them apart again)."""
    parts = [np.log(st.beta), *gate.theta()]
    return np.concatenate([x.reshape(len(x), -1) for x in parts], axis=1)


def split_theta(flat: np.ndarray, st, gate) -> list:
    """The arrays of a ``theta`` row block: log beta, then the gating's, in their shapes."""
    out, lo = [], 0
    for sh in [st.beta.shape[1:], *(x.shape[1:] for x in gate.theta())]:
        hi = lo + math.prod(sh)
        out.append(flat[:, lo:hi].reshape(len(flat), *sh))
        lo = hi
    return out


def squarem_step(st, gate, theta0, theta1):
    """One SQUAREM extrapolation (Varadhan and Roland 2008, scheme S3) from the last three
    EM iterates theta0 -> theta1 -> theta2 (the current parameters), kept only where it does
    not lower the objective, so EM stays monotone; elsewhere theta2 stands."""
    r = theta1 - theta0
    v = theta(st, gate) - theta1 - r
    sr, sv = (r * r).sum(axis=1), (v * v).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.clip(-np.sqrt(sr / sv), -SQUAREM_MAX_STEP, -1.0)  # -1 gives theta2 back
    step = np.where(np.isfinite(step), step, -1.0)
    k = step[:, None]
    flat = theta0 - 2.0 * k * r + k * k * v
    new = split_theta(flat, st, gate)
    beta2, beta = st.beta, normalize_beta(new[0], st.K)
    # a far jump can underflow some beta to 0 (log -inf): such a problem keeps theta2
    sane = (beta > 0).all(axis=(-2, -1)) & np.isfinite(flat).all(axis=1)
    try_ = st.active & (step < -1.0) & sane
    if not try_.any():
        return
    st.beta = where_active(try_, beta, beta2)
    saved = params(gate)
    gate.set_theta(gate.normalize_theta(new[1:]), try_)
    R, obj = st.evaluate(gate)
    better = try_ & (obj > st.obj)
    st.beta = where_active(better, beta, beta2)
    set_params(gate, saved, try_ & ~better)
    st.R = where_active(better, R, st.R)
    st.obj = np.where(better, obj, st.obj)


def normalize_beta(log_beta: np.ndarray, K: int = N_OUTCOMES) -> np.ndarray:
    """Component models from unnormalised log beta: each (m, action) row of K sums to 1."""
    z = log_beta.reshape(*log_beta.shape[:-1], -1, K)
    return log_softmax(z, axis=-1)[1].reshape(log_beta.shape)


def fold_matmul(a: np.ndarray, fold: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """a[b] @ mats[fold[b]] for every problem b (fold sorted): one BLAS call per fold."""
    if len(mats) == 1:
        return mm(a, mats[0])
    out = np.empty((*a.shape[:-1], mats.shape[-1]))
    cuts = [0, *(np.flatnonzero(fold[1:] != fold[:-1]) + 1), len(fold)]
    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        blk = a[lo:hi]
        out[lo:hi] = mm(blk, mats[fold[lo]])
    return out


def _best_restart(st, log_gate, post, shape, history, gate_theta) -> EMResult:
    F, G, n_init = shape
    best = st.obj.reshape(F, G, n_init).argmax(axis=-1)  # first best restart on ties
    rows = (np.arange(F * G) * n_init + best.ravel()).reshape(F, G)  # problems are (F, G, n_init)
    return EMResult(
        beta=st.beta[rows],
        log_gate=log_gate[rows],
        posterior=post[rows],
        lower_bound=st.obj[rows],
        converged=st.converged[rows],
        n_iter=st.n_iter[rows],
        history=history,
        theta=[t[rows] for t in gate_theta],
    )


def usable_init(init: EMInit | None, F: int, G: int, est, obs, M=None) -> EMInit | None:
    """``init`` if it can start a fit of F folds x G grid points of ``est`` (M components,
    by default ``est.n_components``) on observations ``obs``, else None (a cold start)."""
    if init is None:
        return None
    M = est.n_components if M is None else M
    cls = gating_class(est.gating, obs)
    probe = cls(obs, [1.0], np.ones((1, len(obs)), bool), np.zeros(1, int), M)  # its shapes
    return init if init.fits(F, G, M, [t.shape[1:] for t in probe.theta()]) else None


def mixture_counts(counts, gate, posterior, predictive: str) -> np.ndarray:
    """(n_tasks, 4, 9) shared counts of Comp(M): region u gets sum_m g_um N_m, where N_m =
    sum_v P(m | phi(v), D_v) n_v are the counts component m was fitted on (its M-step) and
    g_u is the gating of the predictive (prior: eq. 4; posterior: Comp-post)."""
    U = len(gate)
    g = gate if predictive == "prior" else posterior
    comp = np.tensordot(posterior.T, counts[:U], axes=1)  # (M, 4, 9)
    return with_own_rows(np.tensordot(g, comp, axes=1), counts)


def em_options(est) -> dict:
    """em_fit's settings from an estimator's parameters (Comp(M) and Comp(CV) share them)."""
    return dict(
        gating=est.gating,
        lam=est.smoothing,
        n_init=est.n_init,
        tol=est.tol,
        max_iter=est.max_iter,
        seed=est.random_state,
    )


def check_em_params(est):
    check_positive(est.n_init, "n_init", integer=True)
    check_positive(est.max_iter, "max_iter", integer=True)
    check_positive(est.tol, "tol", strict=False)
    check_gating(est.gating)
    if est.predictive not in PREDICTIVES:
        raise OrlError(f"unknown predictive {est.predictive!r}: use prior or posterior")


def warn_unconverged(converged: bool, max_iter: int):
    if not converged:
        # imported here: scikit-learn costs ~1.4 s at start-up, a converged fit never needs it
        from sklearn.exceptions import ConvergenceWarning

        warnings.warn(
            f"EM did not converge in max_iter={max_iter} iterations for the best restart; "
            "raise max_iter or tol",
            ConvergenceWarning,
            stacklevel=_caller_stacklevel(),
        )


def _caller_stacklevel() -> int:
    """warnings.warn's stacklevel (called from our caller) of the first frame outside
    orl_cli, so a warning points at the user's call however deep in orl_cli it was raised."""
    package = str(Path(__file__).resolve().parent.parent)
    frame, level = inspect.currentframe().f_back, 1  # the function that calls warnings.warn
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(package):
        frame, level = frame.f_back, level + 1
    return level


class ComponentModel(TransitionEstimator):
    """Comp(M): mixture of M component transition models with observation gating (eq. 4-10).

    Parameters
    ----------
    observations : (n_regions, dim) array
        phi(u) of every observed region.
    n_components : int, default 2
        M, the number of components.
    reg : float, default 1e-3
        L2 penalty of the softmax gating (intercepts unpenalised), or the pseudo-count of the
        Naive Bayes tables.
    gating : {'auto', 'softmax', 'naive-bayes'}, default 'auto'
        P(m | phi(u)): softmax (multinomial logistic regression, eq. 7) or Naive Bayes over
        integer-coded observations (eq. 6); 'auto' picks Naive Bayes when the observations
        array has an integer dtype and softmax otherwise, so one float column among integer
        features means softmax: set it explicitly when that matters.
    predictive : {'prior', 'posterior'}
        'prior' is eq. 4, sum_m beta_m P(m | phi(u)); 'posterior' also conditions on the
        region's own data, P(m | phi(u), D_u) (an extension, reported as its own method).
    n_init, tol, max_iter, random_state : EM restarts and stopping (tol per transition).
    smoothing : float, default 0.25
        Dirichlet pseudo-count lambda of every multinomial.
    n_tasks : int, optional
        Total number of tasks (regions plus pairs in no region), if more than X shows.
    warm_start : bool, default False
        Refits start from the previous fit's parameters (one EM run, no random restarts), as
        scikit-learn's ``GaussianMixture(warm_start=True)``: for data that grows a little
        between fits (an agent learning online). The first fit, or one after M or the
        observations changed, is cold.

    Attributes
    ----------
    beta_ : (M, 4, 9) component models.  gate_ : (n_regions, M) prior gating.
    posterior_ : (n_regions, M) P(m | phi(u), D_u).
    gating_ : 'softmax' or 'naive-bayes', the gating used.
    converged_, n_iter_, lower_bound_ : of the best restart.
    em_solution_ : EMInit, the best restart's parameters (the start of a warm refit).
    """

    def __init__(
        self,
        observations=None,
        n_components=2,
        reg=1e-3,
        gating="auto",
        predictive="prior",
        n_init=N_INIT,
        tol=TOL,
        max_iter=MAX_ITER,
        smoothing=SMOOTHING,
        random_state=None,
        n_tasks=None,
        warm_start=False,
        n_actions=N_ACTIONS,
        n_outcomes=N_OUTCOMES,
    ):
        self.observations = observations
        self.n_actions = n_actions
        self.n_outcomes = n_outcomes
        self.n_components = n_components
        self.reg = reg
        self.gating = gating
        self.predictive = predictive
        self.n_init = n_init
        self.tol = tol
        self.max_iter = max_iter
        self.smoothing = smoothing
        self.random_state = random_state
        self.n_tasks = n_tasks
        self.warm_start = warm_start

    def _check_params(self):
        super()._check_params()
        check_positive(self.n_components, "n_components (M)", integer=True)
        check_positive(self.reg, "reg", strict=False)
        check_em_params(self)

    def _estimate(self, counts, obs, init: EMInit | None = None):
        """``init``: a start point for EM (a warm start); by default the previous fit's if
        ``warm_start`` is set and it fits this problem, else random restarts."""
        U = len(obs)
        if U == 0:
            raise OrlError("Comp(M) needs observations of at least one region")
        self.gating_ = resolve_gating(self.gating, obs)
        if init is None and self.warm_start:
            init = usable_init(getattr(self, "em_solution_", None), 1, 1, self, obs)
        res = em_fit(
            counts[None, :U].reshape(1, U, -1),
            obs,
            self.n_components,
            [self.reg],
            init=init,
            n_outcomes=counts.shape[-1],
            **em_options(self),
        )
        return self._adopt(res, counts, U)

    def _adopt(self, res: EMResult, counts, U: int, grid: int = 0):
        """Take grid point ``grid`` of a one-fold EM result as this fit: the fitted
        attributes and the (n_tasks, 4, 9) table; warns if it did not converge."""
        self.em_solution_ = res.solution.select(slice(0, 1), slice(grid, grid + 1))
        M = res.beta.shape[2]
        self.beta_ = res.beta[0, grid].reshape(M, *counts.shape[1:])
        self.gate_ = np.exp(res.log_gate[0, grid]).T
        self.posterior_ = res.posterior[0, grid].T
        self.converged_ = bool(res.converged[0, grid])
        self.n_iter_ = int(res.n_iter[0, grid])
        self.lower_bound_ = float(res.lower_bound[0, grid])
        warn_unconverged(self.converged_, self.max_iter)
        table = np.empty_like(counts)
        table[:U] = res.region_tables(self.predictive)[0, grid].reshape(U, *counts.shape[1:])
        return single_task_rows(table, counts, U, self.smoothing)

    def fit_path(self, X, y, regs):
        """Fit this model for every reg in ``regs`` in one EM loop (one problem per reg and
        restart on a shared axis, as Comp(CV) fits its grid), yielding one fitted copy per
        reg, in order; each is the fit ``set_params(reg=r).fit(X, y)`` makes alone from random
        restarts (the same restarts and stopping, equal to rounding): a path always starts
        cold, ``warm_start`` does not apply to it. The loop runs at the first ``next``; each
        copy's ConvergenceWarning, if any, comes as it is yielded."""
        obs, X, y = self._prepare(X, y)
        for r in regs:
            check_positive(r, "reg", strict=False)
        counts = self._counts(X, y)
        U = len(obs)
        if U == 0:
            raise OrlError("Comp(M) needs observations of at least one region")
        with one_thread():
            res = em_fit(
                counts[None, :U].reshape(1, U, -1),
                obs,
                self.n_components,
                list(regs),
                n_outcomes=counts.shape[-1],
                **em_options(self),
            )
        for g, r in enumerate(regs):
            est = copy.deepcopy(self).set_params(reg=r)
            est._prepare(X, y)
            est.counts_, est.gating_ = counts, resolve_gating(self.gating, obs)
            est.table_ = est._adopt(res, counts, U, grid=g)
            yield est

    def chosen_params(self):
        return {"M": int(self.n_components), "reg": float(self.reg), "gating": self.gating_}

    def shared_counts(self):
        self._check_fitted()
        return mixture_counts(self.counts_, self.gate_, self.posterior_, self.predictive)


__all__ = ["ComponentModel", "EMInit", "em_fit", "check_observations"]
