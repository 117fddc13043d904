/* Parameters of one cable robot as the controller and the plant simulator use them (filled once at init from the
 * robot config; fixed size, no allocation). The controller's copy is its model; the plant's copy is the "true"
 * robot, so that both may differ (payload, mass, friction, geometry error) to measure robustness. */
#ifndef CSPR_ROBOT_MODEL_H
#define CSPR_ROBOT_MODEL_H

#include "cspr/limits.h"
#include "cspr/status.h"

typedef struct {
    int m;                                   /* number of cables */
    double a[CSPR_MAX_CABLES][3];            /* frame exit points, base frame [m] */
    double b[CSPR_MAX_CABLES][3];            /* platform attachment points, platform frame [m] */
    double mass;                             /* platform + payload mass [kg] */
    double com[3];                           /* centre of mass in the platform frame [m] */
    double inertia_com[9];                   /* inertia about the COM, platform axes, row-major [kg m^2] */
    double gravity[3];                       /* gravity vector, base frame [m/s^2] */
    double t_min[CSPR_MAX_CABLES];           /* tension bounds [N] */
    double t_max[CSPR_MAX_CABLES];
    /* winches, motor side (eq. (16)-(17), (20)): l_i = l0_i - r_i q_i, q_i the motor angle, positive winding in */
    double r[CSPR_MAX_CABLES];               /* cable length per motor angle [m/rad] (CoGiRo 0.0225) */
    double l0[CSPR_MAX_CABLES];              /* cable length at q = 0 [m] */
    double motor_inertia[CSPR_MAX_CABLES];   /* I_m: motor + belt + drum seen at the motor [kg m^2] */
    double viscous[CSPR_MAX_CABLES];         /* F_v [N m s/rad] at the motor */
    double dry[CSPR_MAX_CABLES];             /* F_s [N m] at the motor */
    double torque_max[CSPR_MAX_CABLES];      /* motor torque limit [N m] */
    /* cables (plant only) */
    double cable_EA;                         /* axial stiffness E A [N] */
    double cable_damping_ratio;              /* axial damping as a fraction of critical for the cable alone [-] */
    double encoder_counts_per_rev;           /* motor encoder resolution [counts/rev]; 0 = ideal */
} cspr_robot_model;

/* Check sizes, finiteness and signs. CSPR_INVALID_INPUT with no partial use. */
cspr_status cspr_robot_model_check(const cspr_robot_model *model);

#endif
