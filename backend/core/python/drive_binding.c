/* cspr._core drive binding: the ring side of external drives (cspr/drive_io_ring.h) for a bridge written in Python
 * (the CAN bridge): push a measurement sample, pop the newest torque command. Both release the GIL around the
 * ring operation and allocate nothing in C (the arrays are the caller's buffers, parsed without copies). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>
#include <string.h>

#include "binding_common.h"
#include "cspr/drive_io_ring.h"

#define RING_CAPSULE "cspr._core.drive_ring"

static void ring_free(PyObject *cap)
{
    void *p = PyCapsule_GetPointer(cap, RING_CAPSULE);
    free(p);
}

cspr_drive_io_ring *cspr_py_ring_of(PyObject *cap) { return PyCapsule_GetPointer(cap, RING_CAPSULE); }

/* drive_ring_new(m, max_stale_ticks) -> capsule */
PyObject *cspr_py_drive_ring_new(PyObject *self, PyObject *args)
{
    (void)self;
    int m, max_stale;
    if (!PyArg_ParseTuple(args, "ii", &m, &max_stale)) return NULL;
    cspr_drive_io_ring *d = malloc(sizeof *d); /* once, before real time */
    if (!d) return PyErr_NoMemory();
    const cspr_status st = cspr_drive_io_ring_init(d, m, max_stale);
    if (st != CSPR_OK) {
        free(d);
        return cspr_py_raise_status(st, "drive_ring_new: m in [1, 16], max_stale_ticks >= 0");
    }
    PyObject *cap = PyCapsule_New(d, RING_CAPSULE, ring_free);
    if (!cap) free(d);
    return cap;
}

/* A C-contiguous float64 buffer of exactly m items. */
static int doubles_in(PyObject *o, Py_buffer *v, int m, int writable, const char *name)
{
    if (PyObject_GetBuffer(o, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) return -1;
    const char *f = v->format ? v->format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') ++f;
    if (f[0] != 'd' || f[1] != '\0' || v->len != (Py_ssize_t)(m * sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "%s: expected %d float64 values", name, m);
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

/* drive_ring_push(ring, seq, stamp_ns, q, qd, tension|None, faults[, pose]) -> bool (False: ring full, sample
 * dropped); pose: 12 float64, the platform's pose [m, rad] then its rate [m/s, rad/s] (a simulation's truth or an
 * external pose sensor: for supervision and logs, never for control) */
PyObject *cspr_py_drive_ring_push(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *oq, *oqd, *ot, *op = Py_None;
    long long seq, stamp;
    int faults;
    if (!PyArg_ParseTuple(args, "OLLOOOi|O", &cap, &seq, &stamp, &oq, &oqd, &ot, &faults, &op)) return NULL;
    cspr_drive_io_ring *d = cspr_py_ring_of(cap);
    if (!d) return NULL;
    Py_buffer bq, bqd, bt;
    if (doubles_in(oq, &bq, d->m, 0, "q") < 0) return NULL;
    if (doubles_in(oqd, &bqd, d->m, 0, "qd") < 0) {
        PyBuffer_Release(&bq);
        return NULL;
    }
    const int have_t = ot != Py_None;
    if (have_t && doubles_in(ot, &bt, d->m, 0, "tension") < 0) {
        PyBuffer_Release(&bq);
        PyBuffer_Release(&bqd);
        return NULL;
    }
    Py_buffer bp;
    const int have_p = op != Py_None;
    if (have_p && doubles_in(op, &bp, 12, 0, "pose") < 0) {
        PyBuffer_Release(&bq);
        PyBuffer_Release(&bqd);
        if (have_t) PyBuffer_Release(&bt);
        return NULL;
    }
    cspr_drive_sample s; /* on the stack: no allocation */
    int ok;
    Py_BEGIN_ALLOW_THREADS;
    memset(&s, 0, sizeof s);
    s.seq = seq;
    s.stamp_ns = stamp;
    s.faults = faults;
    memcpy(s.q, bq.buf, sizeof(double) * (size_t)d->m);
    memcpy(s.qd, bqd.buf, sizeof(double) * (size_t)d->m);
    if (have_t) {
        memcpy(s.tension, bt.buf, sizeof(double) * (size_t)d->m);
        s.tension_valid = 1;
    }
    if (have_p) {
        memcpy(s.pose, bp.buf, sizeof s.pose);
        memcpy(s.pose_rate, (const double *)bp.buf + 6, sizeof s.pose_rate);
        s.pose_valid = 1;
    }
    ok = cspr_drive_ring_push_measurement(d, &s);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bqd);
    if (have_t) PyBuffer_Release(&bt);
    if (have_p) PyBuffer_Release(&bp);
    return PyBool_FromLong(ok);
}

/* drive_ring_pop(ring, torque_out) -> -1 no new command, 0 torques written into torque_out [N m], 1 brake */
PyObject *cspr_py_drive_ring_pop(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *oout;
    if (!PyArg_ParseTuple(args, "OO", &cap, &oout)) return NULL;
    cspr_drive_io_ring *d = cspr_py_ring_of(cap);
    if (!d) return NULL;
    Py_buffer bo;
    if (doubles_in(oout, &bo, d->m, 1, "torque_out") < 0) return NULL;
    cspr_drive_command c;
    int got;
    Py_BEGIN_ALLOW_THREADS;
    got = cspr_drive_ring_pop_command(d, &c);
    if (got) memcpy(bo.buf, c.torque, sizeof(double) * (size_t)d->m);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&bo);
    return PyLong_FromLong(got ? (c.brake ? 1 : 0) : -1);
}

/* drive_ring_ticks(ring) -> int: the control ticks the loop has run on this ring (its clock; any thread) */
PyObject *cspr_py_drive_ring_ticks(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_drive_io_ring *d = cspr_py_ring_of(cap);
    if (!d) return NULL;
    return PyLong_FromLongLong((long long)cspr_drive_ring_ticks(d));
}

/* drive_ring_info(ring) -> dict: m, samples_dropped, commands_dropped, stale_ticks (as the loop counted them), ticks */
PyObject *cspr_py_drive_ring_info(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_drive_io_ring *d = cspr_py_ring_of(cap);
    if (!d) return NULL;
    return Py_BuildValue("{s:i,s:K,s:K,s:L,s:L}", "m", d->m, "samples_dropped",
                         (unsigned long long)atomic_load(&d->meas_ring.dropped), "commands_dropped",
                         (unsigned long long)atomic_load(&d->cmd_ring.dropped), "stale_ticks",
                         (long long)atomic_load(&d->stale_ticks_shared), "ticks",
                         (long long)cspr_drive_ring_ticks(d));
}

/* drive_ring_set_extrapolation(ring, dt_s, max_ticks) -> None: first-order hold between samples (0: zero-order) */
PyObject *cspr_py_drive_ring_set_extrapolation(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    double dt;
    int max_ticks;
    if (!PyArg_ParseTuple(args, "Odi", &cap, &dt, &max_ticks)) return NULL;
    cspr_drive_io_ring *d = cspr_py_ring_of(cap);
    if (!d) return NULL;
    const cspr_status st = cspr_drive_io_ring_set_extrapolation(d, dt, max_ticks);
    if (st != CSPR_OK) return cspr_py_raise_status(st, "drive_ring_set_extrapolation: dt_s >= 0, max_ticks >= 0");
    Py_RETURN_NONE;
}
