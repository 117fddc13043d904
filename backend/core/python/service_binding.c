/* cspr._core service binding: the robot control service loop (C thread) and its rings, for `cspr core`. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>
#include <string.h>

#include "binding_common.h"
#include "cspr/drive_io_ring.h"
#include "cspr/robot_service.h"

#define SVC_CAPSULE "cspr._core.service"

static void svc_free(PyObject *cap)
{
    cspr_robot_service *svc = PyCapsule_GetPointer(cap, SVC_CAPSULE);
    if (!svc) return;
    cspr_service_stop(svc);
    free(svc);
    Py_XDECREF((PyObject *)PyCapsule_GetContext(cap)); /* the attached drive ring, kept alive until now */
}

cspr_drive_io_ring *cspr_py_ring_of(PyObject *cap);

/* svc_attach_drives(svc, ring) -> None: the loop talks to external drives through ring instead of the simulated
 * plant. Before svc_start only (CoreError invalid_input otherwise); the service keeps the ring alive. */
PyObject *cspr_py_svc_attach_drives(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *oring;
    if (!PyArg_ParseTuple(args, "OO", &cap, &oring)) return NULL;
    cspr_robot_service *svc = PyCapsule_GetPointer(cap, SVC_CAPSULE);
    if (!svc) return NULL;
    cspr_drive_io_ring *ring = cspr_py_ring_of(oring);
    if (!ring) return NULL;
    if (atomic_load(&svc->loop.running) || PyCapsule_GetContext(cap) || ring->m != svc->sim.ctrl.model.m)
        return cspr_py_raise_status(CSPR_INVALID_INPUT, "svc_attach_drives: once, before svc_start, same m");
    const cspr_drive_io io = cspr_drive_io_ring_io(ring);
    cspr_sim_attach_drives(&svc->sim, &io);
    Py_INCREF(oring);
    if (PyCapsule_SetContext(cap, oring) < 0) {
        Py_DECREF(oring);
        return NULL;
    }
    Py_RETURN_NONE;
}

static cspr_robot_service *svc_of(PyObject *cap) { return PyCapsule_GetPointer(cap, SVC_CAPSULE); }

/* svc_new(ctrl_model, ctrl_cfg, plant_model, sim_cfg, x0, home, rt, telemetry_every) -> (status, capsule|None) */
PyObject *cspr_py_svc_new(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ocm, *occ, *opm, *osc, *ox0, *ohome, *ort;
    int every;
    if (!PyArg_ParseTuple(args, "OOOOOOOi", &ocm, &occ, &opm, &osc, &ox0, &ohome, &ort, &every)) return NULL;
    cspr_robot_model cm, pm;
    cspr_controller_config cc;
    cspr_sim_config sc;
    double x0[6], home[6], v;
    if (cspr_py_parse_model(ocm, &cm) < 0 || cspr_py_parse_ctrl(occ, &cc) < 0 || cspr_py_parse_model(opm, &pm) < 0 ||
        cspr_py_parse_sim_config(osc, &sc) < 0 || cspr_py_parse_pose(ox0, x0, "x0") < 0 || cspr_py_parse_pose(ohome, home, "home") < 0)
        return NULL;
    if (!PyDict_Check(ort)) {
        PyErr_SetString(PyExc_TypeError, "rt: expected a dict");
        return NULL;
    }
    cspr_rt_config rt = {2000.0, 0, -1, 0};
    if (cspr_py_dict_double(ort, "rate_hz", &rt.rate_hz) < 0) return NULL;
    if (cspr_py_dict_double(ort, "fifo_priority", &v) < 0) return NULL;
    rt.fifo_priority = (int)v;
    if (cspr_py_dict_double(ort, "cpu", &v) < 0) return NULL;
    rt.cpu = (int)v;
    if (cspr_py_dict_double(ort, "lock_memory", &v) < 0) return NULL;
    rt.lock_memory = (int)v;
    cspr_robot_service *svc = malloc(sizeof *svc); /* once, before real time */
    if (!svc) return PyErr_NoMemory();
    cspr_status st = cspr_service_init(svc, &cm, &cc, &pm, &sc, x0, home, &rt, every);
    if (st != CSPR_OK) {
        free(svc);
        return Py_BuildValue("iO", (int)st, Py_None);
    }
    PyObject *cap = PyCapsule_New(svc, SVC_CAPSULE, svc_free);
    if (!cap) {
        free(svc);
        return NULL;
    }
    return Py_BuildValue("iN", 0, cap);
}

PyObject *cspr_py_svc_start(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    cspr_status st = cspr_service_start(svc);
    return Py_BuildValue("{s:i,s:s,s:s,s:s,s:i,s:i,s:i}", "status", (int)st, "fifo", svc->loop.report.fifo_message, "mlock",
                         svc->loop.report.mlock_message, "affinity", svc->loop.report.affinity_message, "fifo_ok",
                         svc->loop.report.fifo_ok, "mlock_ok", svc->loop.report.mlock_ok, "affinity_ok", svc->loop.report.affinity_ok);
}

PyObject *cspr_py_svc_stop(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    Py_BEGIN_ALLOW_THREADS;
    cspr_service_stop(svc);
    Py_END_ALLOW_THREADS;
    Py_RETURN_NONE;
}

/* svc_send(cap, id, verb, waypoints|None, limits|None, payload_kg) -> bool (False: command ring full) */
PyObject *cspr_py_svc_send(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *owp, *olim;
    long long id;
    int verb;
    double payload;
    if (!PyArg_ParseTuple(args, "OLiOOd", &cap, &id, &verb, &owp, &olim, &payload)) return NULL;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    cspr_command *c = calloc(1, sizeof *c); /* non-RT side */
    if (!c) return PyErr_NoMemory();
    c->id = id;
    c->verb = verb;
    c->payload_kg = payload;
    if (owp != Py_None) {
        double wp[CSPR_MAX_WAYPOINTS][6];
        cspr_traj_limits lim;
        int n = cspr_py_parse_waypoints(owp, wp);
        if (n < 0 || cspr_py_parse_limits(olim, &lim) < 0) {
            free(c);
            return NULL;
        }
        cspr_status st = cspr_trajectory_plan(&c->traj, (const double(*)[6])wp, n, &lim);
        if (st != CSPR_OK) {
            free(c);
            return cspr_py_raise_status(st, "motion planning");
        }
    }
    int ok = cspr_service_send(svc, c);
    free(c);
    return PyBool_FromLong(ok);
}

PyObject *cspr_py_svc_poll_replies(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    PyObject *list = PyList_New(0);
    cspr_reply r;
    while (cspr_service_poll_reply(svc, &r)) {
        PyObject *d = Py_BuildValue("{s:L,s:s,s:O,s:s,s:s,s:d,s:s}", "id", (long long)r.id, "verb",
                                    cspr_command_name(r.verb), "accepted", r.accepted ? Py_True : Py_False,
                                    "mode_before", cspr_mode_name(r.mode_before), "mode_after",
                                    cspr_mode_name(r.mode_after), "t", r.t, "reason", r.reason);
        if (!d || PyList_Append(list, d) < 0) {
            Py_XDECREF(d);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(d);
    }
    return list;
}

PyObject *cspr_py_svc_poll_events(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    PyObject *list = PyList_New(0);
    cspr_event e;
    while (cspr_service_poll_event(svc, &e)) {
        PyObject *d = Py_BuildValue("{s:d,s:s,s:s,s:i,s:L,s:d}", "t", e.t, "kind", cspr_event_name(e.kind), "mode",
                                    cspr_mode_name(e.mode), "detail", e.detail, "motion_id", (long long)e.motion_id,
                                    "wall_time", e.wall_time);
        if (!d || PyList_Append(list, d) < 0) {
            Py_XDECREF(d);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(d);
    }
    return list;
}

static PyObject *doubles(const double *x, int n)
{
    PyObject *l = PyList_New(n);
    if (!l) return NULL;
    for (int i = 0; i < n; ++i) PyList_SET_ITEM(l, i, PyFloat_FromDouble(x[i]));
    return l;
}

/* svc_poll_telemetry(cap, max_n) -> list of dicts (oldest first) */
PyObject *cspr_py_svc_poll_telemetry(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    int max_n;
    if (!PyArg_ParseTuple(args, "Oi", &cap, &max_n)) return NULL;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    const int m = svc->sim.ctrl.model.m;
    PyObject *list = PyList_New(0);
    cspr_telemetry t;
    for (int k = 0; k < max_n && cspr_service_poll_telemetry(svc, &t); ++k) {
        PyObject *d = Py_BuildValue(
            "{s:d,s:L,s:s,s:L,s:d,s:i,s:d,s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:i,s:i,s:i,s:N,s:N,s:d,s:d,s:d,s:d,s:d,"
            "s:L,s:N,s:N,s:d}",
            "t", t.t, "tick", (long long)t.tick, "mode", cspr_mode_name(t.mode), "motion_id", (long long)t.motion_id,
            "progress", t.progress, "segment", t.segment, "payload_kg", t.payload_kg, "x_d", doubles(t.x_d, 6), "xd_d",
            doubles(t.xd_d, 6), "x", doubles(t.x, 6), "xd", doubles(t.xd, 6), "lengths", doubles(t.lengths, m), "t_cmd",
            doubles(t.t_cmd, m), "t_sim", doubles(t.t_sim, m), "t_min", doubles(t.t_min, m), "t_max",
            doubles(t.t_max, m), "td_status", t.td_status, "faults", t.faults, "stop_reasons", t.stop_reasons,
            "vertices", doubles(t.vertices, 2 * t.n_vertices), "centroid", doubles(t.centroid, 2), "margin_lambda",
            t.margin_lambda, "err_pos", t.err_pos, "err_ori", t.err_ori, "tick_us_max", t.tick_us_max,
            "jitter_us_max", t.jitter_us_max, "overruns", (long long)t.overruns, "tp", doubles(t.tp, m), "nullspace",
            doubles(t.nullspace, 2 * m), "wall_time", t.wall_time);
        if (!d || PyList_Append(list, d) < 0) {
            Py_XDECREF(d);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(d);
    }
    return list;
}

PyObject *cspr_py_svc_info(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    int64_t last_id;
    int last_outcome;
    double last_t;
    cspr_service_last_motion(svc, &last_id, &last_outcome, &last_t);
    /* skipped_periods: deadlines the loop skipped after overruns (never run late, back to back): with ticks, every
     * period since start (docs/control.md, Real-time loop) */
    return Py_BuildValue("{s:s,s:L,s:L,s:L,s:K,s:K,s:K,s:K,s:i,s:L,s:s,s:d}", "mode",
                         cspr_mode_name(atomic_load(&svc->shared_mode)), "ticks", (long long)atomic_load(&svc->ticks),
                         "overruns", (long long)atomic_load(&svc->loop.overruns), "skipped_periods",
                         (long long)atomic_load(&svc->loop.skipped), "telemetry_dropped",
                         (unsigned long long)atomic_load(&svc->tel_ring.dropped), "events_dropped",
                         (unsigned long long)atomic_load(&svc->event_ring.dropped), "replies_dropped",
                         (unsigned long long)atomic_load(&svc->reply_ring.dropped), "commands_dropped",
                         (unsigned long long)atomic_load(&svc->cmd_ring.dropped), "m", svc->sim.ctrl.model.m,
                         "last_motion_id", (long long)last_id, "last_motion_outcome", cspr_outcome_name(last_outcome),
                         "last_motion_t", last_t);
}

/* svc_wake_seq(cap) -> int: the loop's wake-up sequence now (read it before draining the rings). */
PyObject *cspr_py_svc_wake_seq(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    return PyLong_FromUnsignedLong(cspr_service_wake_seq(svc));
}

/* svc_wait(cap, seen, timeout_s) -> int: block, the GIL released, until the loop pushes a reply, an event or
 * telemetry after the sequence `seen` (at once if it already did), svc_stop, or timeout_s [s]; returns the sequence
 * now (== seen: timed out). */
PyObject *cspr_py_svc_wait(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    unsigned long seen;
    double timeout_s;
    if (!PyArg_ParseTuple(args, "Okd", &cap, &seen, &timeout_s)) return NULL;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    if (!(timeout_s >= 0.0) || timeout_s > 3600.0) {
        PyErr_SetString(PyExc_ValueError, "svc_wait: timeout_s in [0, 3600] s");
        return NULL;
    }
    uint32_t now;
    Py_BEGIN_ALLOW_THREADS;
    now = cspr_service_wait(svc, (uint32_t)seen, (int64_t)(timeout_s * 1e9));
    Py_END_ALLOW_THREADS;
    return PyLong_FromUnsignedLong(now);
}

PyObject *cspr_py_svc_held_pose(PyObject *self, PyObject *cap)
{
    (void)self;
    cspr_robot_service *svc = svc_of(cap);
    if (!svc) return NULL;
    double x[6];
    cspr_service_held_pose(svc, x);
    return Py_BuildValue("[dddddd]", x[0], x[1], x[2], x[3], x[4], x[5]);
}

PyObject *cspr_py_svc_names(PyObject *self, PyObject *noargs)
{
    (void)self;
    (void)noargs;
    PyObject *modes = PyList_New(CSPR_MODE_COUNT), *cmds = PyList_New(CSPR_CMD_COUNT - 1), *valid = PyDict_New();
    for (int i = 0; i < CSPR_MODE_COUNT; ++i) PyList_SET_ITEM(modes, i, PyUnicode_FromString(cspr_mode_name(i)));
    for (int i = 1; i < CSPR_CMD_COUNT; ++i) PyList_SET_ITEM(cmds, i - 1, PyUnicode_FromString(cspr_command_name(i)));
    for (int mode = 0; mode < CSPR_MODE_COUNT; ++mode) {
        PyObject *list = PyList_New(0);
        for (int v = 1; v < CSPR_CMD_COUNT; ++v)
            if (cspr_service_command_valid(mode, v)) {
                PyObject *name = PyUnicode_FromString(cspr_command_name(v));
                PyList_Append(list, name);
                Py_DECREF(name);
            }
        PyDict_SetItemString(valid, cspr_mode_name(mode), list);
        Py_DECREF(list);
    }
    return Py_BuildValue("{s:N,s:N,s:N}", "modes", modes, "commands", cmds, "valid", valid);
}

/* A tuple of names[0 .. n-1] from one of the C tables. */
static PyObject *name_tuple(const char *(*name)(int), int first, int n)
{
    PyObject *t = PyTuple_New(n - first);
    if (!t) return NULL;
    for (int i = first; i < n; ++i) {
        PyObject *s = PyUnicode_FromString(name(i));
        if (!s) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i - first, s);
    }
    return t;
}

/* names() -> {modes, commands, faults, stop_reasons, event_kinds, td_methods, statuses, drive_faults, outcomes}:
 * the C core's own name tables (enum / bit / code order), so that adding a verb touches the C table only. */
PyObject *cspr_py_names(PyObject *self, PyObject *noargs)
{
    (void)self;
    (void)noargs;
    return Py_BuildValue("{s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:N}", "modes", name_tuple(cspr_mode_name, 0, CSPR_MODE_COUNT),
                         "commands", name_tuple(cspr_command_name, 1, CSPR_CMD_COUNT), "faults",
                         name_tuple(cspr_ctrl_fault_name, 0, CSPR_CTRL_FAULT_COUNT), "stop_reasons",
                         name_tuple(cspr_stop_reason_name, 0, CSPR_STOP_COUNT), "event_kinds",
                         name_tuple(cspr_event_name, 1, CSPR_EVENT_COUNT), "td_methods",
                         name_tuple(cspr_td_method_name, 0, CSPR_TD_METHOD_COUNT), "statuses",
                         name_tuple(cspr_status_name, 0, CSPR_STATUS_COUNT), "drive_faults",
                         name_tuple(cspr_drive_fault_name, 0, CSPR_DRIVE_FAULT_COUNT), "outcomes",
                         name_tuple(cspr_outcome_name, 0, CSPR_OUTCOME_COUNT));
}
