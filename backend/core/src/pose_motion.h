/* Private: what the inverse kinematics and the inverse dynamics of one desired pose share, so that the controller
 * evaluates the pose's trigonometry once a tick (three sincos instead of eight). */
#ifndef CSPR_POSE_MOTION_H
#define CSPR_POSE_MOTION_H

#include "cspr/robot_model.h"
#include "cspr/status.h"

typedef struct {
    double R[9];     /* R = Rx(phi) Ry(theta) Rz(psi) */
    double omega[3]; /* angular velocity in the base frame, eq. (19) [rad/s] */
    double alpha[3]; /* angular acceleration, eq. (20) [rad/s^2] */
} cspr_pose_motion;

/* R, omega and alpha of the pose x with Euler rates xd[3..5] and their derivatives xdd[3..5] (finite inputs). */
void cspr_pose_motion_eval(const double x[6], const double xd[6], const double xdd[6], cspr_pose_motion *pm);

/* cspr_inverse_dynamics on an evaluated pose (its inputs already checked finite by the caller): the same numbers. */
void cspr_inverse_dynamics_pm(const cspr_robot_model *model, const cspr_pose_motion *pm, const double xdd[6],
                              double f[6]);

#endif
