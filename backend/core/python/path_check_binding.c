/* cspr._core path-check binding: the job path checked with dynamics (cspr/path_check.h), GIL released.
 * Outputs travel in two caller-owned buffers (the Pythonic API is cspr.feasibility.check_segments_dynamic):
 *   ints_out    int32, 7 blocks of cap: segment, kind, index, static_status, static_weakest, dyn_status, dyn_weakest;
 *   doubles_out float64, blocks of cap: t, s, value, static_margin, dyn_margin; of cap x 6: x, xd, xdd, wrench;
 *               of cap x m: t_static, t_dyn (cap (29 + 2 m) in all). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "binding_common.h"
#include "cspr/path_check.h"

typedef struct {
    Py_buffer view;
    int held;
} pc_buf;

static void pc_release(pc_buf *b)
{
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

/* A C-contiguous buffer of 'd' (float64) or 'i' (int32) items; n < 0 accepts any multiple of -n items. */
static int pc_get(PyObject *obj, pc_buf *b, Py_ssize_t n, char kind, int writable, const char *name)
{
    b->held = 0;
    const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    const char *f = b->view.format ? b->view.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') ++f;
    const Py_ssize_t size = kind == 'd' ? (Py_ssize_t)sizeof(double) : (Py_ssize_t)sizeof(int);
    const int fmt_ok = f[1] == '\0' && (kind == 'd' ? f[0] == 'd' : (f[0] == 'i' || (f[0] == 'l' && sizeof(long) == 4)));
    if (!fmt_ok || b->view.itemsize != size) {
        PyErr_Format(PyExc_TypeError, "%s: expected a buffer of %s", name, kind == 'd' ? "float64" : "int32");
        pc_release(b);
        return -1;
    }
    const Py_ssize_t items = b->view.len / size;
    if ((n >= 0 && items != n) || (n < 0 && items % (-n) != 0)) {
        PyErr_Format(PyExc_ValueError, "%s: %zd items is not the expected size", name, items);
        pc_release(b);
        return -1;
    }
    return 0;
}

/* path_check(model, starts, ends, payload_kg, n_seg, limits, pose_min, pose_max, length_min, length_max, step_m,
 *            step_rad, min_samples, ints_out|None, doubles_out|None) -> (status, n_samples, compute_ns)
 * With None outputs it only counts the samples. */
PyObject *cspr_py_path_check(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *omodel, *ostart, *oend, *okg, *olim, *olo, *ohi, *oints, *odbl;
    int n_seg, min_samples;
    double lmin, lmax, step_m, step_rad;
    if (!PyArg_ParseTuple(args, "OOOOiOOOddddiOO", &omodel, &ostart, &oend, &okg, &n_seg, &olim, &olo, &ohi, &lmin,
                          &lmax, &step_m, &step_rad, &min_samples, &oints, &odbl))
        return NULL;
    if (n_seg < 1 || n_seg > CSPR_PATH_MAX_SEGMENTS) {
        PyErr_Format(PyExc_ValueError, "n_seg = %d outside [1, %d]", n_seg, CSPR_PATH_MAX_SEGMENTS);
        return NULL;
    }
    cspr_robot_model md;
    cspr_traj_limits lim;
    if (cspr_py_parse_model(omodel, &md) < 0 || cspr_py_parse_limits(olim, &lim) < 0) return NULL;
    enum { N_IN = 5 };
    pc_buf bufs[N_IN + 2];
    PyObject *objs[N_IN] = {ostart, oend, okg, olo, ohi};
    const Py_ssize_t sizes[N_IN] = {6 * n_seg, 6 * n_seg, n_seg, 6, 6};
    const char *names[N_IN] = {"starts", "ends", "payload_kg", "pose_min", "pose_max"};
    int n_held = 0;
    for (; n_held < N_IN; ++n_held)
        if (pc_get(objs[n_held], &bufs[n_held], sizes[n_held], 'd', 0, names[n_held]) < 0) goto fail;
    cspr_path_check_config cfg;
    memcpy(cfg.pose_min, bufs[3].view.buf, sizeof cfg.pose_min);
    memcpy(cfg.pose_max, bufs[4].view.buf, sizeof cfg.pose_max);
    cfg.length_min = lmin;
    cfg.length_max = lmax;
    cfg.step_m = step_m;
    cfg.step_rad = step_rad;
    cfg.min_samples = min_samples;
    cspr_path_samples out;
    cspr_path_samples *pout = NULL;
    int cap = 0;
    if (oints != Py_None || odbl != Py_None) {
        if (pc_get(oints, &bufs[N_IN], -7, 'i', 1, "ints_out") < 0) goto fail;
        ++n_held;
        const Py_ssize_t c = bufs[N_IN].view.len / (Py_ssize_t)sizeof(int) / 7;
        if (c > CSPR_PATH_MAX_SAMPLES) {
            PyErr_Format(PyExc_ValueError, "ints_out: capacity %zd above %d samples", c, CSPR_PATH_MAX_SAMPLES);
            goto fail;
        }
        cap = (int)c;
        const int m = md.m;
        if (pc_get(odbl, &bufs[N_IN + 1], (Py_ssize_t)cap * (29 + 2 * m), 'd', 1, "doubles_out") < 0) goto fail;
        ++n_held;
        int *I = bufs[N_IN].view.buf;
        double *D = bufs[N_IN + 1].view.buf;
        out.segment = I;
        out.kind = I + cap;
        out.index = I + 2 * cap;
        out.static_status = I + 3 * cap;
        out.static_weakest = I + 4 * cap;
        out.dyn_status = I + 5 * cap;
        out.dyn_weakest = I + 6 * cap;
        out.t = D;
        out.s = D + cap;
        out.value = D + 2 * (Py_ssize_t)cap;
        out.static_margin = D + 3 * (Py_ssize_t)cap;
        out.dyn_margin = D + 4 * (Py_ssize_t)cap;
        out.x = D + 5 * (Py_ssize_t)cap;
        out.xd = D + 11 * (Py_ssize_t)cap;
        out.xdd = D + 17 * (Py_ssize_t)cap;
        out.wrench = D + 23 * (Py_ssize_t)cap;
        out.t_static = D + 29 * (Py_ssize_t)cap;
        out.t_dyn = D + (29 + (Py_ssize_t)m) * cap;
        pout = &out;
    }
    cspr_status st;
    int n = 0;
    int64_t ns = 0;
    const double(*starts)[6] = (const double(*)[6])bufs[0].view.buf;
    const double(*ends)[6] = (const double(*)[6])bufs[1].view.buf;
    const double *kg = bufs[2].view.buf;
    Py_BEGIN_ALLOW_THREADS;
    st = cspr_path_check(&md, &cfg, starts, ends, kg, n_seg, &lim, cap, pout, &n, &ns);
    Py_END_ALLOW_THREADS;
    for (int i = 0; i < n_held; ++i) pc_release(&bufs[i]);
    return Py_BuildValue("iiL", (int)st, n, (long long)ns);
fail:
    for (int i = 0; i < n_held; ++i) pc_release(&bufs[i]);
    return NULL;
}
