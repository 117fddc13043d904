/* Private: the controller's scalar inverse kinematics, the reference its two-cables-a-vector loop (m = 8) is tested
 * against bit for bit (backend/core/tests/test_control.c). */
#ifndef CSPR_CONTROLLER_INTERNAL_H
#define CSPR_CONTROLLER_INTERNAL_H

#include "cspr/robot_model.h"
#include "cspr/status.h"

/* cspr_inverse_kinematics_joint, one cable at a time (what it does for m != 8). */
cspr_status cspr_inverse_kinematics_joint_scalar(const cspr_robot_model *md, const double x[6], const double xd[6],
                                                 const double xdd[6], double q[], double qd[], double qdd[],
                                                 double W[]);

#endif
