/* cspr._core plant binding: the simulated plant (cspr/plant.h) on its own, as the shafts of simulated CAN drives
 * (cspr.drives.link.PlantShafts), and sim_attach_drives (a cspr_sim on the drive rings instead of its plant).
 *
 * plant_new builds the plant exactly as cspr_sim_init does: at rest at pose x0, the cables holding the static
 * equilibrium tensions of the centroid TD. plant_step advances it over a time span with motor torques held,
 * in steps of at most max_dt (the plant's integrator is tuned for the 0.5 ms control period), and writes the
 * encoder angles, motor speeds, tensions and pose into the caller's buffers: no allocation per call, the GIL
 * released for the integration. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "binding_common.h"
#include "cspr/drive_io_ring.h"
#include "cspr/kinematics.h"
#include "cspr/plant.h"
#include "cspr/tension_distribution.h"

#define PLANT_CAPSULE "cspr._core.plant"
#define SIM_CAPSULE "cspr._core.sim"
#define PLANT_MAX_STEPS 200000 /* one call covers at most this many integration steps (100 s at 0.5 ms) */

cspr_drive_io_ring *cspr_py_ring_of(PyObject *cap);

static void plant_free(PyObject *cap) { free(PyCapsule_GetPointer(cap, PLANT_CAPSULE)); }

/* plant_new(model, x0, n_substeps) -> capsule: the plant at rest at x0 [m, rad] in static equilibrium */
PyObject *cspr_py_plant_new(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *omodel, *ox0;
    int n_sub;
    if (!PyArg_ParseTuple(args, "OOi", &omodel, &ox0, &n_sub)) return NULL;
    cspr_robot_model md;
    double x0[6];
    if (cspr_py_parse_model(omodel, &md) < 0 || cspr_py_parse_pose(ox0, x0, "x0") < 0) return NULL;
    double W[6 * CSPR_MAX_CABLES], f[6];
    cspr_status st = cspr_wrench_matrix(&md.a[0][0], &md.b[0][0], md.m, x0, W, NULL);
    if (st == CSPR_OK) st = cspr_static_wrench(md.mass, md.com, x0, md.gravity, f);
    if (st != CSPR_OK) return cspr_py_raise_status(st, "plant_new: static wrench at x0");
    cspr_td_result r;
    st = cspr_td_solve(W, f, md.t_min, md.t_max, md.m, CSPR_TD_CENTROID, NULL, &r);
    if (!cspr_status_is_success(st)) return cspr_py_raise_status(st, "plant_new: static tensions at x0");
    cspr_plant *p = malloc(sizeof *p); /* once, before real time */
    if (!p) return PyErr_NoMemory();
    st = cspr_plant_init(p, &md, x0, r.tensions, n_sub);
    if (st != CSPR_OK) {
        free(p);
        return cspr_py_raise_status(st, "plant_new");
    }
    PyObject *cap = PyCapsule_New(p, PLANT_CAPSULE, plant_free);
    if (!cap) free(p);
    return cap;
}

/* A C-contiguous float64 buffer of exactly n items (writable if asked). */
static int doubles_buf(PyObject *o, Py_buffer *v, Py_ssize_t n, int writable, const char *name)
{
    if (PyObject_GetBuffer(o, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) return -1;
    const char *fm = v->format ? v->format : "B";
    if (fm[0] == '<' || fm[0] == '=' || fm[0] == '@') ++fm;
    if (fm[0] != 'd' || fm[1] != '\0' || v->len != n * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values", name, n);
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

/* plant_step(plant, torque, span_s, max_dt_s, brake, q_out, qd_out, tension_out, pose_out) -> steps taken.
 * torque [N m] per cable held over span_s [s], integrated in ceil(span / max_dt) equal steps; brake 1 holds the
 * motor angles (torques ignored). q_out: encoder angles [rad]; qd_out [rad/s]; tension_out [N]; pose_out 6
 * [m, rad]. CoreError invalid_input on a non-finite torque (the state is then unchanged). */
PyObject *cspr_py_plant_step(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *ot, *oq, *oqd, *ote, *opose;
    double span, max_dt;
    int brake;
    if (!PyArg_ParseTuple(args, "OOddiOOOO", &cap, &ot, &span, &max_dt, &brake, &oq, &oqd, &ote, &opose)) return NULL;
    cspr_plant *p = PyCapsule_GetPointer(cap, PLANT_CAPSULE);
    if (!p) return NULL;
    if (!(span >= 0.0) || !(max_dt > 0.0) || !isfinite(span) || ceil(span / max_dt) > PLANT_MAX_STEPS)
        return cspr_py_raise_status(CSPR_INVALID_INPUT, "plant_step: span_s >= 0, max_dt_s > 0, <= 200000 steps");
    const int m = p->model.m;
    Py_buffer bt, bq, bqd, bte, bpose;
    if (doubles_buf(ot, &bt, m, 0, "torque") < 0) return NULL;
    if (doubles_buf(oq, &bq, m, 1, "q_out") < 0) goto f_t;
    if (doubles_buf(oqd, &bqd, m, 1, "qd_out") < 0) goto f_q;
    if (doubles_buf(ote, &bte, m, 1, "tension_out") < 0) goto f_qd;
    if (doubles_buf(opose, &bpose, 6, 1, "pose_out") < 0) goto f_te;
    int steps = 0;
    cspr_status st = CSPR_OK;
    Py_BEGIN_ALLOW_THREADS;
    p->brake = brake ? 1 : 0;
    const int n = span > 0.0 ? (int)ceil(span / max_dt - 1e-9) : 0;
    const double h = n > 0 ? span / n : 0.0;
    for (; steps < n && st == CSPR_OK; ++steps) st = cspr_plant_step(p, bt.buf, h);
    if (st == CSPR_OK) {
        double xd[6];
        cspr_plant_encoders(p, bq.buf);
        memcpy(bqd.buf, p->qd, sizeof(double) * (size_t)m);
        memcpy(bte.buf, p->tension, sizeof(double) * (size_t)m);
        cspr_plant_pose(p, bpose.buf, xd);
    }
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&bpose);
    PyBuffer_Release(&bte);
    PyBuffer_Release(&bqd);
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bt);
    if (st != CSPR_OK) return cspr_py_raise_status(st, "plant_step");
    return PyLong_FromLong(steps);
f_te:
    PyBuffer_Release(&bte);
f_qd:
    PyBuffer_Release(&bqd);
f_q:
    PyBuffer_Release(&bq);
f_t:
    PyBuffer_Release(&bt);
    return NULL;
}

/* plant_info(plant) -> dict: m, slack_events, slack_mask, brake */
PyObject *cspr_py_plant_info(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_plant *p = PyCapsule_GetPointer(cap, PLANT_CAPSULE);
    if (!p) return NULL;
    return Py_BuildValue("{s:i,s:i,s:i,s:i}", "m", p->model.m, "slack_events", p->slack_events, "slack_mask",
                         p->slack_mask, "brake", p->brake);
}

/* sim_attach_drives(sim, ring) -> None: the simulation's control step talks to external drives through ring
 * instead of its plant (before the first step; the sim capsule keeps the ring alive through its context). */
PyObject *cspr_py_sim_attach_drives(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *oring;
    if (!PyArg_ParseTuple(args, "OO", &cap, &oring)) return NULL;
    cspr_sim *s = PyCapsule_GetPointer(cap, SIM_CAPSULE);
    if (!s) return NULL;
    cspr_drive_io_ring *ring = cspr_py_ring_of(oring);
    if (!ring) return NULL;
    if (PyCapsule_GetContext(cap) || ring->m != s->ctrl.model.m)
        return cspr_py_raise_status(CSPR_INVALID_INPUT, "sim_attach_drives: once, same m");
    const cspr_drive_io io = cspr_drive_io_ring_io(ring);
    cspr_sim_attach_drives(s, &io);
    Py_INCREF(oring);
    if (PyCapsule_SetContext(cap, oring) < 0) {
        Py_DECREF(oring);
        return NULL;
    }
    Py_RETURN_NONE;
}
