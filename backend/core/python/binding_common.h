/* Private to the binding: parsers of the Python-side dicts shared by the simulation and service bindings. */
#ifndef CSPR_BINDING_COMMON_H
#define CSPR_BINDING_COMMON_H

#include <Python.h>

#include "cspr/sim.h"

int cspr_py_dict_double(PyObject *d, const char *key, double *out);
int cspr_py_parse_model(PyObject *d, cspr_robot_model *md);
int cspr_py_parse_ctrl(PyObject *d, cspr_controller_config *c);
int cspr_py_parse_waypoints(PyObject *owp, double wp[][6]);
/* A pose: a sequence of 6 numbers [m, rad]; -1 with a ValueError naming `name` otherwise. */
int cspr_py_parse_pose(PyObject *o, double out[6], const char *name);
int cspr_py_parse_limits(PyObject *olim, cspr_traj_limits *lim);
int cspr_py_parse_sim_config(PyObject *osc, cspr_sim_config *sc);

/* cspr._core.CoreError (a ValueError): the one exception type for a core status; set in the module's exec. */
extern PyObject *cspr_py_CoreError;
/* Raise CoreError for status st ("<context>: <message>") with .code, .name, .message; returns NULL. */
PyObject *cspr_py_raise_status(int st, const char *context);

#endif
