/* Platform dynamics, eqs. (18)-(19) of the paper, with the real centre-of-mass offset and inertia of the robot
 * config (not only the CoG-centred form): the wrench the cables must apply for a desired motion, and the
 * Euler-rate map. Real-time safe. */
#ifndef CSPR_DYNAMICS_H
#define CSPR_DYNAMICS_H

#include "cspr/robot_model.h"

/* omega = S(phi, theta) * [phi_dot, theta_dot, psi_dot] (eq. (19)), omega in the base frame [rad/s]. */
void cspr_euler_rate_matrix(double phi, double theta, double S[9]);

/* Base-frame angular velocity [rad/s] and acceleration [rad/s^2] from Euler angles, rates and accelerations. */
void cspr_angular_velocity_acceleration(const double x[6], const double xd[6], const double xdd[6], double omega[3],
                                        double alpha[3]);

/* Inverse dynamics (18): f = D(x) xdd + C(x, xd) xd + g(x), the wrench [F ; tau_P] the cables must apply
 * (force [N] and moment about the platform reference point [N m], base frame), with m the model's mass, c its
 * COM offset and I_G its inertia about the COM. x: pose [m, rad]; xd, xdd: Euler-rate derivatives. */
cspr_status cspr_inverse_dynamics(const cspr_robot_model *model, const double x[6], const double xd[6],
                                  const double xdd[6], double f[6]);

#endif
