/* Inverse kinematics and the wrench matrix of a cable robot (point-exit model, eq. (1) of the paper).
 *
 * Conventions: pose = [x, y, z, phi, theta, psi] in [m] and [rad], XYZ Euler angles, R = Rx(phi) Ry(theta) Rz(psi).
 * a_i: frame exit point in the base frame [m]; b_i: platform attachment point in the platform frame [m].
 * Cable vector l_i = a_i - (p + R b_i), length L_i = |l_i|, unit vector u_i = l_i / L_i (platform -> frame).
 * W (6 x m, row-major) has columns [u_i ; (R b_i) x u_i]: W t is the wrench the cables apply to the platform,
 * moments about the platform reference point p. All functions are real-time safe (no allocation, no I/O).
 */
#ifndef CSPR_KINEMATICS_H
#define CSPR_KINEMATICS_H

#include "cspr/limits.h"
#include "cspr/status.h"

/* R = Rx(phi) Ry(theta) Rz(psi), row-major 3 x 3. */
void cspr_rotation_xyz(double phi, double theta, double psi, double R[9]);

/* Cable lengths L (m,) [m]. CSPR_INVALID_INPUT on non-finite input or m out of [1, 16]. */
cspr_status cspr_cable_lengths(const double *a, const double *b, int m, const double pose[6], double *lengths);

/* Wrench matrix W (6 x m, row-major) and, if lengths != NULL, the cable lengths [m].
 * CSPR_DEGENERATE_GEOMETRY if a cable has (near) zero length. */
cspr_status cspr_wrench_matrix(const double *a, const double *b, int m, const double pose[6], double *W, double *lengths);

/* The wrench the cables must apply to hold the platform in static equilibrium: f = -w_g with
 * w_g = [mass g ; (R c) x mass g], c the centre of mass in the platform frame [m], g the gravity vector [m/s^2]. */
cspr_status cspr_static_wrench(double mass, const double com[3], const double pose[6], const double gravity[3], double f[6]);

#endif
