/* Drum <-> cable transmission of the winches, eqs. (16)-(17) and the R t term of (20) of the paper: the one place
 * where a motor angle becomes a cable length and a cable tension a motor torque. Used by the controller, the
 * simulated plant and the drive bridge.
 *
 *   l_i  = l0_i - r_i q_i        (16), sign: a positive motor angle winds cable in (shortens it)
 *   r_i  = sqrt(4 pi^2 d_PR^2 + p^2) / (2 pi r_R) [m/rad]  (17): drum pitch radius d_PR [m], thread pitch p [m],
 *          reduction ratio r_R (CoGiRo: d_PR = 0.0675 m, p = 0.005 m, r_R = 3: r = 0.0225 m/rad)
 *   l_i' = -r_i q_i',  l_i'' = -r_i q_i''
 *   Gamma_TD,i = r_i t_i         (the motor torque that balances cable tension t_i [N] at the drum)
 *
 * l0_i is the homing offset: the cable length at q_i = 0 [m], set once by homing (cspr_tx_home). The inline maps are
 * the exact floating-point expressions the controller and the plant have always used (bit-identical results).
 * Real-time safe: no allocation, no I/O. */
#ifndef CSPR_TRANSMISSION_H
#define CSPR_TRANSMISSION_H

#include "cspr/robot_model.h"

/* (16): cable length [m] of cable i at motor angle q [rad]. */
static inline double cspr_tx_length(const cspr_robot_model *md, int i, double q) { return md->l0[i] - md->r[i] * q; }
/* (16) inverted: motor angle [rad] that gives cable i the length L [m]. */
static inline double cspr_tx_angle(const cspr_robot_model *md, int i, double L) { return (md->l0[i] - L) / md->r[i]; }
/* Cable speed [m/s] (or acceleration [m/s^2]) from the motor's [rad/s] (or [rad/s^2]). */
static inline double cspr_tx_length_rate(const cspr_robot_model *md, int i, double qd) { return -md->r[i] * qd; }
/* Motor speed [rad/s] (or acceleration) from the cable's [m/s] (or [m/s^2]). */
static inline double cspr_tx_angle_rate(const cspr_robot_model *md, int i, double Ld) { return -Ld / md->r[i]; }
/* Motor torque [N m] that balances tension t [N] (the R t term of (20)). */
static inline double cspr_tx_torque(const cspr_robot_model *md, int i, double t) { return md->r[i] * t; }
/* Cable tension [N] that a net drum torque tau [N m] balances. */
static inline double cspr_tx_tension(const cspr_robot_model *md, int i, double tau) { return tau / md->r[i]; }

/* (17): r [m/rad] of a threaded drum of pitch radius d_pr [m] and thread pitch [m] behind a reduction ratio
 * (motor turns per drum turn). CSPR_INVALID_INPUT unless all are finite and > 0 (pitch >= 0). */
cspr_status cspr_tx_drum_ratio(double d_pr, double pitch, double reduction, double *r);

/* All m cables: lengths [m] from motor angles [rad], and motor angles from lengths. CSPR_INVALID_INPUT on NULL. */
cspr_status cspr_tx_lengths(const cspr_robot_model *md, const double q[], double L[]);
cspr_status cspr_tx_angles(const cspr_robot_model *md, const double L[], double q[]);

/* Homing: with the motors at angles q [rad] while the cables are known to be L [m] long (the platform at a
 * surveyed pose), set the offsets l0_i = L_i + r_i q_i so that (16) holds there. CSPR_INVALID_INPUT on NULL or a
 * non-finite value (the model is then unchanged). */
cspr_status cspr_tx_home(cspr_robot_model *md, const double q[], const double L[]);

#endif
