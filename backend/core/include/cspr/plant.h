/* Simulated cable robot ("plant"): a rigid 6-DOF platform on elastic, unilateral cables wound on winch drums that
 * the motor torques drive through the true inertia and friction; encoders quantise the motor angles.
 *
 * Model (documented in docs/control.md):
 *  - platform: rigid body, state at its centre of mass (position, velocity, unit quaternion, angular velocity in
 *    the base frame), gravity;
 *  - cable i: spring-damper between drum and platform, unstretched length l_u = l0 - r q, stiffness k = EA / l_u,
 *    damping c = 2 zeta sqrt(k M / m); tension t = max(0, k (l - l_u) + c (l_dot - l_u_dot)) (slack: zero, never
 *    pushing);
 *  - winch i: I_m q'' = Gamma - r t - F_v q' - F_s sgn(q'), with Coulomb friction integrated implicitly (stiction
 *    when |Gamma - r t| <= F_s at rest), so the friction model is exact and stable at any step;
 *  - integrator: semi-implicit (symplectic) Euler with n_substeps per control tick (default 4 at 2 kHz, 8 kHz).
 * Real-time safe after init: no allocation. */
#ifndef CSPR_PLANT_H
#define CSPR_PLANT_H

#include "cspr/robot_model.h"

typedef struct {
    cspr_robot_model model;          /* the true robot: fixed after init but for its mass (a payload ramps it) */
    int n_substeps;                  /* integration steps per tick */
    /* platform state (base frame) */
    double pc[3];                    /* COM position [m] */
    double vc[3];                    /* COM velocity [m/s] */
    double quat[4];                  /* orientation, unit quaternion (w, x, y, z) */
    double omega[3];                 /* angular velocity [rad/s] */
    /* winch state */
    double q[CSPR_MAX_CABLES];       /* motor angles [rad] */
    double qd[CSPR_MAX_CABLES];      /* motor speeds [rad/s] */
    /* outputs of the last substep */
    double tension[CSPR_MAX_CABLES]; /* cable tensions [N] */
    double length[CSPR_MAX_CABLES];  /* geometric cable lengths [m] */
    int slack_mask;                  /* bit i: cable i slack at the last substep */
    int slack_events;                /* substeps with at least one slack cable since init */
    int brake;                       /* 1: winch brakes engaged (e-stop): motor angles held, torques ignored */
    double geo_a[3][CSPR_MAX_CABLES], geo_b[3][CSPR_MAX_CABLES]; /* model.a, model.b by coordinate [m] (init):
                                                                  * the m = 8 substep loads two cables a vector */
    int scalar_cables;               /* 1: the cable loop one cable at a time (the vector loop's reference, tests) */
    double inertia_inv_body[9];      /* model.inertia_com^-1 in the platform frame [1/(kg m^2)], from init (a payload
                                      * changes the mass, not this) */
    /* the winch step's per-cable constants for the substep h_cached [s] (recomputed when h changes): the implicit
     * friction step then multiplies instead of dividing twice a cable */
    double h_cached;                      /* [s], 0 before the first step */
    double winch_inv_den[CSPR_MAX_CABLES]; /* 1 / (I_m + h F_v) [1/(kg m^2)] */
    double winch_fr[CSPR_MAX_CABLES];      /* h F_s / (I_m + h F_v) [rad/s] */
} cspr_plant;

/* Place the platform at rest at pose x0 [m, rad] with the winches wound so that the cables hold the static
 * equilibrium tensions t0 [N] (the plant starts in equilibrium, no transient). */
cspr_status cspr_plant_init(cspr_plant *p, const cspr_robot_model *model, const double x0[6], const double t0[],
                            int n_substeps);

/* Advance by dt [s] with motor torques Gamma [N m] (held over the step). CSPR_INVALID_INPUT on non-finite torque;
 * the state is then unchanged. */
cspr_status cspr_plant_step(cspr_plant *p, const double torque[], double dt);

/* Platform pose x [m, rad] (XYZ Euler angles) and velocity (linear [m/s], Euler rates [rad/s]) of the reference
 * point P. */
void cspr_plant_pose(const cspr_plant *p, double x[6], double xd[6]);

/* The same but the Euler angles x[3..5] (left untouched): the position, the rates and R (row-major) instead. */
void cspr_plant_pose_R(const cspr_plant *p, double x[6], double xd[6], double R[9]);

/* Encoder reading of the motor angles [rad], quantised to the model's counts per revolution. */
void cspr_plant_encoders(const cspr_plant *p, double q_meas[]);

#endif
