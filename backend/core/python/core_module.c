/* cspr._core: a thin CPython binding of the C core. Arrays travel through the buffer protocol (C-contiguous,
 * float64 / int32 / int64, sizes checked here); the Pythonic API, shapes and errors are in the cspr Python package. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <limits.h>
#include <stddef.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "cspr/sim.h"
#include "cspr/tension_distribution.h"
#include "linalg_qr.h"
#include "td_internal.h"
#include "monotonic_clock.h"

typedef struct {
    Py_buffer view;
    int held;
} buf_t;

static void buf_release(buf_t *b)
{
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

/* Acquire a C-contiguous buffer of `n` items of format `fmt` ('d', 'i' or 'q'). */
static int buf_get(PyObject *obj, buf_t *b, Py_ssize_t n, char fmt, int writable, const char *name)
{
    b->held = 0;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') ++f;
    Py_ssize_t want = fmt == 'd' ? (Py_ssize_t)sizeof(double) : fmt == 'i' ? 4 : 8;
    int fmt_ok = (f[0] == fmt && f[1] == '\0') || (fmt == 'q' && (f[0] == 'l') && f[1] == '\0' && sizeof(long) == 8);
    if (!fmt_ok || b->view.itemsize != want) {
        PyErr_Format(PyExc_TypeError, "%s: expected a buffer of format '%c'", name, fmt);
        buf_release(b);
        return -1;
    }
    if (b->view.len != n * want) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items, got %zd", name, n, b->view.len / want);
        buf_release(b);
        return -1;
    }
    return 0;
}

static int check_m(int m)
{
    if (m < 1 || m > CSPR_MAX_CABLES) {
        PyErr_Format(PyExc_ValueError, "number of cables m = %d outside [1, %d]", m, CSPR_MAX_CABLES);
        return -1;
    }
    return 0;
}

/* Number of float64 items in a buffer (for sizes implied by an output array). */
static Py_ssize_t n_doubles(PyObject *obj)
{
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_SIMPLE) < 0) return -1;
    Py_ssize_t n = v.len / (Py_ssize_t)sizeof(double);
    PyBuffer_Release(&v);
    return n;
}

/* wrench_matrix(a, b, pose, W_out, L_out) -> status; m is the length of L_out */
static PyObject *py_wrench_matrix(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oa, *ob, *op, *oW, *oL;
    if (!PyArg_ParseTuple(args, "OOOOO", &oa, &ob, &op, &oW, &oL)) return NULL;
    Py_ssize_t nm = n_doubles(oL);
    if (nm < 0) return NULL;
    int m = (int)nm;
    if (check_m(m) < 0) return NULL;
    buf_t a, b, p, W, L;
    if (buf_get(oa, &a, 3 * m, 'd', 0, "a") < 0) return NULL;
    if (buf_get(ob, &b, 3 * m, 'd', 0, "b") < 0) goto fail_a;
    if (buf_get(op, &p, 6, 'd', 0, "pose") < 0) goto fail_b;
    if (buf_get(oW, &W, 6 * m, 'd', 1, "W_out") < 0) goto fail_p;
    if (buf_get(oL, &L, m, 'd', 1, "L_out") < 0) goto fail_W;
    int st = cspr_wrench_matrix(a.view.buf, b.view.buf, m, p.view.buf, W.view.buf, L.view.buf);
    buf_release(&L);
    buf_release(&W);
    buf_release(&p);
    buf_release(&b);
    buf_release(&a);
    return PyLong_FromLong(st);
fail_W:
    buf_release(&W);
fail_p:
    buf_release(&p);
fail_b:
    buf_release(&b);
fail_a:
    buf_release(&a);
    return NULL;
}

/* static_wrench(mass, com, pose, gravity, f_out) -> status */
static PyObject *py_static_wrench(PyObject *self, PyObject *args)
{
    (void)self;
    double mass;
    PyObject *oc, *op, *og, *of;
    if (!PyArg_ParseTuple(args, "dOOOO", &mass, &oc, &op, &og, &of)) return NULL;
    buf_t c, p, g, f;
    if (buf_get(oc, &c, 3, 'd', 0, "com") < 0) return NULL;
    if (buf_get(op, &p, 6, 'd', 0, "pose") < 0) goto fail_c;
    if (buf_get(og, &g, 3, 'd', 0, "gravity") < 0) goto fail_p;
    if (buf_get(of, &f, 6, 'd', 1, "f_out") < 0) goto fail_g;
    int st = cspr_static_wrench(mass, c.view.buf, p.view.buf, g.view.buf, f.view.buf);
    buf_release(&f);
    buf_release(&g);
    buf_release(&p);
    buf_release(&c);
    return PyLong_FromLong(st);
fail_g:
    buf_release(&g);
fail_p:
    buf_release(&p);
fail_c:
    buf_release(&c);
    return NULL;
}

static int warm_from(PyObject *obj, buf_t *b, cspr_td_warm_start **ws)
{
    b->held = 0;
    *ws = NULL;
    if (obj == Py_None) return 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return -1;
    b->held = 1;
    if (b->view.len != (Py_ssize_t)sizeof(cspr_td_warm_start)) {
        PyErr_Format(PyExc_ValueError, "warm start: expected a writable buffer of %zd bytes",
                     (Py_ssize_t)sizeof(cspr_td_warm_start));
        buf_release(b);
        return -1;
    }
    *ws = (cspr_td_warm_start *)b->view.buf;
    if ((*ws)->n_pairs < 0 || (*ws)->n_pairs > CSPR_MAX_VERTICES) (*ws)->n_pairs = 0;
    return 0;
}

/* The argument count of a METH_FASTCALL entry point. */
static int fast_args(Py_ssize_t nargs, Py_ssize_t want, const char *fname)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s() takes exactly %zd arguments (%zd given)", fname, want, nargs);
        return -1;
    }
    return 0;
}

static int arg_int(PyObject *o, int *out, const char *name)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < INT_MIN || v > INT_MAX) {
        PyErr_Format(PyExc_OverflowError, "%s out of range", name);
        return -1;
    }
    *out = (int)v;
    return 0;
}

/* td_solve(W, f, t_min, t_max, m, method, warm, tensions_out, tp_out, N_out, vertices_out, lines_out)
 *   -> (status, n_vertices, cx, cy, area, margin_lambda, margin_tension, iterations, warm_started, compute_ns)
 * compute_ns: the C call timed here (two CLOCK_MONOTONIC reads). */
static PyObject *py_td_solve(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (fast_args(nargs, 12, "td_solve") < 0) return NULL;
    int m, method;
    if (arg_int(args[4], &m, "m") < 0 || arg_int(args[5], &method, "method") < 0) return NULL;
    if (check_m(m) < 0) return NULL;
    buf_t bufs[10];
    PyObject *objs[10] = {args[0], args[1], args[2], args[3], args[7], args[8], args[9], args[10], args[11], args[6]};
    const Py_ssize_t sizes[9] = {6 * m, 6, m, m, m, m, 2 * m, 2 * CSPR_MAX_VERTICES, 2 * CSPR_MAX_VERTICES};
    const char fmts[9] = {'d', 'd', 'd', 'd', 'd', 'd', 'd', 'd', 'i'};
    const char *names[9] = {"W", "f", "t_min", "t_max", "tensions_out", "tp_out", "N_out", "vertices_out", "lines_out"};
    int n_held = 0;
    for (; n_held < 9; ++n_held)
        if (buf_get(objs[n_held], &bufs[n_held], sizes[n_held], fmts[n_held], n_held >= 4, names[n_held]) < 0) goto fail;
    cspr_td_warm_start *ws;
    if (warm_from(objs[9], &bufs[9], &ws) < 0) goto fail;
    n_held = 10;
    cspr_td_result r;
    Py_BEGIN_ALLOW_THREADS;
    const int64_t t0 = cspr_monotonic_ns();
    cspr_td_solve(bufs[0].view.buf, bufs[1].view.buf, bufs[2].view.buf, bufs[3].view.buf, m, (cspr_td_method)method,
                  ws, &r);
    r.compute_ns = cspr_monotonic_ns() - t0;
    Py_END_ALLOW_THREADS;
    const int nv = r.n_vertices;
    memcpy(bufs[4].view.buf, r.tensions, (size_t)m * sizeof(double));
    memcpy(bufs[5].view.buf, r.t_p, (size_t)m * sizeof(double));
    memcpy(bufs[6].view.buf, r.N, (size_t)(2 * m) * sizeof(double));
    memset(bufs[7].view.buf, 0, sizeof r.vertices);
    memset(bufs[8].view.buf, 0, sizeof r.vertex_lines);
    memcpy(bufs[7].view.buf, r.vertices, (size_t)(2 * nv) * sizeof(double));
    memcpy(bufs[8].view.buf, r.vertex_lines, (size_t)(2 * nv) * sizeof(int));
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    return Py_BuildValue("iidddddiiL", r.status, r.n_vertices, r.centroid[0], r.centroid[1], r.area, r.margin_lambda,
                         r.margin_tension, r.iterations, r.warm_started, (long long)r.compute_ns);
fail:
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    return NULL;
}

/* The fast path's buffer check: a C-contiguous float64 buffer of exactly this shape (ndim 1 or 2; d1 < 0: any
 * second dimension), else 0 with no
 * Python error set (the caller then takes the slow path, which explains what is wrong). */
static int fast_doubles(PyObject *obj, Py_buffer *v, int ndim, Py_ssize_t d0, Py_ssize_t d1)
{
    if (PyObject_GetBuffer(obj, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return 0;
    }
    const char *fm = v->format;
    int ok = fm && (fm[0] == 'd' || ((fm[0] == '<' || fm[0] == '=' || fm[0] == '@') && fm[1] == 'd')) &&
             v->itemsize == (Py_ssize_t)sizeof(double) && v->ndim == ndim && v->shape && v->shape[0] == d0 &&
             (ndim == 1 || d1 < 0 || v->shape[1] == d1);
    if (ok) ok = (fm[0] == 'd') ? fm[1] == '\0' : fm[2] == '\0';
    if (!ok) PyBuffer_Release(v);
    return ok;
}

/* A bound: an exact Python float or int (every cable the same), or m float64 values. 1 ok, 0 not for the fast path,
 * -1 a Python error. */
static int fast_bound(PyObject *obj, int m, double *tmp, Py_buffer *v, int *held, const double **out)
{
    *held = 0;
    if (PyFloat_CheckExact(obj) || PyLong_CheckExact(obj)) {
        const double x = PyFloat_AsDouble(obj);
        if (x == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            return 0; /* an int too large for a double: the slow path says so */
        }
        for (int k = 0; k < m; ++k) tmp[k] = x;
        *out = tmp;
        return 1;
    }
    if (!fast_doubles(obj, v, 1, m, 0)) return 0;
    *held = 1;
    *out = v->buf;
    return 1;
}

/* td_solve_fast(W, f, t_min, t_max, method, warm) -> bytes | None
 * The fast path of cspr.distribute: W a C-contiguous float64 (6, m) buffer (m in [6, 16]), f (6,), bounds Python
 * scalars or (m,) float64, method an int code, warm None or a writable buffer of WARM_START_SIZE bytes. Returns the
 * raw cspr_td_result (TD_RESULT_LAYOUT gives the field offsets; compute_ns timed here), or None when an argument is
 * not of these exact kinds (the caller validates and converts, then calls again). */
static PyObject *py_td_solve_fast(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 6) {
        PyErr_Format(PyExc_TypeError, "td_solve_fast() takes exactly 6 arguments (%zd given)", nargs);
        return NULL;
    }
    if (!PyLong_CheckExact(args[4])) Py_RETURN_NONE;
    const long method = PyLong_AsLong(args[4]);
    if (method < 0 || method >= CSPR_TD_METHOD_COUNT) Py_RETURN_NONE;
    Py_buffer vW, vf, vlo, vhi, vws;
    if (!fast_doubles(args[0], &vW, 2, CSPR_DOF, -1)) Py_RETURN_NONE;
    const Py_ssize_t m_cols = vW.shape[1];
    PyObject *ret = Py_None;
    if (m_cols < CSPR_DOF || m_cols > CSPR_MAX_CABLES) goto release_W;
    const int m = (int)m_cols;
    int hlo = 0, hhi = 0, hws = 0;
    double lo_tmp[CSPR_MAX_CABLES], hi_tmp[CSPR_MAX_CABLES];
    const double *lo = NULL, *hi = NULL;
    cspr_td_warm_start *ws = NULL;
    if (!fast_doubles(args[1], &vf, 1, CSPR_DOF, 0)) goto release_W;
    if (fast_bound(args[2], m, lo_tmp, &vlo, &hlo, &lo) != 1) goto release_f;
    if (fast_bound(args[3], m, hi_tmp, &vhi, &hhi, &hi) != 1) goto release_lo;
    if (args[5] != Py_None) {
        if (!PyByteArray_CheckExact(args[5]) || PyByteArray_GET_SIZE(args[5]) != (Py_ssize_t)sizeof(cspr_td_warm_start))
            goto release_hi;
        if (PyObject_GetBuffer(args[5], &vws, PyBUF_SIMPLE | PyBUF_WRITABLE) < 0) {
            PyErr_Clear();
            goto release_hi;
        }
        hws = 1;
        ws = vws.buf;
        if (ws->n_pairs < 0 || ws->n_pairs > CSPR_MAX_VERTICES) ws->n_pairs = 0;
    }
    /* solve straight into the bytes object that carries the result to Python (no copy) */
    ret = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)sizeof(cspr_td_result));
    if (ret) {
        cspr_td_result *r = (cspr_td_result *)(void *)PyBytes_AS_STRING(ret);
        const int64_t t0 = cspr_monotonic_ns();
        cspr_td_solve(vW.buf, vf.buf, lo, hi, m, (cspr_td_method)method, ws, r);
        r->compute_ns = cspr_monotonic_ns() - t0;
        /* entries past n_vertices are not written by the core: zero them so the bytes are deterministic */
        const int nv = r->n_vertices < 0 ? 0 : r->n_vertices;
        memset(r->vertices + 2 * nv, 0, sizeof r->vertices - (size_t)(2 * nv) * sizeof(double));
        memset(r->vertex_lines + 2 * nv, 0, sizeof r->vertex_lines - (size_t)(2 * nv) * sizeof(int));
    }
    if (hws) PyBuffer_Release(&vws);
release_hi:
    if (hhi) PyBuffer_Release(&vhi);
release_lo:
    if (hlo) PyBuffer_Release(&vlo);
release_f:
    PyBuffer_Release(&vf);
release_W:
    PyBuffer_Release(&vW);
    if (ret == Py_None) Py_RETURN_NONE;
    return ret;
}

/* td_solve_batch(W, f, t_min, t_max, m, K, method, warm, T_out, status_out, ns_out) -> None
 * Problems are solved in order with the GIL released; the warm start carries from one problem to the next.
 * ns_out[k]: the time from the end of problem k - 1 to the end of problem k (one clock read per problem). */
static PyObject *py_td_solve_batch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (fast_args(nargs, 11, "td_solve_batch") < 0) return NULL;
    int m, method;
    if (arg_int(args[4], &m, "m") < 0 || arg_int(args[6], &method, "method") < 0) return NULL;
    const Py_ssize_t K = PyLong_AsSsize_t(args[5]);
    if (K == -1 && PyErr_Occurred()) return NULL;
    if (check_m(m) < 0) return NULL;
    if (K < 0) {
        PyErr_SetString(PyExc_ValueError, "K must be >= 0");
        return NULL;
    }
    buf_t bufs[8];
    PyObject *objs[8] = {args[0], args[1], args[2], args[3], args[8], args[9], args[10], args[7]};
    const Py_ssize_t sizes[7] = {K * 6 * m, K * 6, m, m, K * m, K, K};
    const char fmts[7] = {'d', 'd', 'd', 'd', 'd', 'i', 'q'};
    const char *names[7] = {"W", "f", "t_min", "t_max", "T_out", "status_out", "ns_out"};
    int n_held = 0;
    for (; n_held < 7; ++n_held)
        if (buf_get(objs[n_held], &bufs[n_held], sizes[n_held], fmts[n_held], n_held >= 4, names[n_held]) < 0) goto fail;
    cspr_td_warm_start *ws;
    if (warm_from(objs[7], &bufs[7], &ws) < 0) goto fail;
    n_held = 8;
    {
        const double *W = bufs[0].view.buf, *f = bufs[1].view.buf, *lo = bufs[2].view.buf, *hi = bufs[3].view.buf;
        double *T = bufs[4].view.buf;
        int *S = bufs[5].view.buf;
        long long *NS = bufs[6].view.buf;
        Py_BEGIN_ALLOW_THREADS;
        cspr_td_result r;
        int64_t t_prev = cspr_monotonic_ns();
        for (Py_ssize_t k = 0; k < K; ++k) {
            cspr_td_solve(W + k * 6 * m, f + k * 6, lo, hi, m, (cspr_td_method)method, ws, &r);
            memcpy(T + k * m, r.tensions, (size_t)m * sizeof(double));
            S[k] = r.status;
            const int64_t t_now = cspr_monotonic_ns();
            NS[k] = t_now - t_prev;
            t_prev = t_now;
        }
        Py_END_ALLOW_THREADS;
    }
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    Py_RETURN_NONE;
fail:
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    return NULL;
}

#define BENCH_STAGES 8

/* bench(stage, W, f, t_min, t_max, a, b, poses, m, K, passes, ns_out) -> None
 * Per call: ns_out (passes * K) receives each call's own time [ns], the clock read just before and just after it
 * (the pair's own cost is what stage 7 measures: subtract its minimum). Passes run back to back over the K problems
 * (trajectory order for the warm start, reset at the start of each pass).
 * stage: 0 wrench matrix, 1 nullspace (QR + t_p + N), 2 centroid cold, 3 centroid warm, 4 enumeration (the core's),
 *        5 closed form, 6 textbook enumeration (every crossing against every bound, hull, centroid), 7 empty. */
static PyObject *py_bench(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (fast_args(nargs, 12, "bench") < 0) return NULL;
    int stage, m, passes;
    if (arg_int(args[0], &stage, "stage") < 0 || arg_int(args[8], &m, "m") < 0 ||
        arg_int(args[10], &passes, "passes") < 0)
        return NULL;
    const Py_ssize_t K = PyLong_AsSsize_t(args[9]);
    if (K == -1 && PyErr_Occurred()) return NULL;
    if (check_m(m) < 0) return NULL;
    if (K < 1 || passes < 1 || stage < 0 || stage >= BENCH_STAGES) {
        PyErr_SetString(PyExc_ValueError, "bench: K >= 1, passes >= 1, stage in [0, 7]");
        return NULL;
    }
    buf_t bufs[8];
    PyObject *objs[8] = {args[1], args[2], args[3], args[4], args[5], args[6], args[7], args[11]};
    const Py_ssize_t sizes[8] = {K * 6 * m, K * 6, m, m, 3 * m, 3 * m, K * 6, passes * K};
    const char *names[8] = {"W", "f", "t_min", "t_max", "a", "b", "poses", "ns_out"};
    int n_held = 0;
    for (; n_held < 8; ++n_held)
        if (buf_get(objs[n_held], &bufs[n_held], sizes[n_held], 'd', n_held == 7, names[n_held]) < 0) goto fail;
    {
        const double *W = bufs[0].view.buf, *f = bufs[1].view.buf, *lo = bufs[2].view.buf, *hi = bufs[3].view.buf;
        const double *a = bufs[4].view.buf, *b = bufs[5].view.buf, *poses = bufs[6].view.buf;
        double *out = bufs[7].view.buf;
        volatile double sink = 0.0;
        Py_BEGIN_ALLOW_THREADS;
        cspr_td_result r;
        cspr_td_warm_start ws;
        double Wtmp[6 * CSPR_MAX_CABLES], L[CSPR_MAX_CABLES], tp[CSPR_MAX_CABLES], N[CSPR_MAX_CABLES * CSPR_MAX_NULL];
        for (int p = 0; p < passes; ++p) {
            memset(&ws, 0, sizeof ws);
            for (Py_ssize_t k = 0; k < K; ++k) {
                const double *Wk = W + k * 6 * m, *fk = f + 6 * k;
                const int64_t t0 = cspr_monotonic_ns();
                switch (stage) {
                case 0: cspr_wrench_matrix(a, b, m, poses + 6 * k, Wtmp, L); break;
                case 1: cspr_td_nullspace(Wk, fk, m, tp, N); break;
                case 2: cspr_td_solve(Wk, fk, lo, hi, m, CSPR_TD_CENTROID, NULL, &r); break;
                case 3: cspr_td_solve(Wk, fk, lo, hi, m, CSPR_TD_CENTROID, &ws, &r); break;
                case 4: cspr_td_solve(Wk, fk, lo, hi, m, CSPR_TD_ENUMERATION, NULL, &r); break;
                case 5: cspr_td_solve(Wk, fk, lo, hi, m, CSPR_TD_CLOSED_FORM, NULL, &r); break;
                case 6: cspr_td_solve_textbook(Wk, fk, lo, hi, m, &r); break;
                default: break;
                }
                const int64_t t1 = cspr_monotonic_ns();
                out[(Py_ssize_t)p * K + k] = (double)(t1 - t0);
                sink += (stage == 0) ? Wtmp[0] : (stage == 1) ? N[0] : (stage >= 2 && stage <= 6) ? r.tensions[0] : 0.0;
            }
        }
        Py_END_ALLOW_THREADS;
        (void)sink;
    }
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    Py_RETURN_NONE;
fail:
    for (int i = 0; i < n_held; ++i) buf_release(&bufs[i]);
    return NULL;
}

PyObject *cspr_py_CoreError = NULL;

PyObject *cspr_py_raise_status(int st, const char *context)
{
    PyObject *text = (context && context[0]) ? PyUnicode_FromFormat("%s: %s", context, cspr_status_message(st))
                                             : PyUnicode_FromString(cspr_status_message(st));
    if (!text) return NULL;
    PyObject *exc = PyObject_CallOneArg(cspr_py_CoreError, text);
    Py_DECREF(text);
    if (!exc) return NULL;
    PyObject *code = PyLong_FromLong(st), *name = PyUnicode_FromString(cspr_status_name(st)),
             *msg = PyUnicode_FromString(cspr_status_message(st));
    if (code && name && msg && PyObject_SetAttrString(exc, "code", code) == 0 &&
        PyObject_SetAttrString(exc, "name", name) == 0 && PyObject_SetAttrString(exc, "message", msg) == 0)
        PyErr_SetObject(cspr_py_CoreError, exc);
    Py_XDECREF(code);
    Py_XDECREF(name);
    Py_XDECREF(msg);
    Py_DECREF(exc);
    return NULL;
}

/* check_status(code, context="") -> None; raises CoreError unless the status is a success (ok, degenerate) */
static PyObject *py_check_status(PyObject *self, PyObject *args)
{
    (void)self;
    int code;
    const char *context = "";
    if (!PyArg_ParseTuple(args, "i|s", &code, &context)) return NULL;
    if (cspr_status_is_success(code)) Py_RETURN_NONE;
    return cspr_py_raise_status(code, context);
}

static PyObject *py_status_name(PyObject *self, PyObject *arg)
{
    (void)self;
    long code = PyLong_AsLong(arg);
    if (code == -1 && PyErr_Occurred()) return NULL;
    return PyUnicode_FromString(cspr_status_name((int)code));
}

static PyObject *py_status_message(PyObject *self, PyObject *arg)
{
    (void)self;
    long code = PyLong_AsLong(arg);
    if (code == -1 && PyErr_Occurred()) return NULL;
    return PyUnicode_FromString(cspr_status_message((int)code));
}

/* simulation binding (sim_binding.c) */
PyObject *cspr_py_sim_new(PyObject *self, PyObject *args);
PyObject *cspr_py_sim_command(PyObject *self, PyObject *args);
PyObject *cspr_py_sim_run(PyObject *self, PyObject *args);
PyObject *cspr_py_sim_state(PyObject *self, PyObject *arg);
PyObject *cspr_py_sim_fields(PyObject *self, PyObject *noargs);
PyObject *cspr_py_rt_run(PyObject *self, PyObject *args);
/* service binding (service_binding.c) */
PyObject *cspr_py_svc_new(PyObject *self, PyObject *args);
PyObject *cspr_py_svc_start(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_stop(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_send(PyObject *self, PyObject *args);
PyObject *cspr_py_svc_poll_replies(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_poll_events(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_poll_telemetry(PyObject *self, PyObject *args);
PyObject *cspr_py_svc_info(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_names(PyObject *self, PyObject *noargs);
PyObject *cspr_py_svc_held_pose(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_wake_seq(PyObject *self, PyObject *cap);
PyObject *cspr_py_svc_wait(PyObject *self, PyObject *args);
PyObject *cspr_py_names(PyObject *self, PyObject *noargs);
PyObject *cspr_py_svc_attach_drives(PyObject *self, PyObject *args);
/* drive binding (drive_binding.c) */
PyObject *cspr_py_drive_ring_new(PyObject *self, PyObject *args);
PyObject *cspr_py_drive_ring_push(PyObject *self, PyObject *args);
PyObject *cspr_py_drive_ring_pop(PyObject *self, PyObject *args);
PyObject *cspr_py_drive_ring_info(PyObject *self, PyObject *cap);
PyObject *cspr_py_drive_ring_ticks(PyObject *self, PyObject *cap);
PyObject *cspr_py_drive_ring_set_extrapolation(PyObject *self, PyObject *args);
/* plant binding (plant_binding.c) */
PyObject *cspr_py_plant_new(PyObject *self, PyObject *args);
PyObject *cspr_py_plant_step(PyObject *self, PyObject *args);
PyObject *cspr_py_plant_info(PyObject *self, PyObject *cap);
PyObject *cspr_py_sim_attach_drives(PyObject *self, PyObject *args);
/* workspace binding (workspace_binding.c) */
PyObject *cspr_py_workspace_grid(PyObject *self, PyObject *args);
/* path-check binding (path_check_binding.c) */
PyObject *cspr_py_path_check(PyObject *self, PyObject *args);

static PyMethodDef methods[] = {
    {"sim_new", cspr_py_sim_new, METH_VARARGS, "sim_new(ctrl_model, ctrl_cfg, plant_model, sim_cfg, waypoints, limits)"},
    {"sim_command", cspr_py_sim_command, METH_VARARGS, "sim_command(sim, 'start'|'pause'|'resume')"},
    {"sim_run", cspr_py_sim_run, METH_VARARGS, "sim_run(sim, n, hold_ticks, log_every, log_out, tick_ns_out)"},
    {"sim_state", cspr_py_sim_state, METH_O, "sim_state(sim) -> dict"},
    {"sim_fields", cspr_py_sim_fields, METH_NOARGS, "sim_fields() -> [(name, offset, length)]"},
    {"rt_run", cspr_py_rt_run, METH_VARARGS, "rt_run(sim, rate_hz, n, fifo_priority, cpu, lock, log_every, ...)"},
    {"wrench_matrix", py_wrench_matrix, METH_VARARGS, "wrench_matrix(a, b, pose, W_out, L_out) -> status"},
    {"static_wrench", py_static_wrench, METH_VARARGS, "static_wrench(mass, com, pose, gravity, f_out) -> status"},
    {"td_solve", (PyCFunction)(void (*)(void))py_td_solve, METH_FASTCALL,
     "td_solve(...) -> tuple; see cspr.tension_distribution"},
    {"td_solve_fast", (PyCFunction)(void (*)(void))py_td_solve_fast, METH_FASTCALL,
     "td_solve_fast(W, f, t_min, t_max, method, warm) -> bytes (raw cspr_td_result) | None (not the fast kinds)"},
    {"td_solve_batch", (PyCFunction)(void (*)(void))py_td_solve_batch, METH_FASTCALL,
     "td_solve_batch(...) -> None; GIL released"},
    {"workspace_grid", cspr_py_workspace_grid, METH_VARARGS,
     "workspace_grid(a, b, m, mass, com, gravity, t_min, t_max, z, rpy, x_min, x_max, nx, y_min, y_max, ny, "
     "feasible_out, margin_out|None) -> (status, compute_ns); GIL released"},
    {"path_check", cspr_py_path_check, METH_VARARGS,
     "path_check(model, starts, ends, payload_kg, n_seg, limits, pose_min, pose_max, length_min, length_max, step_m, "
     "step_rad, min_samples, ints_out|None, doubles_out|None) -> (status, n_samples, compute_ns); GIL released"},
    {"bench", (PyCFunction)(void (*)(void))py_bench, METH_FASTCALL,
     "bench(stage, ...) -> None; each call's own time [ns] into ns_out (passes * K)"},
    {"svc_new", cspr_py_svc_new, METH_VARARGS, "svc_new(ctrl_model, ctrl_cfg, plant_model, sim_cfg, x0, home, rt, every)"},
    {"svc_start", cspr_py_svc_start, METH_O, "svc_start(svc) -> report dict"},
    {"svc_stop", cspr_py_svc_stop, METH_O, "svc_stop(svc)"},
    {"svc_send", cspr_py_svc_send, METH_VARARGS, "svc_send(svc, id, verb, waypoints, limits, payload_kg) -> bool"},
    {"svc_poll_replies", cspr_py_svc_poll_replies, METH_O, "svc_poll_replies(svc) -> [dict]"},
    {"svc_poll_events", cspr_py_svc_poll_events, METH_O, "svc_poll_events(svc) -> [dict]"},
    {"svc_poll_telemetry", cspr_py_svc_poll_telemetry, METH_VARARGS, "svc_poll_telemetry(svc, max_n) -> [dict]"},
    {"svc_info", cspr_py_svc_info, METH_O, "svc_info(svc) -> dict"},
    {"svc_held_pose", cspr_py_svc_held_pose, METH_O, "svc_held_pose(svc) -> [6] the pose held now [m, rad]"},
    {"svc_wake_seq", cspr_py_svc_wake_seq, METH_O, "svc_wake_seq(svc) -> int: the loop's wake-up sequence now"},
    {"svc_wait", cspr_py_svc_wait, METH_VARARGS,
     "svc_wait(svc, seen, timeout_s) -> int: block (GIL released) until the loop pushes after `seen`, or timeout"},
    {"svc_names", cspr_py_svc_names, METH_NOARGS, "svc_names() -> {modes, commands}"},
    {"names", cspr_py_names, METH_NOARGS,
     "names() -> {modes, commands, faults, stop_reasons, event_kinds, td_methods, statuses, drive_faults, outcomes}: "
     "tuples of the C tables"},
    {"svc_attach_drives", cspr_py_svc_attach_drives, METH_VARARGS,
     "svc_attach_drives(svc, ring): external drives instead of the simulated plant (before svc_start)"},
    {"drive_ring_new", cspr_py_drive_ring_new, METH_VARARGS, "drive_ring_new(m, max_stale_ticks) -> ring"},
    {"drive_ring_push", cspr_py_drive_ring_push, METH_VARARGS,
     "drive_ring_push(ring, seq, stamp_ns, q, qd, tension|None, faults) -> bool; GIL released"},
    {"drive_ring_pop", cspr_py_drive_ring_pop, METH_VARARGS,
     "drive_ring_pop(ring, torque_out) -> -1 none, 0 torques, 1 brake; GIL released"},
    {"drive_ring_info", cspr_py_drive_ring_info, METH_O, "drive_ring_info(ring) -> dict"},
    {"drive_ring_ticks", cspr_py_drive_ring_ticks, METH_O,
     "drive_ring_ticks(ring) -> int: control ticks the loop has run on the ring (its clock)"},
    {"drive_ring_set_extrapolation", cspr_py_drive_ring_set_extrapolation, METH_VARARGS,
     "drive_ring_set_extrapolation(ring, dt_s, max_ticks): q + qd * min(ticks since the sample, max_ticks) * dt_s"},
    {"plant_new", cspr_py_plant_new, METH_VARARGS, "plant_new(model, x0, n_substeps) -> plant (static equilibrium)"},
    {"plant_step", cspr_py_plant_step, METH_VARARGS,
     "plant_step(plant, torque, span_s, max_dt_s, brake, q_out, qd_out, tension_out, pose_out) -> steps; GIL "
     "released"},
    {"plant_info", cspr_py_plant_info, METH_O, "plant_info(plant) -> dict"},
    {"sim_attach_drives", cspr_py_sim_attach_drives, METH_VARARGS,
     "sim_attach_drives(sim, ring): the simulation on external drives instead of its plant (before running)"},
    {"check_status", py_check_status, METH_VARARGS, "check_status(code, context='') -> None; raises CoreError"},
    {"status_name", py_status_name, METH_O, "status_name(code) -> str"},
    {"status_message", py_status_message, METH_O, "status_message(code) -> str"},
    {NULL, NULL, 0, NULL},
};

static int exec_module(PyObject *mod)
{
    if (!cspr_py_CoreError) {
        /* One exception family for the package: the binding's error derives from cspr.errors.CsprError (the base
         * of every exception cspr raises on purpose) and from ValueError (the inputs did not allow a result).
         * cspr.errors imports nothing at load time, so importing it here during the package's own import is safe. */
        PyObject *errors = PyImport_ImportModule("cspr.errors");
        if (!errors) return -1;
        PyObject *base = PyObject_GetAttrString(errors, "CsprError");
        Py_DECREF(errors);
        if (!base) return -1;
        PyObject *bases = PyTuple_Pack(2, base, PyExc_ValueError);
        Py_DECREF(base);
        if (!bases) return -1;
        cspr_py_CoreError = PyErr_NewExceptionWithDoc(
            "cspr._core.CoreError",
            "A status of the C core that is not a success: a cspr.errors.CsprError and a ValueError (the inputs "
            "did not allow a result), with .code (int), .name ('infeasible', ...) and .message (the status "
            "table's sentence).",
            bases, NULL);
        Py_DECREF(bases);
        if (!cspr_py_CoreError) return -1;
    }
    if (PyModule_AddObjectRef(mod, "CoreError", cspr_py_CoreError) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "MAX_CABLES", CSPR_MAX_CABLES) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "MAX_VERTICES", CSPR_MAX_VERTICES) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "WARM_START_SIZE", (long)sizeof(cspr_td_warm_start)) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "TD_RESULT_SIZE", (long)sizeof(cspr_td_result)) < 0) return -1;
    {
        /* byte offsets of cspr_td_result's fields, for decoding td_solve_fast's bytes (native byte order) */
        PyObject *layout = Py_BuildValue(
            "{s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n,s:n}", "status",
            (Py_ssize_t)offsetof(cspr_td_result, status), "m", (Py_ssize_t)offsetof(cspr_td_result, m), "tensions",
            (Py_ssize_t)offsetof(cspr_td_result, tensions), "t_p", (Py_ssize_t)offsetof(cspr_td_result, t_p), "N",
            (Py_ssize_t)offsetof(cspr_td_result, N), "n_vertices", (Py_ssize_t)offsetof(cspr_td_result, n_vertices),
            "vertices", (Py_ssize_t)offsetof(cspr_td_result, vertices), "vertex_lines",
            (Py_ssize_t)offsetof(cspr_td_result, vertex_lines), "centroid",
            (Py_ssize_t)offsetof(cspr_td_result, centroid), "area", (Py_ssize_t)offsetof(cspr_td_result, area),
            "margin_lambda", (Py_ssize_t)offsetof(cspr_td_result, margin_lambda), "margin_tension",
            (Py_ssize_t)offsetof(cspr_td_result, margin_tension), "iterations",
            (Py_ssize_t)offsetof(cspr_td_result, iterations), "warm_started",
            (Py_ssize_t)offsetof(cspr_td_result, warm_started), "compute_ns",
            (Py_ssize_t)offsetof(cspr_td_result, compute_ns), "size", (Py_ssize_t)sizeof(cspr_td_result));
        if (!layout) return -1;
        const int rc = PyModule_AddObjectRef(mod, "TD_RESULT_LAYOUT", layout);
        Py_DECREF(layout);
        if (rc < 0) return -1;
    }
    if (PyModule_AddIntConstant(mod, "STATUS_COUNT", CSPR_STATUS_COUNT) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "SIM_SAMPLE_DOUBLES", CSPR_SIM_SAMPLE_DOUBLES) < 0) return -1;
    if (PyModule_AddIntConstant(mod, "MAX_WAYPOINTS", CSPR_MAX_WAYPOINTS) < 0) return -1;
    return 0;
}

static PyModuleDef_Slot slots[] = {{Py_mod_exec, exec_module}, {0, NULL}};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "cspr._core", "The cspr real-time C core (thin binding).", 0, methods, slots, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__core(void) { return PyModuleDef_Init(&moduledef); }
