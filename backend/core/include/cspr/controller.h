/* Dual-space feedforward controller (Fig. 3, eqs. (21)-(22) of the paper), one call per control tick.
 *
 *   x_d, xd_d, xdd_d --IK--> q_d, qd_d, qdd_d   (+ the elastic stretch t_ff / k, t_ff = TD of the feedforward)
 *   dq = q_d - q_meas  --J+-->  dx (Cartesian error, [m] and a small rotation vector [rad])
 *   f = Kp dx + Ki int(dx) + Kd d(dx)/dt  +  D(x_d) xdd_d + C xd_d + g          (22)
 *   t = centroid TD(W(x_d), f)  (warm-started)            tau_TD = R t
 *   Gamma = I_m qdd_d + F_v qd_d + F_s sgn_eps(qd_d) + tau_TD                    (21)
 *
 * W and J+ are evaluated at the desired pose x_d (motor angles are the only measurement, as on CoGiRo).
 * When the TD finds no admissible tensions for f_ff + f_PID, the controller never commands a pushing cable (policy,
 * in order, within the tick; the integrator is frozen):
 *   1. the largest fraction alpha in [1/256, 1) of the PID wrench with which f_ff + alpha f_PID is feasible (halvings,
 *      then two bisection steps): flag CSPR_CTRL_FAULT_PID_SCALED, a saturation, not a failure (the motion goes on,
 *      counted). The remainder (1 - alpha) f_PID is a correction the cable tensions cannot carry; its minimum-norm
 *      motor torques R W+ (1 - alpha) f_PID are added to the torques outside the TD, scaled down (beta) so that no
 *      motor gets more than motor_side_limit x its dry friction F_s,i. Why: what the PID corrects there is mostly a
 *      motor-side torque (winch dry friction without its feedforward: an unwinding cable then carries F_s / r more
 *      than its commanded tension, which the TD, bounding the commanded tension, cannot give); the cables' tensions
 *      stay the TD's, W t = f_ff + alpha f_PID with t in [t_min, t_max]. The integrator keeps integrating only when
 *      the whole remainder was applied (beta = 1). With the share on, alpha moves by at most 0.01 per tick (the
 *      previous tick's + 0.01 if its polygon leaves the centroid 5 N of room, else the same, else - 0.01, else the
 *      search above), also back to 1 once f_ff + f_PID is feasible again, so that the TD's tensions stay
 *      continuous;
 *   2. else (alpha = 0) the feedforward wrench's tensions, and the integrator bled by 1 % per tick: flags
 *      CSPR_CTRL_FAULT_PID_DROPPED | TD_FAILED;
 *   3. else (f_ff itself infeasible) hold the last admissible tensions: flags CSPR_CTRL_FAULT_TD_HOLD | TD_FAILED;
 * CSPR_CTRL_FAULT_TD_FAILED is what the supervisor turns into a controlled stop.
 * Real-time safe: init copies the configuration; step does no allocation, no I/O. */
#ifndef CSPR_CONTROLLER_H
#define CSPR_CONTROLLER_H

#include <stdint.h>

#include "cspr/robot_model.h"
#include "cspr/tension_distribution.h"

#define CSPR_CTRL_FAULT_TD_FAILED 1       /* TD infeasible for f = f_ff + f_PID */
#define CSPR_CTRL_FAULT_PID_DROPPED 2     /* used f = f_ff only */
#define CSPR_CTRL_FAULT_TD_HOLD 4         /* held the last admissible tensions */
#define CSPR_CTRL_FAULT_TORQUE_LIMIT 8    /* a motor torque was clamped to its limit */
#define CSPR_CTRL_FAULT_KINEMATICS 16     /* IK / W failed at x_d (degenerate geometry, rank) */
#define CSPR_CTRL_FAULT_PID_SCALED 32     /* the TD used f_ff + alpha f_PID, 0 < alpha < 1 (no stop): f_ff + f_PID
                                           * infeasible, or alpha returning to 1 after that */
#define CSPR_CTRL_FAULT_COUNT 6           /* number of fault bits above */

/* Name of fault bit index k (bit 1 << k): "td_failed", "pid_dropped", ...; "unknown" out of range. The one table. */
const char *cspr_ctrl_fault_name(int k);

typedef struct {
    double dt;                    /* control period [s] (0.5 ms at 2 kHz) */
    double kp[6];                 /* Cartesian stiffness: [N/m] x3, [N m/rad] x3 */
    double ki[6];                 /* integral gains: [N/(m s)] x3, [N m/(rad s)] x3 */
    double kd[6];                 /* damping: [N s/m] x3, [N m s/rad] x3 */
    double integral_limit[6];     /* anti-windup clamp on Ki * int(dx): [N] x3, [N m] x3 */
    double derivative_cutoff_hz;  /* first-order low-pass on d(dx)/dt [Hz] */
    double friction_epsilon;      /* speed scale of the smoothed sign in F_s sgn(q') [rad/s] */
    double friction_error_gain;   /* lambda [1/s]: the dry-friction feedforward takes the sign of qd_d + lambda dq
                                   * (a sliding variable), so that at rest it helps the motor break away towards the
                                   * joint error instead of letting the integrator wind up against stiction */
    int inertia_ff;               /* 1: I_m qdd_d */
    int viscous_ff;               /* 1: F_v qd_d */
    int dry_friction_ff;          /* 1: F_s sgn_eps(qd_d) (the paper's key term) */
    int elasticity_ff;            /* 1: wind the cable stretch t_ff / k of the feedforward tensions into q_d */
    double stretch_cutoff_hz;     /* low-pass on the tensions used for the stretch [Hz] */
    double motor_side_limit;      /* [-] the part of the PID wrench the TD cannot balance goes to the motors, W+ of it
                                   * as torque outside the TD, up to this fraction of each winch's dry friction F_s,i
                                   * (0: off, the correction is only scaled) */
} cspr_controller_config;

typedef struct {
    cspr_robot_model model;       /* the controller's model of the robot */
    cspr_controller_config cfg;
    cspr_td_warm_start warm;      /* TD of f = f_ff + f_PID */
    cspr_td_warm_start warm_ff;   /* TD of f_ff alone */
    double t_ff[CSPR_MAX_CABLES]; /* tensions of the feedforward wrench [N] */
    double integral[6];           /* Ki * int(dx) [N, N m] */
    double dx_prev[6];
    double dx_dot[6];             /* filtered d(dx)/dt */
    double t_last[CSPR_MAX_CABLES];/* last admissible tensions [N] */
    double f_bias[6];             /* static wrench the model misses, added to f_ff [N, N m] (estimate_bias) */
    double t_stretch[CSPR_MAX_CABLES]; /* low-passed tensions for the stretch compensation [N] */
    double alpha_prev;            /* the TD's PID fraction of the previous tick (pid_scale; 1 after init, reset) */
    int have_prev;
    int64_t tick;                 /* steps since init */
    /* constants of model and cfg, derived once at init (both are fixed after it but for the model's mass) */
    double inv_r[CSPR_MAX_CABLES];/* 1 / r_i, the transmission's ratio [rad/m] */
    double inv_dt;                /* 1 / dt [1/s] */
    double inv_friction_epsilon;  /* 1 / friction_epsilon [s/rad] */
    double a_stretch, a_deriv;    /* the stretch's and the derivative's first-order filter factors per tick */
    double geo_a[3][CSPR_MAX_CABLES], geo_b[3][CSPR_MAX_CABLES]; /* the model's a_i and b_i by coordinate [m], so
                                                                  * that the IK loads two cables a vector */
} cspr_controller;

typedef struct {
    double x_d[6], xd_d[6], xdd_d[6];     /* desired pose [m, rad], Euler-rate velocity and acceleration */
    double q_meas[CSPR_MAX_CABLES];       /* measured motor angles [rad] */
    int integrate;                        /* 0 freezes the integrator (e.g. while stopping) */
} cspr_controller_input;

typedef struct {
    double torque[CSPR_MAX_CABLES];       /* motor torques Gamma [N m] */
    double tensions[CSPR_MAX_CABLES];     /* commanded tensions t [N] (always in [t_min, t_max]) */
    double f[6];                          /* wrench given to the TD [N, N m] */
    double f_ff[6];                       /* inverse-dynamics feedforward [N, N m] */
    double dx[6];                         /* Cartesian error from J+ dq [m, rad] */
    double q_d[CSPR_MAX_CABLES], qd_d[CSPR_MAX_CABLES], qdd_d[CSPR_MAX_CABLES]; /* [rad, rad/s, rad/s^2] */
    double dq[CSPR_MAX_CABLES];           /* joint error q_d - q_meas [rad] */
    double x_eval[6];                     /* pose at which W was evaluated [m, rad] */
    double R_d[9];                        /* rotation matrix of x_d (row-major), if R_d_valid */
    int R_d_valid;                        /* 1: the step got as far as evaluating x_d */
    int td_status;                        /* status of the first TD call */
    double pid_scale;                     /* fraction of the PID wrench in f (1; < 1 under the failure policy) */
    double motor_side[CSPR_MAX_CABLES];   /* torque of the PID remainder applied outside the TD [N m] (0 unless
                                           * pid_scale < 1 and motor_side_limit > 0); included in torque */
    double motor_side_scale;              /* fraction of the remainder (1 - pid_scale) f_PID applied there [-] */
    int faults;                           /* CSPR_CTRL_FAULT_* bits of this tick */
    int n_vertices;                       /* feasible polygon, in the TD's lambda plane */
    double vertices[CSPR_MAX_VERTICES * 2];
    double centroid[2];
    double tp[CSPR_MAX_CABLES];           /* particular solution t_p = W+ f of that same TD call [N] */
    double nullspace[CSPR_MAX_CABLES * 2];/* its nullspace basis N, m x 2 row-major: t = t_p + N lambda */
    double margin_lambda;                 /* distance of the TD solution to the polygon boundary [N] */
    double margin_tension;                /* min distance of the tensions to their bounds [N] */
    int64_t compute_ns;                   /* this call [ns] */
} cspr_controller_output;

/* Defaults tuned on the simulated CoGiRo (docs/control.md). */
void cspr_controller_default_config(cspr_controller_config *cfg);

/* CSPR_INVALID_INPUT for a bad model, non-finite or negative gains, dt <= 0, ...; CSPR_UNSUPPORTED for a model
 * the controller cannot run (m != 8: its tension distribution needs a degree of redundancy of 2). */
cspr_status cspr_controller_init(cspr_controller *c, const cspr_robot_model *model, const cspr_controller_config *cfg);

/* Forget integrator, filters and warm start (after a stop or a fault reset); seed the held tensions. */
void cspr_controller_reset(cspr_controller *c, const double t_hold[]);

/* Estimate, at rest at pose x [m, rad], the static wrench the model misses (payload or mass error) from the
 * measured tensions t_meas [N]: f_bias = W(x) t_meas - g_model(x), clamped per axis to half the model's weight [N]
 * (and that on a 1 m lever [N m]). From then on f_ff includes it (feedforward, its TD, the stretch); the
 * integrator, which held it so far, restarts from zero; the stretch starts from t_meas. Call at rest only
 * (before a motion starts, after a payload ramp): during motion the tensions carry dynamics and friction.
 * CSPR_INVALID_INPUT for non-finite input or negative tensions. */
cspr_status cspr_controller_estimate_bias(cspr_controller *c, const double x[6], const double t_meas[]);

/* One tick. Returns CSPR_OK, or CSPR_INVALID_INPUT / CSPR_DEGENERATE_GEOMETRY / CSPR_RANK_DEFICIENT when the
 * input or the pose is unusable, in which case out->torque holds the last admissible tensions' torques. */
cspr_status cspr_controller_step(cspr_controller *c, const cspr_controller_input *in, cspr_controller_output *out);

/* Desired joint state from the trajectory (inverse kinematics with derivatives), no elasticity. */
cspr_status cspr_inverse_kinematics_joint(const cspr_robot_model *model, const double x[6], const double xd[6],
                                          const double xdd[6], double q[], double qd[], double qdd[], double W[]);

#endif
