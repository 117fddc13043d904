/* cspr._core workspace binding: the static wrench-feasible workspace grid, computed with the GIL released.
 * Arrays travel through the buffer protocol (C-contiguous, sizes checked here); the Pythonic API is
 * cspr.workspace. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "cspr/workspace.h"

typedef struct {
    Py_buffer view;
    int held;
} ws_buf;

static void ws_release(ws_buf *b)
{
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

/* Accept 'd' (float64) or, for kind 'B', a byte-sized boolean or unsigned char ('?' or 'B') buffer of n items. */
static int ws_get(PyObject *obj, ws_buf *b, Py_ssize_t n, char kind, int writable, const char *name)
{
    b->held = 0;
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@' || f[0] == '|') ++f;
    const int fmt_ok = f[1] == '\0' && (kind == 'd' ? f[0] == 'd' : (f[0] == 'B' || f[0] == '?'));
    const Py_ssize_t size = kind == 'd' ? (Py_ssize_t)sizeof(double) : 1;
    if (!fmt_ok || b->view.itemsize != size) {
        PyErr_Format(PyExc_TypeError, "%s: expected a buffer of %s", name, kind == 'd' ? "float64" : "uint8 or bool");
        ws_release(b);
        return -1;
    }
    if (b->view.len != n * size) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items, got %zd", name, n, b->view.len / size);
        ws_release(b);
        return -1;
    }
    return 0;
}

/* workspace_grid(a, b, m, mass, com, gravity, t_min, t_max, z, rpy, x_min, x_max, nx, y_min, y_max, ny,
 *                feasible_out, margin_out|None) -> (status, compute_ns)
 * feasible_out: ny * nx uint8 or bool; margin_out: ny * nx float64 or None. */
PyObject *cspr_py_workspace_grid(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oa, *ob, *oc, *og, *olo, *ohi, *orpy, *ofe, *oma;
    int m, nx, ny;
    double mass, z, x_min, x_max, y_min, y_max;
    if (!PyArg_ParseTuple(args, "OOidOOOOdOddiddiOO", &oa, &ob, &m, &mass, &oc, &og, &olo, &ohi, &z, &orpy, &x_min,
                          &x_max, &nx, &y_min, &y_max, &ny, &ofe, &oma))
        return NULL;
    if (m < 1 || m > CSPR_MAX_CABLES) {
        PyErr_Format(PyExc_ValueError, "number of cables m = %d outside [1, %d]", m, CSPR_MAX_CABLES);
        return NULL;
    }
    if (nx < 1 || nx > CSPR_WORKSPACE_MAX_N || ny < 1 || ny > CSPR_WORKSPACE_MAX_N) {
        PyErr_Format(PyExc_ValueError, "grid %d x %d: nx and ny must be in [1, %d]", nx, ny, CSPR_WORKSPACE_MAX_N);
        return NULL;
    }
    const Py_ssize_t cells = (Py_ssize_t)nx * (Py_ssize_t)ny;
    enum { N_IN = 7 };
    ws_buf bufs[N_IN + 2];
    PyObject *objs[N_IN] = {oa, ob, oc, og, olo, ohi, orpy};
    const Py_ssize_t sizes[N_IN] = {3 * m, 3 * m, 3, 3, m, m, 3};
    const char *names[N_IN] = {"a", "b", "com", "gravity", "t_min", "t_max", "rpy"};
    int n_held = 0;
    for (; n_held < N_IN; ++n_held)
        if (ws_get(objs[n_held], &bufs[n_held], sizes[n_held], 'd', 0, names[n_held]) < 0) goto fail;
    if (ws_get(ofe, &bufs[N_IN], cells, 'B', 1, "feasible_out") < 0) goto fail;
    ++n_held;
    double *margin = NULL;
    bufs[N_IN + 1].held = 0;
    if (oma != Py_None) {
        if (ws_get(oma, &bufs[N_IN + 1], cells, 'd', 1, "margin_out") < 0) goto fail;
        margin = bufs[N_IN + 1].view.buf;
    }
    ++n_held;
    cspr_status st;
    int64_t ns = 0;
    Py_BEGIN_ALLOW_THREADS;
    st = cspr_workspace_grid(bufs[0].view.buf, bufs[1].view.buf, m, mass, bufs[2].view.buf, bufs[3].view.buf,
                             bufs[4].view.buf, bufs[5].view.buf, z, bufs[6].view.buf, x_min, x_max, nx, y_min, y_max,
                             ny, bufs[N_IN].view.buf, margin, &ns);
    Py_END_ALLOW_THREADS;
    for (int i = 0; i < n_held; ++i) ws_release(&bufs[i]);
    return Py_BuildValue("iL", (int)st, (long long)ns);
fail:
    for (int i = 0; i < n_held; ++i) ws_release(&bufs[i]);
    return NULL;
}
