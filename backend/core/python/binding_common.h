/* Private to the binding: parsers of the Python-side dicts shared by the simulation and service bindings. */
#ifndef CSPR_BINDING_COMMON_H
#define CSPR_BINDING_COMMON_H

#include <Python.h>

#include "cspr/sim.h"

int cspr_py_dict_double(PyObject *d, const char *key, double *out);
int cspr_py_parse_model(PyObject *d, cspr_robot_model *md);
int cspr_py_parse_ctrl(PyObject *d, cspr_controller_config *c);
int cspr_py_parse_waypoints(PyObject *owp, double wp[][6]);
int cspr_py_parse_limits(PyObject *olim, cspr_traj_limits *lim);
int cspr_py_parse_sim_config(PyObject *osc, cspr_sim_config *sc);

#endif
