/* cspr._core simulation binding: build a cspr_sim from Python dicts, run it with the GIL released. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>
#include <string.h>

#include "cspr/rt_loop.h"
#include "cspr/sim.h"
#include "binding_common.h"

#define CAPSULE_NAME "cspr._core.sim"

int cspr_py_dict_double(PyObject *d, const char *key, double *out)
{
    PyObject *v = PyDict_GetItemString(d, key);
    if (!v) {
        PyErr_Format(PyExc_KeyError, "missing key '%s'", key);
        return -1;
    }
    *out = PyFloat_AsDouble(v);
    if (*out == -1.0 && PyErr_Occurred()) return -1;
    return 0;
}

static int dict_int(PyObject *d, const char *key, int *out)
{
    double v;
    if (cspr_py_dict_double(d, key, &v) < 0) return -1;
    *out = (int)v;
    return 0;
}

/* a sequence of n floats (n = -1: any length up to cap; the length goes to *n_out) */
static int dict_array(PyObject *d, const char *key, double *out, Py_ssize_t n)
{
    PyObject *v = PyDict_GetItemString(d, key);
    if (!v) {
        PyErr_Format(PyExc_KeyError, "missing key '%s'", key);
        return -1;
    }
    PyObject *seq = PySequence_Fast(v, "expected a sequence");
    if (!seq) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "'%s': expected %zd values, got %zd", key, n, PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

int cspr_py_parse_model(PyObject *d, cspr_robot_model *md)
{
    memset(md, 0, sizeof *md);
    if (!PyDict_Check(d)) {
        PyErr_SetString(PyExc_TypeError, "model: expected a dict");
        return -1;
    }
    if (dict_int(d, "m", &md->m) < 0) return -1;
    if (md->m < 6 || md->m > CSPR_MAX_CABLES) {
        PyErr_Format(PyExc_ValueError, "model: m = %d outside [6, %d]", md->m, CSPR_MAX_CABLES);
        return -1;
    }
    const Py_ssize_t m = md->m;
    if (dict_array(d, "a", &md->a[0][0], 3 * m) < 0 || dict_array(d, "b", &md->b[0][0], 3 * m) < 0 ||
        cspr_py_dict_double(d, "mass", &md->mass) < 0 || dict_array(d, "com", md->com, 3) < 0 ||
        dict_array(d, "inertia_com", md->inertia_com, 9) < 0 || dict_array(d, "gravity", md->gravity, 3) < 0 ||
        dict_array(d, "t_min", md->t_min, m) < 0 || dict_array(d, "t_max", md->t_max, m) < 0 ||
        dict_array(d, "r", md->r, m) < 0 || dict_array(d, "l0", md->l0, m) < 0 ||
        dict_array(d, "motor_inertia", md->motor_inertia, m) < 0 || dict_array(d, "viscous", md->viscous, m) < 0 ||
        dict_array(d, "dry", md->dry, m) < 0 || dict_array(d, "torque_max", md->torque_max, m) < 0 ||
        cspr_py_dict_double(d, "cable_EA", &md->cable_EA) < 0 ||
        cspr_py_dict_double(d, "cable_damping_ratio", &md->cable_damping_ratio) < 0 ||
        cspr_py_dict_double(d, "encoder_counts_per_rev", &md->encoder_counts_per_rev) < 0)
        return -1;
    return 0;
}

int cspr_py_parse_ctrl(PyObject *d, cspr_controller_config *c)
{
    cspr_controller_default_config(c);
    if (!PyDict_Check(d)) {
        PyErr_SetString(PyExc_TypeError, "controller config: expected a dict");
        return -1;
    }
    if (dict_array(d, "kp", c->kp, 6) < 0 || dict_array(d, "ki", c->ki, 6) < 0 || dict_array(d, "kd", c->kd, 6) < 0 ||
        dict_array(d, "integral_limit", c->integral_limit, 6) < 0 ||
        cspr_py_dict_double(d, "derivative_cutoff_hz", &c->derivative_cutoff_hz) < 0 ||
        cspr_py_dict_double(d, "friction_epsilon", &c->friction_epsilon) < 0 || dict_int(d, "inertia_ff", &c->inertia_ff) < 0 ||
        dict_int(d, "viscous_ff", &c->viscous_ff) < 0 || dict_int(d, "dry_friction_ff", &c->dry_friction_ff) < 0 ||
        dict_int(d, "elasticity_ff", &c->elasticity_ff) < 0 ||
        cspr_py_dict_double(d, "stretch_cutoff_hz", &c->stretch_cutoff_hz) < 0 ||
        cspr_py_dict_double(d, "friction_error_gain", &c->friction_error_gain) < 0 ||
        cspr_py_dict_double(d, "motor_side_limit", &c->motor_side_limit) < 0)
        return -1;
    return 0;
}

int cspr_py_parse_pose(PyObject *o, double out[6], const char *name)
{
    PyObject *seq = PySequence_Fast(o, "expected 6 numbers");
    if (!seq) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != 6) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "%s: expected 6 numbers", name);
        return -1;
    }
    for (int j = 0; j < 6; ++j) out[j] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, j));
    Py_DECREF(seq);
    return PyErr_Occurred() ? -1 : 0;
}

int cspr_py_parse_waypoints(PyObject *owp, double wp[][6])
{
    PyObject *seq = PySequence_Fast(owp, "waypoints: expected a sequence of poses");
    if (!seq) return -1;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n < 1 || n > CSPR_MAX_WAYPOINTS) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "waypoints: %zd given, between 1 and %d allowed", n, CSPR_MAX_WAYPOINTS);
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; ++k) {
        PyObject *row = PySequence_Fast(PySequence_Fast_GET_ITEM(seq, k), "waypoint: expected 6 numbers");
        if (!row || PySequence_Fast_GET_SIZE(row) != 6) {
            Py_XDECREF(row);
            Py_DECREF(seq);
            if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "waypoint %zd: expected 6 numbers", k);
            return -1;
        }
        for (int j = 0; j < 6; ++j) wp[k][j] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(row, j));
        Py_DECREF(row);
        if (PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return (int)n;
}

int cspr_py_parse_limits(PyObject *olim, cspr_traj_limits *lim)
{
    if (!PyDict_Check(olim)) {
        PyErr_SetString(PyExc_TypeError, "limits: expected a dict");
        return -1;
    }
    if (cspr_py_dict_double(olim, "v_max_lin", &lim->v_max_lin) < 0 ||
        cspr_py_dict_double(olim, "a_max_lin", &lim->a_max_lin) < 0 ||
        cspr_py_dict_double(olim, "v_max_ang", &lim->v_max_ang) < 0 ||
        cspr_py_dict_double(olim, "a_max_ang", &lim->a_max_ang) < 0 || cspr_py_dict_double(olim, "dwell_s", &lim->dwell_s) < 0)
        return -1;
    return 0;
}

int cspr_py_parse_sim_config(PyObject *osc, cspr_sim_config *sc)
{
    cspr_sim_default_config(sc);
    if (!PyDict_Check(osc)) {
        PyErr_SetString(PyExc_TypeError, "sim config: expected a dict");
        return -1;
    }
    if (cspr_py_dict_double(osc, "dt", &sc->dt) < 0 || dict_int(osc, "n_substeps", &sc->n_substeps) < 0 ||
        cspr_py_dict_double(osc, "stop_time_s", &sc->stop_time_s) < 0 ||
        cspr_py_dict_double(osc, "max_position_error_m", &sc->max_position_error_m) < 0)
        return -1;
    /* optional (default 1): estimate the model's static wrench bias from measured tensions at each start */
    if (PyDict_GetItemString(osc, "estimate_bias") && dict_int(osc, "estimate_bias", &sc->estimate_bias) < 0) return -1;
    /* optional: the tracking governor (defaults of cspr_sim_default_config) */
    if ((PyDict_GetItemString(osc, "governor_start_m") &&
         cspr_py_dict_double(osc, "governor_start_m", &sc->governor_start_m) < 0) ||
        (PyDict_GetItemString(osc, "governor_full_m") &&
         cspr_py_dict_double(osc, "governor_full_m", &sc->governor_full_m) < 0) ||
        (PyDict_GetItemString(osc, "governor_min_rate") &&
         cspr_py_dict_double(osc, "governor_min_rate", &sc->governor_min_rate) < 0))
        return -1;
    return 0;
}

static void sim_free(PyObject *cap)
{
    void *p = PyCapsule_GetPointer(cap, CAPSULE_NAME);
    Py_XDECREF((PyObject *)PyCapsule_GetContext(cap)); /* an attached drive ring (sim_attach_drives), kept alive */
    free(p);
}

static cspr_sim *sim_of(PyObject *cap) { return (cspr_sim *)PyCapsule_GetPointer(cap, CAPSULE_NAME); }

/* sim_new(ctrl_model, ctrl_cfg, plant_model, sim_cfg, waypoints (list of 6-lists), limits) -> (status, capsule|None) */
PyObject *cspr_py_sim_new(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ocm, *occ, *opm, *osc, *owp, *olim;
    if (!PyArg_ParseTuple(args, "OOOOOO", &ocm, &occ, &opm, &osc, &owp, &olim)) return NULL;
    cspr_robot_model cm, pm;
    cspr_controller_config cc;
    cspr_sim_config sc;
    cspr_traj_limits lim;
    if (cspr_py_parse_model(ocm, &cm) < 0 || cspr_py_parse_ctrl(occ, &cc) < 0 || cspr_py_parse_model(opm, &pm) < 0) return NULL;
    if (cspr_py_parse_sim_config(osc, &sc) < 0 || cspr_py_parse_limits(olim, &lim) < 0) return NULL;
    double wp[CSPR_MAX_WAYPOINTS][6];
    int n = cspr_py_parse_waypoints(owp, wp);
    if (n < 0) return NULL;
    cspr_trajectory tr;
    cspr_status st = cspr_trajectory_plan(&tr, (const double(*)[6])wp, (int)n, &lim);
    if (st != CSPR_OK) return Py_BuildValue("iO", (int)st, Py_None);
    cspr_sim *s = malloc(sizeof *s); /* allocation at init only */
    if (!s) return PyErr_NoMemory();
    st = cspr_sim_init(s, &cm, &cc, &pm, &sc, &tr);
    if (st != CSPR_OK) {
        free(s);
        return Py_BuildValue("iO", (int)st, Py_None);
    }
    PyObject *cap = PyCapsule_New(s, CAPSULE_NAME, sim_free);
    if (!cap) {
        free(s);
        return NULL;
    }
    PyObject *res = Py_BuildValue("iN", 0, cap);
    return res;
}

PyObject *cspr_py_sim_command(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    const char *verb;
    if (!PyArg_ParseTuple(args, "Os", &cap, &verb)) return NULL;
    cspr_sim *s = sim_of(cap);
    if (!s) return NULL;
    if (strcmp(verb, "start") == 0) cspr_sim_start(s);
    else if (strcmp(verb, "pause") == 0) cspr_sim_pause(s);
    else if (strcmp(verb, "resume") == 0) cspr_sim_resume(s);
    else {
        PyErr_Format(PyExc_ValueError, "unknown sim command '%s'", verb);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* sim_run(cap, n, hold_ticks, log_every, log_out (rows x SAMPLE_DOUBLES float64), tick_ns_out (n int64) | None)
 *   -> (ticks_run, rows_logged) */
PyObject *cspr_py_sim_run(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *olog, *ons;
    long long n, hold;
    int every;
    if (!PyArg_ParseTuple(args, "OLLiOO", &cap, &n, &hold, &every, &olog, &ons)) return NULL;
    cspr_sim *s = sim_of(cap);
    if (!s) return NULL;
    if (n < 0 || hold < 0 || every < 1) {
        PyErr_SetString(PyExc_ValueError, "sim_run: n >= 0, hold_ticks >= 0, log_every >= 1");
        return NULL;
    }
    Py_buffer lb, nb;
    if (PyObject_GetBuffer(olog, &lb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    int have_ns = ons != Py_None;
    if (have_ns && PyObject_GetBuffer(ons, &nb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&lb);
        return NULL;
    }
    if (have_ns && nb.len < (Py_ssize_t)(n * (long long)sizeof(int64_t))) {
        PyBuffer_Release(&lb);
        PyBuffer_Release(&nb);
        PyErr_SetString(PyExc_ValueError, "sim_run: tick_ns_out too small");
        return NULL;
    }
    const int64_t cap_rows = lb.len / (Py_ssize_t)(sizeof(double) * CSPR_SIM_SAMPLE_DOUBLES);
    int64_t ran, logged = 0;
    Py_BEGIN_ALLOW_THREADS;
    ran = cspr_sim_run(s, n, hold, every, lb.buf, cap_rows, &logged, have_ns ? nb.buf : NULL);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&lb);
    if (have_ns) PyBuffer_Release(&nb);
    return Py_BuildValue("LL", (long long)ran, (long long)logged);
}

PyObject *cspr_py_sim_state(PyObject *self, PyObject *arg)
{
    (void)self;
    cspr_sim *s = sim_of(arg);
    if (!s) return NULL;
    cspr_drive_report rep;
    s->io.report(s->io.ctx, &rep);
    const cspr_sim_stats *k = &s->stats;
    return Py_BuildValue("{s:d,s:d,s:i,s:i,s:L,s:L,s:i,s:i,s:d,s:L,s:{s:L,s:L,s:d,s:d,s:d,s:d,s:d,s:d,s:d,s:L,s:L,s:L,s:L}}",
                         "t", s->t, "sigma", s->sigma, "phase", s->phase, "stop_reasons", s->sup.stop_reasons,
                         "td_failures", (long long)s->sup.td_failures, "torque_limit_ticks",
                         (long long)s->sup.torque_limit_ticks, "slack_events", (int)rep.slack_events, "finished",
                         cspr_sim_finished(s), "duration", cspr_trajectory_duration(&s->traj), "tick",
                         (long long)s->tick, "stats", "ticks", (long long)k->ticks, "err_ticks",
                         (long long)k->err_ticks, "err_pos_max", k->err_pos_max, "err_pos_sq_sum", k->err_pos_sq_sum,
                         "err_ori_max", k->err_ori_max, "max_tension_step", k->max_tension_step, "min_margin_tmin",
                         k->min_margin_tmin, "min_margin_tmax", k->min_margin_tmax, "min_sim_tension",
                         k->min_sim_tension, "slack_ticks", (long long)k->slack_ticks, "pid_scaled_ticks",
                         (long long)k->pid_scaled_ticks, "governor_ticks", (long long)k->governor_ticks,
                         "motor_side_ticks", (long long)k->motor_side_ticks);
}

PyObject *cspr_py_sim_fields(PyObject *self, PyObject *noargs)
{
    (void)self;
    (void)noargs;
    PyObject *list = PyList_New(0);
    const char *name;
    int off, len;
    for (int i = 0; cspr_sim_sample_field(i, &name, &off, &len); ++i) {
        PyObject *t = Py_BuildValue("(sii)", name, off, len);
        if (!t || PyList_Append(list, t) < 0) {
            Py_XDECREF(t);
            Py_DECREF(list);
            return NULL;
        }
        Py_DECREF(t);
    }
    return list;
}

/* rt_run(cap, rate_hz, n_ticks, fifo_priority, cpu, lock_memory, log_every, log_out, period_ns_out, ctrl_ns_out,
 *        tick_ns_out) -> dict of loop statistics and messages
 * ctrl_ns_out: the controller's own time per tick [ns]; tick_ns_out: the whole tick in the loop (controller, plant,
 * drive I/O, supervisor, logging) [ns]. */
PyObject *cspr_py_rt_run(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap, *olog, *oper, *octl, *otick;
    double rate;
    long long n;
    int prio, cpu, lock, every;
    if (!PyArg_ParseTuple(args, "OdLiiiiOOOO", &cap, &rate, &n, &prio, &cpu, &lock, &every, &olog, &oper, &octl,
                          &otick))
        return NULL;
    cspr_sim *s = sim_of(cap);
    if (!s) return NULL;
    Py_buffer lb, pb, cb, tb;
    if (PyObject_GetBuffer(olog, &lb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    if (PyObject_GetBuffer(oper, &pb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&lb);
        return NULL;
    }
    if (PyObject_GetBuffer(octl, &cb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&lb);
        PyBuffer_Release(&pb);
        return NULL;
    }
    if (PyObject_GetBuffer(otick, &tb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&lb);
        PyBuffer_Release(&pb);
        PyBuffer_Release(&cb);
        return NULL;
    }
    if (n < 1 || every < 1 || pb.len < (Py_ssize_t)(n * 8) || cb.len < (Py_ssize_t)(n * 8) ||
        tb.len < (Py_ssize_t)(n * 8)) {
        PyBuffer_Release(&lb);
        PyBuffer_Release(&pb);
        PyBuffer_Release(&cb);
        PyBuffer_Release(&tb);
        PyErr_SetString(PyExc_ValueError, "rt_run: n >= 1, log_every >= 1, timing buffers of n int64");
        return NULL;
    }
    cspr_rt_config rc = {.rate_hz = rate, .fifo_priority = prio, .cpu = cpu, .lock_memory = lock};
    cspr_rt_report rep;
    const int64_t cap_rows = lb.len / (Py_ssize_t)(sizeof(double) * CSPR_SIM_SAMPLE_DOUBLES);
    cspr_status st;
    Py_BEGIN_ALLOW_THREADS;
    st = cspr_rt_run_sim(s, &rc, n, every, lb.buf, cap_rows, pb.buf, tb.buf, cb.buf, &rep);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&lb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&tb);
    return Py_BuildValue("{s:i,s:L,s:L,s:L,s:L,s:s,s:s,s:s,s:i,s:i,s:i}", "status", (int)st, "ticks",
                         (long long)rep.ticks, "overruns", (long long)rep.overruns, "skipped",
                         (long long)rep.skipped, "logged", (long long)rep.logged,
                         "fifo", rep.fifo_message, "mlock", rep.mlock_message, "affinity", rep.affinity_message,
                         "fifo_ok", rep.fifo_ok, "mlock_ok", rep.mlock_ok, "affinity_ok", rep.affinity_ok);
}
