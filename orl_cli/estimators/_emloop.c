/* The compiled EM loop of Comp(M) with softmax gating (issue 21), ahead of time: one C
 * function runs every problem of an ``em_fit`` (folds x grid points x restarts), each to its
 * own convergence, over small per-problem arrays that stay in cache.
 *
 * It is the procedure of components.py and gating.py problem by problem, step for step (the
 * docstring of em_compiled.py, its Python face, says which); the NumPy loop stays the
 * reference and tests/estimators/test_em_compiled.py holds the two to the same choices and
 * iteration counts and to 1e-10 on tables. Built by pip (setuptools, pyproject.toml) in about
 * two seconds, where numba's JIT took 30 s of CPU on a cold cache.
 *
 * The sums over regions are `omp simd` reductions (compiled with -fopenmp-simd: no OpenMP
 * runtime), so their order of summation is fixed by the compiled code, as BLAS's is by its own.
 * On x86-64 the entry point is cloned for AVX-512, AVX2 and the baseline (target_clones: the
 * loader picks one per machine), so one wheel is fast everywhere.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define INLINE static inline

#if defined(_OPENMP) || defined(__GNUC__)
#define PRAGMA(x) _Pragma(#x)
#define SIMD PRAGMA(omp simd)
#define SIMD_SUM(v) PRAGMA(omp simd reduction(+ : v))
#define SIMD_PROD(v) PRAGMA(omp simd reduction(* : v))
#else
#define SIMD
#define SIMD_SUM(v)
#define SIMD_PROD(v)
#endif

#define LOG2E 1.4426950408889634
#define LN2_HI 6.93147180369123816490e-01 /* ln 2 in two parts (fdlibm): k * LN2_HI is exact */
#define LN2_LO 1.90821492927058770002e-10
#define SHIFTER 6755399441055744.0 /* 1.5 * 2^52: x + SHIFTER rounds x to an integer */
#define SHIFTER_BITS 0x4338000000000000LL
#define EXP_UNDERFLOW -745.1332191019412 /* below: libm's exp is 0 */

typedef struct { /* the gating M-step's scratch */
    double *grad, *anew, *atry, *h, *g, *delta, *s, *z2, *p2, *tot;
} GateWork;

typedef struct { /* what a problem's gating M-step reads */
    const double *XT, *XXT, *w, *step;
    const int64_t *ti, *tj;
    double reg;
    int M, d, U, T, block;
} Gate;

typedef struct { /* the arrays of a call, shapes in the ints */
    const double *cTt, *w_fold, *XT, *XXT, *regs, *steps, *tol_abs, *R0, *beta0, *alpha0;
    const int64_t *cells, *ti, *tj, *fold;
    double *beta_out, *alpha_out, *R_out, *obj_out, *hist;
    uint8_t *conv_out;
    int64_t *n_iter_out;
    int B, F, U, C, M, NC, d, T, nR0, A, max_iter, warm, record;
    double lam;
} Call;

typedef struct { /* one problem's working arrays */
    double *z, *p, *R, *Rt, *jn, *top, *tot, *lb, *beta, *beta2, *alpha, *alpha2, *z_s, *p_s;
    double *th0, *th1, *th2, *flat;
    GateWork gw;
} Work;

/* The loop compiled three times: for AVX-512, for AVX2 with FMA and for the baseline; the
 * module picks the widest the CPU has when it loads (isa() says which), so one build is fast on
 * every x86-64 machine and runs on all. Elsewhere (or with another compiler) only the baseline. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define MULTI_ISA 1
#define ISA(name) name##_avx512
#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx512bw,avx2,fma,bmi,bmi2")
#include "_emloop_core.h"
#pragma GCC pop_options
#undef ISA
#define ISA(name) name##_avx2
#pragma GCC push_options
#pragma GCC target("avx2,fma,bmi,bmi2")
#include "_emloop_core.h"
#pragma GCC pop_options
#undef ISA
#endif
#define ISA(name) name##_base
#include "_emloop_core.h"
#undef ISA

typedef int (*fit_fn)(const Call *);
typedef void (*vexp_fn)(const double *restrict, double *restrict, Py_ssize_t);
static fit_fn fit_problems = fit_problems_base;
static vexp_fn vexp = vexp_base;
static const char *isa_name = "baseline";

/* the widest copy the CPU runs; ORL_EM_ISA=avx2 or baseline asks for a narrower one (the
 * tests run every copy on this machine's CPU, the benchmarks compare them) */
static void pick_isa(void) {
#ifdef MULTI_ISA
    __builtin_cpu_init();
    int avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
               __builtin_cpu_supports("bmi2");
    int avx512 = avx2 && __builtin_cpu_supports("avx512f") &&
                 __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
                 __builtin_cpu_supports("avx512bw");
    const char *ask = getenv("ORL_EM_ISA");
    if (ask != NULL && strcmp(ask, "baseline") == 0) avx2 = avx512 = 0;
    if (ask != NULL && strcmp(ask, "avx2") == 0) avx512 = 0;
    if (avx512) {
        fit_problems = fit_problems_avx512, vexp = vexp_avx512, isa_name = "avx512";
    } else if (avx2) {
        fit_problems = fit_problems_avx2, vexp = vexp_avx2, isa_name = "avx2";
    }
#endif
}

/* ---- the Python face: buffers checked against the shapes they must have ---- */

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static int get_buf(PyObject *obj, Buf *b, Py_ssize_t count, Py_ssize_t itemsize,
                   const char *name, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    if (b->view.itemsize != itemsize || b->view.len != count * itemsize) {
        PyErr_Format(PyExc_ValueError,
                     "_emloop.fit_problems: %s holds %zd bytes of %zd-byte items, expected %zd "
                     "items of %zd bytes",
                     name, b->view.len, b->view.itemsize, count, itemsize);
        return -1;
    }
    return 0;
}

#define N_BUFS 21

static PyObject *py_fit_problems(PyObject *self, PyObject *args) {
    (void)self;
    Call c;
    PyObject *o[N_BUFS];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOOOOiiiiiiiiiiiiid", &o[0], &o[1], &o[2],
                          &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11],
                          &o[12], &o[13], &o[14], &o[15], &o[16], &o[17], &o[18], &o[19],
                          &o[20], &c.B, &c.F, &c.U, &c.C, &c.M, &c.NC, &c.d, &c.T,
                          &c.nR0, &c.A, &c.max_iter, &c.warm, &c.record, &c.lam))
        return NULL;
    if (c.B < 0 || c.F < 1 || c.U < 0 || c.C < 0 || c.M < 1 || c.d < 1 || c.A < 1 ||
        c.NC % c.A != 0 || c.max_iter < 1 || c.nR0 < 1) {
        PyErr_SetString(PyExc_ValueError, "_emloop.fit_problems: impossible shapes");
        return NULL;
    }
    Py_ssize_t B = c.B, U = c.U, M = c.M, NC = c.NC, d = c.d, nw = c.warm ? B : 1;
    Py_ssize_t hist_rows = c.record ? c.max_iter : 1;
    struct {
        Py_ssize_t count, itemsize;
        const char *name;
        int writable;
    } spec[N_BUFS] = {
        {c.F * (Py_ssize_t)c.C * U, 8, "cTt", 0}, {c.C, 8, "cells", 0},
        {c.F * U, 8, "w_fold", 0},                {d * U, 8, "XT", 0},
        {c.T * U, 8, "XXT", 0},                   {c.T, 8, "ti", 0},
        {c.T, 8, "tj", 0},                        {B, 8, "fold", 0},
        {B, 8, "regs", 0},                        {B * d * d, 8, "steps", 0},
        {B, 8, "tol_abs", 0},                     {c.nR0 * M * U, 8, "R0", 0},
        {nw * M * NC, 8, "beta0", 0},             {nw * M * d, 8, "alpha0", 0},
        {B * M * NC, 8, "beta_out", 1},           {B * M * d, 8, "alpha_out", 1},
        {B * M * U, 8, "R_out", 1},               {B, 8, "obj_out", 1},
        {B, 1, "conv_out", 1},                    {B, 8, "n_iter_out", 1},
        {hist_rows * B, 8, "hist", 1},
    };
    Buf bufs[N_BUFS];
    memset(bufs, 0, sizeof(bufs));
    int bad = 0;
    for (int i = 0; i < N_BUFS && !bad; i++)
        bad = get_buf(o[i], &bufs[i], spec[i].count, spec[i].itemsize, spec[i].name,
                      spec[i].writable) < 0;
    int rc = 0;
    if (!bad) {
        const void *v[N_BUFS];
        for (int i = 0; i < N_BUFS; i++) v[i] = bufs[i].view.buf;
        c.cTt = v[0], c.cells = v[1], c.w_fold = v[2], c.XT = v[3], c.XXT = v[4];
        c.ti = v[5], c.tj = v[6], c.fold = v[7], c.regs = v[8], c.steps = v[9];
        c.tol_abs = v[10], c.R0 = v[11], c.beta0 = v[12], c.alpha0 = v[13];
        c.beta_out = (double *)v[14], c.alpha_out = (double *)v[15], c.R_out = (double *)v[16];
        c.obj_out = (double *)v[17], c.conv_out = (uint8_t *)v[18];
        c.n_iter_out = (int64_t *)v[19], c.hist = (double *)v[20];
        for (Py_ssize_t b = 0; b < B && !bad; b++)
            if (c.fold[b] < 0 || c.fold[b] >= c.F) {
                PyErr_SetString(PyExc_ValueError, "_emloop.fit_problems: a fold out of range");
                bad = 1;
            }
        for (Py_ssize_t i = 0; i < c.C && !bad; i++)
            if (c.cells[i] < 0 || c.cells[i] >= NC) {
                PyErr_SetString(PyExc_ValueError, "_emloop.fit_problems: a cell out of range");
                bad = 1;
            }
        for (Py_ssize_t t = 0; t < c.T && !bad; t++)
            if (c.ti[t] < 0 || c.ti[t] >= d || c.tj[t] < 0 || c.tj[t] >= d) {
                PyErr_SetString(PyExc_ValueError, "_emloop.fit_problems: ti/tj out of range");
                bad = 1;
            }
        if (!bad) {
            Py_BEGIN_ALLOW_THREADS rc = fit_problems(&c);
            Py_END_ALLOW_THREADS
        }
    }
    for (int i = 0; i < N_BUFS; i++)
        if (bufs[i].held) PyBuffer_Release(&bufs[i].view);
    if (bad) return NULL;
    if (rc < 0) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyObject *py_vexp(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *xo, *oo;
    if (!PyArg_ParseTuple(args, "OO", &xo, &oo)) return NULL;
    Buf x = {0}, out = {0};
    Py_ssize_t n = 0;
    int bad = 0;
    if (PyObject_GetBuffer(xo, &x.view, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    x.held = 1;
    n = x.view.len / 8;
    bad = x.view.itemsize != 8 || get_buf(oo, &out, n, 8, "out", 1) < 0;
    if (bad && !PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "_emloop.vexp: x must be float64");
    if (!bad) {
        Py_BEGIN_ALLOW_THREADS vexp(x.view.buf, out.view.buf, n);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&x.view);
    if (out.held) PyBuffer_Release(&out.view);
    if (bad) return NULL;
    Py_RETURN_NONE;
}

static PyObject *py_isa(PyObject *self, PyObject *args) {
    (void)self, (void)args;
    return PyUnicode_FromString(isa_name);
}

static PyMethodDef methods[] = {
    {"fit_problems", py_fit_problems, METH_VARARGS,
     "Run EM on every problem (see em_compiled.run, which builds the arguments)."},
    {"vexp", py_vexp, METH_VARARGS, "out[:] = exp(x) (float64, C-contiguous), the loop's exp."},
    {"isa", py_isa, METH_NOARGS, "The instruction set of the copy that runs (avx512, avx2, baseline)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_emloop",
                                    "The compiled EM loop (see em_compiled.py).", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__emloop(void) {
    pick_isa();
    return PyModule_Create(&module);
}
