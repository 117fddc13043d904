/* Dual-space feedforward controller, eqs. (21)-(22). See cspr/controller.h. */
#include "cspr/controller.h"

#include <math.h>
#include <string.h>

#include "cspr/dynamics.h"
#include "cspr/kinematics.h"
#include "cspr/transmission.h"
#include "linalg_qr.h"
#include "minmax.h"
#include "interval_clock.h"
#include "pose_motion.h"
#include "simd_v2.h"
#include "controller_internal.h"
#include "td_internal.h"
#include "vec3.h"

/* Names of the CSPR_CTRL_FAULT_* bits, bit order (the bus and the Python side take them from here). */
static const char *const FAULT_NAMES[CSPR_CTRL_FAULT_COUNT] = {"td_failed",    "pid_dropped", "td_hold",
                                                               "torque_limit", "kinematics",  "pid_scaled"};

const char *cspr_ctrl_fault_name(int k) { return (k >= 0 && k < CSPR_CTRL_FAULT_COUNT) ? FAULT_NAMES[k] : "unknown"; }

#define STRETCH_DECIMATION 4 /* ticks between refreshes of the feedforward tensions used for the stretch */
#define CSPR_PID_SCALE_DOWN 8 /* halvings of the PID fraction tried when f_ff + f_PID is infeasible (down to 1/256) */
#define CSPR_PID_SCALE_ITER 2 /* then bisection steps between the first feasible fraction and twice it */
#define CSPR_PID_ALPHA_MARGIN 5.0 /* [N] */
#define CSPR_PID_ALPHA_RATE 0.01 /* largest change of the TD's PID fraction per tick with the motor-side share (0 to 1
                                  * in 50 ms at 2 kHz) */
#define CSPR_PID_BLEED 0.99   /* integrator factor per tick while even 1/256 of the PID is infeasible (time constant
                               * 50 ms at 2 kHz) */

void cspr_controller_default_config(cspr_controller_config *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->dt = 5e-4;
    /* tuned on the simulated CoGiRo over the paper's Table I sequence (docs/control.md): higher stiffness or less
     * damping destabilises the non-collocated loop (motor angles measured through elastic cables) */
    for (int i = 0; i < 3; ++i) {
        cfg->kp[i] = 4.0e4;             /* [N/m]: 1 mm error -> 40 N */
        cfg->ki[i] = 5.0e4;             /* [N/(m s)] */
        cfg->kd[i] = 3.2e3;             /* [N s/m] */
        cfg->integral_limit[i] = 600.0; /* [N] */
        cfg->kp[3 + i] = 2.0e4;         /* [N m/rad] */
        cfg->ki[3 + i] = 2.5e4;         /* [N m/(rad s)] */
        cfg->kd[3 + i] = 1.6e3;         /* [N m s/rad] */
        cfg->integral_limit[3 + i] = 300.0; /* [N m] */
    }
    cfg->derivative_cutoff_hz = 60.0;
    cfg->friction_epsilon = 0.02;
    cfg->stretch_cutoff_hz = 20.0;
    cfg->friction_error_gain = 5.0;
    cfg->motor_side_limit = 1.0;
    cfg->inertia_ff = cfg->viscous_ff = cfg->dry_friction_ff = cfg->elasticity_ff = 1;
}

static int nonneg_finite(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i]) || x[i] < 0.0) return 0;
    return 1;
}

cspr_status cspr_controller_init(cspr_controller *c, const cspr_robot_model *model, const cspr_controller_config *cfg)
{
    if (!c || !model || !cfg) return CSPR_INVALID_INPUT;
    cspr_status st = cspr_robot_model_check(model);
    if (st != CSPR_OK) return st;
    /* the centroid TD the controller runs every tick needs a degree of redundancy of 2: refuse any other robot
     * here rather than accept it and hold t_min forever on an "unsupported" TD status */
    if (model->m != CSPR_DOF + 2) return CSPR_UNSUPPORTED;
    if (!(cfg->dt > 0.0) || !isfinite(cfg->dt) || cfg->dt > 0.1) return CSPR_INVALID_INPUT;
    if (!nonneg_finite(cfg->kp, 6) || !nonneg_finite(cfg->ki, 6) || !nonneg_finite(cfg->kd, 6) ||
        !nonneg_finite(cfg->integral_limit, 6))
        return CSPR_INVALID_INPUT;
    if (!(cfg->derivative_cutoff_hz > 0.0) || !isfinite(cfg->derivative_cutoff_hz) || !(cfg->friction_epsilon > 0.0) ||
        !isfinite(cfg->friction_epsilon) || !(cfg->stretch_cutoff_hz > 0.0) || !isfinite(cfg->stretch_cutoff_hz) ||
        !(cfg->friction_error_gain >= 0.0) || !isfinite(cfg->friction_error_gain) || !(cfg->motor_side_limit >= 0.0) ||
        !(cfg->motor_side_limit <= 10.0))
        return CSPR_INVALID_INPUT;
    cspr_interval_clock_init(); /* the tick's own clock, calibrated once per process (interval_clock.h) */
    memset(c, 0, sizeof *c);
    c->model = *model;
    c->cfg = *cfg;
    /* until cspr_controller_reset seeds them, the held tensions are the (admissible) lower bounds */
    for (int i = 0; i < model->m; ++i) c->t_last[i] = c->t_stretch[i] = c->t_ff[i] = model->t_min[i];
    /* the divisions by constants of the tick, once */
    for (int i = 0; i < model->m; ++i) {
        c->inv_r[i] = 1.0 / model->r[i];
        for (int j = 0; j < 3; ++j) c->geo_a[j][i] = model->a[i][j], c->geo_b[j][i] = model->b[i][j];
    }
    c->inv_dt = 1.0 / cfg->dt;
    c->inv_friction_epsilon = 1.0 / cfg->friction_epsilon;
    c->a_stretch = cfg->dt / (cfg->dt + 1.0 / (2.0 * 3.14159265358979323846 * cfg->stretch_cutoff_hz));
    c->a_deriv = cfg->dt / (cfg->dt + 1.0 / (2.0 * 3.14159265358979323846 * cfg->derivative_cutoff_hz));
    c->alpha_prev = 1.0;
    return CSPR_OK;
}

void cspr_controller_reset(cspr_controller *c, const double t_hold[])
{
    memset(c->integral, 0, sizeof c->integral);
    memset(c->dx_prev, 0, sizeof c->dx_prev);
    memset(c->dx_dot, 0, sizeof c->dx_dot);
    memset(&c->warm, 0, sizeof c->warm);
    memset(&c->warm_ff, 0, sizeof c->warm_ff);
    c->have_prev = 0;
    c->alpha_prev = 1.0;
    if (t_hold)
        for (int i = 0; i < c->model.m; ++i) c->t_last[i] = c->t_stretch[i] = c->t_ff[i] = t_hold[i];
}

cspr_status cspr_controller_estimate_bias(cspr_controller *c, const double x[6], const double t_meas[])
{
    if (!c || !x || !t_meas) return CSPR_INVALID_INPUT;
    const cspr_robot_model *md = &c->model;
    const int m = md->m;
    for (int j = 0; j < 6; ++j)
        if (!isfinite(x[j])) return CSPR_INVALID_INPUT;
    for (int i = 0; i < m; ++i)
        if (!isfinite(t_meas[i]) || t_meas[i] < 0.0) return CSPR_INVALID_INPUT;
    double W[6 * CSPR_MAX_CABLES], f0[6];
    const double zero[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    cspr_status st = cspr_wrench_matrix(&md->a[0][0], &md->b[0][0], m, x, W, NULL);
    if (st != CSPR_OK) return st;
    st = cspr_inverse_dynamics(md, x, zero, zero, f0); /* the model's static wrench at x */
    if (st != CSPR_OK) return st;
    /* a plausible bias: at most half the model's weight [N], and that weight on a 1 m lever [N m]: beyond that the
     * model (payload declared) is wrong, not off, and the clamp keeps a bad reading from commanding it */
    const double weight = md->mass * sqrt(dot3(md->gravity, md->gravity));
    for (int j = 0; j < 6; ++j) {
        double w = 0.0;
        for (int i = 0; i < m; ++i) w += W[j * m + i] * t_meas[i];
        const double lim = 0.5 * weight * 1.0;
        c->f_bias[j] = cspr_dmin(cspr_dmax(w - f0[j], -lim), lim);
        /* the feedforward now holds the measured static wrench; the integrator, which held (part of) it, restarts
         * from zero (at rest, in steady state, the commanded wrench stays the same) */
        c->integral[j] = 0.0;
    }
    /* the motors sit where the measured tensions stretch the cables: the stretch wound into q_d starts there, so the
     * first joint error is the pose error, not a stretch the model did not expect */
    for (int i = 0; i < m; ++i) c->t_stretch[i] = c->t_ff[i] = c->t_last[i] = t_meas[i];
    return CSPR_OK;
}

/* The inverse kinematics on an evaluated pose (R, omega, alpha: shared with the inverse dynamics), one cable at a
 * time: for m != 8, and the reference of the vector loop below. No early exit in the loop (a degenerate cable is
 * flagged and reported after it; its outputs are then not to be used). */
static inline __attribute__((always_inline)) cspr_status ik_joint_m(const cspr_robot_model *md,
                                                                    const cspr_pose_motion *pm, const double x[6],
                                                                    const double xd[6], const double xdd[6],
                                                                    double q[], double qd[], double qdd[], double W[],
                                                                    const double *inv_r_or_null, const int m)
{
    const double *R = pm->R, *omega = pm->omega, *alpha = pm->alpha;
    int degenerate = 0;
    _Pragma("GCC unroll 16")
    for (int i = 0; i < m; ++i) {
        const double *b = md->b[i], *a = md->a[i];
        /* R b_i, the cable vector d = a_i - (p + R b_i) [m] */
        const double rb0 = R[0] * b[0] + R[1] * b[1] + R[2] * b[2];
        const double rb1 = R[3] * b[0] + R[4] * b[1] + R[5] * b[2];
        const double rb2 = R[6] * b[0] + R[7] * b[1] + R[8] * b[2];
        const double d0 = a[0] - (x[0] + rb0), d1 = a[1] - (x[1] + rb1), d2 = a[2] - (x[2] + rb2);
        const double L = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
        degenerate |= !(L > 1e-9);
        /* two reciprocals a cable instead of seven divisions (u, L'' and the three transmission quotients): the
         * divisions sat on the tick's dependency chains; one rounding more per quotient (~1e-16 relative) */
        const double inv_L = 1.0 / L, inv_r = inv_r_or_null ? inv_r_or_null[i] : 1.0 / md->r[i];
        const double u0 = d0 * inv_L, u1 = d1 * inv_L, u2 = d2 * inv_L;
        /* omega x R b, alpha x R b, omega x (omega x R b) */
        const double w0 = omega[1] * rb2 - omega[2] * rb1, w1 = omega[2] * rb0 - omega[0] * rb2,
                     w2 = omega[0] * rb1 - omega[1] * rb0;
        const double t10 = alpha[1] * rb2 - alpha[2] * rb1, t11 = alpha[2] * rb0 - alpha[0] * rb2,
                     t12 = alpha[0] * rb1 - alpha[1] * rb0;
        const double t20 = omega[1] * w2 - omega[2] * w1, t21 = omega[2] * w0 - omega[0] * w2,
                     t22 = omega[0] * w1 - omega[1] * w0;
        /* attachment point velocity [m/s] and acceleration [m/s^2] */
        const double sd0 = xd[0] + w0, sd1 = xd[1] + w1, sd2 = xd[2] + w2;
        const double sdd0 = xdd[0] + t10 + t20, sdd1 = xdd[1] + t11 + t21, sdd2 = xdd[2] + t12 + t22;
        const double us = u0 * sd0 + u1 * sd1 + u2 * sd2;
        const double Ld = -us;
        const double Ldd = ((sd0 * sd0 + sd1 * sd1 + sd2 * sd2) - us * us) * inv_L - (u0 * sdd0 + u1 * sdd1 + u2 * sdd2);
        /* eqs. (16)-(17): q = (l0 - L) / r, q' = -L' / r, q'' = -L'' / r */
        q[i] = (md->l0[i] - L) * inv_r;
        qd[i] = -Ld * inv_r;
        qdd[i] = -Ldd * inv_r;
        /* W's column i: u_i and the moment (R b_i) x u_i about the reference point */
        W[0 * m + i] = u0;
        W[1 * m + i] = u1;
        W[2 * m + i] = u2;
        W[3 * m + i] = rb1 * u2 - rb2 * u1;
        W[4 * m + i] = rb2 * u0 - rb0 * u2;
        W[5 * m + i] = rb0 * u1 - rb1 * u0;
    }
    return degenerate ? CSPR_DEGENERATE_GEOMETRY : CSPR_OK;
}

/* The same for m = 8, two cables a vector (simd_v2.h: each lane the scalar loop's operations in its order, so the
 * results are the scalar loop's bit for bit), on the controller's geometry by coordinate. */
static cspr_status ik_joint_v2_m8(const double geo_a[3][CSPR_MAX_CABLES], const double geo_b[3][CSPR_MAX_CABLES],
                                  const double *l0, const double *inv_r_all, const cspr_pose_motion *pm,
                                  const double x[6], const double xd[6], const double xdd[6], double q[], double qd[],
                                  double qdd[], double W[])
{
    enum { M = CSPR_DOF + 2 };
    const double *R = pm->R, *om = pm->omega, *al = pm->alpha;
    const cspr_v2 R0 = v2_splat(R[0]), R1 = v2_splat(R[1]), R2 = v2_splat(R[2]), R3 = v2_splat(R[3]),
                  R4 = v2_splat(R[4]), R5 = v2_splat(R[5]), R6 = v2_splat(R[6]), R7 = v2_splat(R[7]),
                  R8 = v2_splat(R[8]);
    const cspr_v2 o0 = v2_splat(om[0]), o1 = v2_splat(om[1]), o2 = v2_splat(om[2]);
    const cspr_v2 a0s = v2_splat(al[0]), a1s = v2_splat(al[1]), a2s = v2_splat(al[2]);
    const cspr_v2 x0 = v2_splat(x[0]), x1 = v2_splat(x[1]), x2 = v2_splat(x[2]);
    const cspr_v2 v0 = v2_splat(xd[0]), v1 = v2_splat(xd[1]), v2 = v2_splat(xd[2]);
    const cspr_v2 ac0 = v2_splat(xdd[0]), ac1 = v2_splat(xdd[1]), ac2 = v2_splat(xdd[2]);
    const cspr_v2 one = v2_splat(1.0);
    int degenerate = 0;
    for (int i = 0; i < M; i += 2) {
        const cspr_v2 b0 = v2_load(&geo_b[0][i]), b1 = v2_load(&geo_b[1][i]), b2 = v2_load(&geo_b[2][i]);
        const cspr_v2 rb0 = R0 * b0 + R1 * b1 + R2 * b2;
        const cspr_v2 rb1 = R3 * b0 + R4 * b1 + R5 * b2;
        const cspr_v2 rb2 = R6 * b0 + R7 * b1 + R8 * b2;
        const cspr_v2 d0 = v2_load(&geo_a[0][i]) - (x0 + rb0), d1 = v2_load(&geo_a[1][i]) - (x1 + rb1),
                      d2 = v2_load(&geo_a[2][i]) - (x2 + rb2);
        const cspr_v2 L = v2_sqrt(d0 * d0 + d1 * d1 + d2 * d2);
        degenerate |= !(L[0] > 1e-9) | !(L[1] > 1e-9);
        const cspr_v2 inv_L = one / L, inv_r = v2_load(&inv_r_all[i]);
        const cspr_v2 u0 = d0 * inv_L, u1 = d1 * inv_L, u2 = d2 * inv_L;
        const cspr_v2 w0 = o1 * rb2 - o2 * rb1, w1 = o2 * rb0 - o0 * rb2, w2 = o0 * rb1 - o1 * rb0;
        const cspr_v2 t10 = a1s * rb2 - a2s * rb1, t11 = a2s * rb0 - a0s * rb2, t12 = a0s * rb1 - a1s * rb0;
        const cspr_v2 t20 = o1 * w2 - o2 * w1, t21 = o2 * w0 - o0 * w2, t22 = o0 * w1 - o1 * w0;
        const cspr_v2 sd0 = v0 + w0, sd1 = v1 + w1, sd2 = v2 + w2;
        const cspr_v2 sdd0 = ac0 + t10 + t20, sdd1 = ac1 + t11 + t21, sdd2 = ac2 + t12 + t22;
        const cspr_v2 us = u0 * sd0 + u1 * sd1 + u2 * sd2;
        const cspr_v2 Ld = -us;
        const cspr_v2 Ldd = ((sd0 * sd0 + sd1 * sd1 + sd2 * sd2) - us * us) * inv_L - (u0 * sdd0 + u1 * sdd1 + u2 * sdd2);
        v2_store(&q[i], (v2_load(&l0[i]) - L) * inv_r);
        v2_store(&qd[i], -Ld * inv_r);
        v2_store(&qdd[i], -Ldd * inv_r);
        v2_store(&W[0 * M + i], u0);
        v2_store(&W[1 * M + i], u1);
        v2_store(&W[2 * M + i], u2);
        v2_store(&W[3 * M + i], rb1 * u2 - rb2 * u1);
        v2_store(&W[4 * M + i], rb2 * u0 - rb0 * u2);
        v2_store(&W[5 * M + i], rb0 * u1 - rb1 * u0);
    }
    return degenerate ? CSPR_DEGENERATE_GEOMETRY : CSPR_OK;
}

/* inv_r: 1 / r_i if the caller keeps them (the controller), else NULL. */
static cspr_status ik_joint_pm(const cspr_robot_model *md, const cspr_pose_motion *pm, const double x[6],
                               const double xd[6], const double xdd[6], double q[], double qd[], double qdd[],
                               double W[], const double *inv_r)
{
    double W_scratch[6 * CSPR_MAX_CABLES];
    double *Wo = W ? W : W_scratch;
    return (md->m == CSPR_DOF + 2) ? ik_joint_m(md, pm, x, xd, xdd, q, qd, qdd, Wo, inv_r, CSPR_DOF + 2)
                                   : ik_joint_m(md, pm, x, xd, xdd, q, qd, qdd, Wo, inv_r, md->m);
}

cspr_status cspr_inverse_kinematics_joint(const cspr_robot_model *md, const double x[6], const double xd[6],
                                          const double xdd[6], double q[], double qd[], double qdd[], double W[])
{
    cspr_pose_motion pm;
    cspr_pose_motion_eval(x, xd, xdd, &pm);
    if (md->m != CSPR_DOF + 2) return ik_joint_pm(md, &pm, x, xd, xdd, q, qd, qdd, W, NULL);
    /* m = 8: the controller's vector loop on the geometry by coordinate (the same numbers as the scalar loop) */
    double geo_a[3][CSPR_MAX_CABLES], geo_b[3][CSPR_MAX_CABLES], inv_r[CSPR_MAX_CABLES], W_scratch[6 * CSPR_MAX_CABLES];
    for (int i = 0; i < CSPR_DOF + 2; ++i) {
        inv_r[i] = 1.0 / md->r[i];
        for (int j = 0; j < 3; ++j) geo_a[j][i] = md->a[i][j], geo_b[j][i] = md->b[i][j];
    }
    return ik_joint_v2_m8(geo_a, geo_b, md->l0, inv_r, &pm, x, xd, xdd, q, qd, qdd, W ? W : W_scratch);
}

cspr_status cspr_inverse_kinematics_joint_scalar(const cspr_robot_model *md, const double x[6], const double xd[6],
                                                 const double xdd[6], double q[], double qd[], double qdd[],
                                                 double W[])
{
    cspr_pose_motion pm;
    cspr_pose_motion_eval(x, xd, xdd, &pm);
    return ik_joint_pm(md, &pm, x, xd, xdd, q, qd, qdd, W, NULL);
}

/* Motor torques for tensions t plus the winch feedforward (21) and the motor-side correction, clamped to the motor
 * limits. */
static int torques(const cspr_controller *c, const double *t, const cspr_controller_output *o, double *torque)
{
    const cspr_robot_model *md = &c->model;
    int clamped = 0;
    for (int i = 0; i < md->m; ++i) {
        double g = cspr_tx_torque(md, i, t[i]) + o->motor_side[i];
        if (c->cfg.inertia_ff) g += md->motor_inertia[i] * o->qdd_d[i];
        if (c->cfg.viscous_ff) g += md->viscous[i] * o->qd_d[i];
        if (c->cfg.dry_friction_ff)
            g += md->dry[i] * tanh((o->qd_d[i] + c->cfg.friction_error_gain * o->dq[i]) * c->inv_friction_epsilon);
        if (g > md->torque_max[i]) g = md->torque_max[i], clamped = 1;
        if (g < -md->torque_max[i]) g = -md->torque_max[i], clamped = 1;
        torque[i] = g;
    }
    return clamped;
}

/* The motor-side share of the PID remainder: tau_i = r_i (W+ (share f_pid))_i, scaled by one beta in [0, 1] (the
 * share's wrench keeps its direction) so that for every motor |tau_i| <= motor_side_limit F_s,i and the cable's
 * expected tension stays in [t_min, t_max] (or no further out than without the share): the commanded tension t_cmd,i
 * plus tau_i / r_i less the dry friction the torque does not cancel, F_s,i sgn(q'_i) without the feedforward,
 * expected from the sign of the intended motion (the feedforward's sliding variable). So an unwinding winch may
 * get up to F_s,i below r t_min (its friction adds that to the cable), a winding one none below r (t_min + F_s / r).
 * Returns beta (0 when off). */
static double motor_side(const cspr_controller *c, const cspr_qr_wt *qr, const double f_pid[6], double share,
                         const double t_cmd[], const cspr_controller_output *o, double tau[])
{
    const cspr_robot_model *md = &c->model;
    const cspr_controller_config *cfg = &c->cfg;
    const int m = md->m;
    memset(tau, 0, sizeof(double) * (size_t)m);
    if (!(cfg->motor_side_limit > 0.0) || !(share > 0.0)) return 0.0;
    double g[6], dt_rem[CSPR_MAX_CABLES];
    for (int j = 0; j < 6; ++j) g[j] = share * f_pid[j];
    cspr_qr_wt_pinv_apply(qr, g, dt_rem); /* minimum-norm tension change with that wrench [N] */
    double beta = 1.0;
    for (int i = 0; i < m; ++i) {
        tau[i] = cspr_tx_torque(md, i, dt_rem[i]);
        const double lim = cfg->motor_side_limit * md->dry[i];
        const double rho =
            cfg->dry_friction_ff
                ? 0.0
                : md->dry[i] * tanh((o->qd_d[i] + cfg->friction_error_gain * o->dq[i]) * c->inv_friction_epsilon);
        const double lo = cspr_dmin(0.0, cspr_tx_torque(md, i, md->t_min[i] - t_cmd[i]) + rho); /* [N m] */
        const double hi = cspr_dmax(0.0, cspr_tx_torque(md, i, md->t_max[i] - t_cmd[i]) + rho);
        if (fabs(tau[i]) * beta > lim) beta = lim / fabs(tau[i]);
        if (tau[i] * beta < lo) beta = lo / tau[i]; /* tau < lo <= 0 */
        if (tau[i] * beta > hi) beta = hi / tau[i]; /* tau > hi >= 0 */
    }
    for (int i = 0; i < m; ++i) tau[i] *= beta;
    return beta;
}

static void hold_last(const cspr_controller *c, cspr_controller_output *out)
{
    for (int i = 0; i < c->model.m; ++i) out->tensions[i] = c->t_last[i];
    memset(out->motor_side, 0, sizeof out->motor_side);
    /* no polygon this tick: no particular solution / nullspace to draw either */
    memset(out->tp, 0, sizeof out->tp);
    memset(out->nullspace, 0, sizeof out->nullspace);
    if (torques(c, c->t_last, out, out->torque)) out->faults |= CSPR_CTRL_FAULT_TORQUE_LIMIT;
}

/* An early return: no stale joint state from the caller's memory (or a partial IK) may reach the winch
 * feedforward of the held tensions. */
static void hold_clean(const cspr_controller *c, cspr_controller_output *out)
{
    memset(out->qd_d, 0, sizeof out->qd_d);
    memset(out->qdd_d, 0, sizeof out->qdd_d);
    memset(out->dq, 0, sizeof out->dq);
    hold_last(c, out);
}

cspr_status cspr_controller_step(cspr_controller *c, const cspr_controller_input *in, cspr_controller_output *out)
{
    const int64_t t0 = cspr_interval_stamp();
    const cspr_robot_model *md = &c->model;
    const cspr_controller_config *cfg = &c->cfg;
    const int m = md->m;
    out->faults = 0;
    out->R_d_valid = 0;
    out->td_status = CSPR_OK;
    out->n_vertices = 0;
    /* the motor-side share is only computed when the PID is scaled down: zero otherwise (vector stores: the
     * memset compiled to a `rep stos`, whose start-up cost was a tenth of this function's time) */
    for (int i = 0; i < CSPR_MAX_CABLES; i += 2) v2_store(&out->motor_side[i], v2_splat(0.0));
    out->motor_side_scale = 0.0;
    for (int i = 0; i < 6; ++i) {
        if (!isfinite(in->x_d[i]) || !isfinite(in->xd_d[i]) || !isfinite(in->xdd_d[i])) {
            out->faults |= CSPR_CTRL_FAULT_KINEMATICS;
            hold_clean(c, out);
            out->compute_ns = cspr_interval_ns(t0, cspr_interval_stamp());
            return CSPR_INVALID_INPUT;
        }
        out->x_eval[i] = in->x_d[i];
    }
    for (int i = 0; i < m; ++i)
        if (!isfinite(in->q_meas[i])) {
            hold_clean(c, out);
            out->compute_ns = cspr_interval_ns(t0, cspr_interval_stamp());
            return CSPR_INVALID_INPUT;
        }

    /* 1. inverse kinematics at x_d with derivatives, and W(x_d) */
    double W[6 * CSPR_MAX_CABLES];
    cspr_pose_motion pm; /* the trig of x_d, once for the IK and the inverse dynamics */
    cspr_pose_motion_eval(in->x_d, in->xd_d, in->xdd_d, &pm);
    memcpy(out->R_d, pm.R, sizeof out->R_d); /* for the caller's orientation error (no second trig) */
    out->R_d_valid = 1;
    cspr_status st = (m == CSPR_DOF + 2)
                         ? ik_joint_v2_m8(c->geo_a, c->geo_b, md->l0, c->inv_r, &pm, in->x_d, in->xd_d, in->xdd_d,
                                          out->q_d, out->qd_d, out->qdd_d, W)
                         : ik_joint_pm(md, &pm, in->x_d, in->xd_d, in->xdd_d, out->q_d, out->qd_d, out->qdd_d, W,
                                       c->inv_r);
    cspr_qr_wt qr;
    if (st == CSPR_OK) st = cspr_qr_wt_factor(W, m, &qr);
    if (st != CSPR_OK) {
        out->faults |= CSPR_CTRL_FAULT_KINEMATICS;
        hold_clean(c, out); /* a partial IK must not feed the winch feedforward */
        out->compute_ns = cspr_interval_ns(t0, cspr_interval_stamp());
        return st;
    }
    /* 2. inverse-dynamics feedforward (18) and its own tension distribution: the tensions the motion needs without
     * any correction. They set the elastic stretch wound into q_d (below) and are the fallback of the failure
     * policy. Using the commanded (PID-corrected) tensions for the stretch instead would close a positive loop
     * tension -> q_d -> joint error -> integrator -> tension, which drifts at rest against winch stiction. */
    cspr_inverse_dynamics_pm(md, &pm, in->xdd_d, out->f_ff); /* x_d, xd_d, xdd_d checked finite above */
    /* the static wrench the model misses (payload, mass error), estimated at rest from the measured tensions */
    for (int j = 0; j < 6; ++j) out->f_ff[j] += c->f_bias[j];
    /* f_ff is smooth and the stretch is low-passed: its tensions are refreshed every STRETCH_DECIMATION ticks (and
     * on demand by the failure policy below), which keeps the tick at one TD most of the time */
    cspr_td_result td_ff;
    cspr_status st_ff = CSPR_INFEASIBLE;
    int have_ff = 0;
    if (c->tick % STRETCH_DECIMATION == 0) {
        st_ff = cspr_td_solve_factored(&qr, out->f_ff, md->t_min, md->t_max, &c->warm_ff, &td_ff);
        have_ff = 1;
        if (cspr_status_is_success(st_ff))
            for (int i = 0; i < m; ++i) c->t_ff[i] = td_ff.tensions[i];
    }
    ++c->tick;
    if (cfg->elasticity_ff) {
        /* the motors set the unstretched length l_u = EA l / (EA + t): wind in the stretch (smoothed) */
        const double a_s = c->a_stretch;
        for (int i = 0; i < m; ++i) {
            c->t_stretch[i] += a_s * (c->t_ff[i] - c->t_stretch[i]);
            const double L = cspr_tx_length(md, i, out->q_d[i]);
            const double lu = md->cable_EA * L / (md->cable_EA + c->t_stretch[i]);
            out->q_d[i] = (md->l0[i] - lu) * c->inv_r[i]; /* eq. (16) inverted */
        }
    }

    /* 3. joint error -> Cartesian error through J+: W^T dx = r dq (dx = x_d - x, small rotation vector) */
    double y[CSPR_MAX_CABLES];
    for (int i = 0; i < m; ++i) {
        out->dq[i] = out->q_d[i] - in->q_meas[i];
        y[i] = -cspr_tx_length_rate(md, i, out->dq[i]); /* the cable length error l_meas - l_d = r dq [m] */
    }
    cspr_qr_wt_lstsq_seminormal(&qr, W, y, out->dx); /* (W^T)+ y, within 1e-14 of the Householder solve */

    /* 4. Cartesian PID with anti-windup (clamped integrator, frozen on request or after a TD failure) */
    const double a_f = c->a_deriv;
    double f_pid[6];
    for (int j = 0; j < 6; ++j) {
        const double raw = c->have_prev ? (out->dx[j] - c->dx_prev[j]) * c->inv_dt : 0.0;
        c->dx_dot[j] += a_f * (raw - c->dx_dot[j]);
        c->dx_prev[j] = out->dx[j];
        f_pid[j] = cfg->kp[j] * out->dx[j] + c->integral[j] + cfg->kd[j] * c->dx_dot[j];
        /* the wrench for the TD (22), in the same loop: a separate (vectorised) pass reloaded f_pid two values at a
         * time right after these one-value stores, a store-forwarding stall */
        out->f[j] = out->f_ff[j] + f_pid[j];
    }
    c->have_prev = 1;

    /* 5. tension distribution (centroid, warm-started) and the failure policy */
    cspr_td_result td;
    st = cspr_td_solve_factored(&qr, out->f, md->t_min, md->t_max, &c->warm, &td);
    out->td_status = st;
    out->pid_scale = 1.0;
    int integrate = in->integrate;
    /* with the motor-side share the TD's fraction alpha need not be the largest feasible one (the remainder is
     * applied anyway): it moves by at most CSPR_PID_ALPHA_RATE per tick, also back to 1 after a saturation, so the
     * TD's tensions stay continuous (the largest feasible alpha sits where the polygon vanishes, and its centroid
     * jumped between a vanishing and a larger polygon as the search landed: Table I with friction x1.2, 7.1 N per
     * tick, 0.6 N with the rate) */
    const int smooth = cfg->motor_side_limit > 0.0;
    const int full_ok = cspr_status_is_success(st);
    if (!full_ok || (smooth && c->alpha_prev + CSPR_PID_ALPHA_RATE < 1.0)) {
        /* f_ff + f_PID is not balanceable within [t_min, t_max] (or alpha is returning to 1). The feedforward alone
         * first (solved afresh if this tick did not), then a fraction alpha of the PID wrench that is: the one
         * next to the previous tick's if feasible, else the largest (at most 10 TD calls): the correction saturates
         * instead of vanishing, and the integrator is frozen (anti-windup) unless the motor-side share applies the
         * rest; if no fraction is feasible it is bled, so that a wind-up that made the wrench infeasible unwinds
         * (dropping the PID and holding a wound-up integrator kept the wrench infeasible for good: 158 456 ticks
         * of failure and a platform held 61 mm off). */
        if (!full_ok) integrate = 0;
        if (!have_ff) st_ff = cspr_td_solve_factored(&qr, out->f_ff, md->t_min, md->t_max, &c->warm_ff, &td_ff);
        if (cspr_status_is_success(st_ff)) {
            double lo = 0.0, hi = 1.0, f_try[6];
            cspr_td_result td_try;
            if (smooth) {
                const double a0 = c->alpha_prev;
                const double cand[3] = {a0 + CSPR_PID_ALPHA_RATE, a0, a0 - CSPR_PID_ALPHA_RATE};
                for (int k = 0; k < 3 && lo == 0.0; ++k) {
                    if (!(cand[k] > 0.0 && cand[k] < 1.0) || (k == 1 && a0 >= 1.0)) continue;
                    for (int j = 0; j < 6; ++j) f_try[j] = out->f_ff[j] + cand[k] * f_pid[j];
                    const cspr_status s_try =
                        cspr_td_solve_factored(&qr, f_try, md->t_min, md->t_max, &c->warm, &td_try);
                    /* a larger share only onto a polygon with room (its centroid CSPR_PID_ALPHA_MARGIN from the
                     * edge): near the edge the polygon is a sliver whose centroid moves fast with alpha */
                    if (cspr_status_is_success(s_try) && (k > 0 || td_try.margin_lambda >= CSPR_PID_ALPHA_MARGIN))
                        lo = cand[k], td = td_try, st = s_try;
                }
            }
            if (lo == 0.0 && full_ok) lo = 1.0; /* returning, the step infeasible: the full correction (td kept) */
            if (lo == 0.0) {
                td = td_ff;
                st = st_ff;
                /* geometric search (alpha = 1/2, 1/4, ... 1/2^CSPR_PID_SCALE_DOWN): a large error keeps a small but
                 * non-zero correction, so the platform is pulled back instead of held off; then bisection */
                for (int it = 1; it <= CSPR_PID_SCALE_DOWN && lo == 0.0; ++it) {
                    const double a = ldexp(1.0, -it);
                    for (int j = 0; j < 6; ++j) f_try[j] = out->f_ff[j] + a * f_pid[j];
                    const cspr_status s_try =
                        cspr_td_solve_factored(&qr, f_try, md->t_min, md->t_max, &c->warm, &td_try);
                    if (cspr_status_is_success(s_try)) lo = a, hi = 2.0 * a, td = td_try, st = s_try;
                }
                for (int it = 0; it < CSPR_PID_SCALE_ITER && lo > 0.0; ++it) {
                    const double mid = 0.5 * (lo + hi);
                    for (int j = 0; j < 6; ++j) f_try[j] = out->f_ff[j] + mid * f_pid[j];
                    const cspr_status s_try =
                        cspr_td_solve_factored(&qr, f_try, md->t_min, md->t_max, &c->warm, &td_try);
                    if (cspr_status_is_success(s_try)) lo = mid, td = td_try, st = s_try;
                    else hi = mid;
                }
            }
            if (lo < 1.0) {
                out->pid_scale = lo;
                /* alpha = 0 is a failure (the supervisor stops): no motor-side share then, the PID is dropped */
                const double beta =
                    lo > 0.0 ? motor_side(c, &qr, f_pid, 1.0 - lo, td.tensions, out, out->motor_side) : 0.0;
                out->motor_side_scale = beta;
                integrate = (beta == 1.0 && lo > 0.0) ? in->integrate : 0; /* all of it applied: no wind-up */
                for (int j = 0; j < 6; ++j) {
                    out->f[j] = out->f_ff[j] + lo * f_pid[j];
                    /* alpha = 0: the integrator's wind-up is what is infeasible: bleed it */
                    if (lo == 0.0) c->integral[j] *= CSPR_PID_BLEED;
                }
                if (lo > 0.0) {
                    out->faults |= CSPR_CTRL_FAULT_PID_SCALED;
                } else {
                    out->faults |= CSPR_CTRL_FAULT_TD_FAILED | CSPR_CTRL_FAULT_PID_DROPPED;
                }
            }
        } else if (!full_ok) {
            out->faults |= CSPR_CTRL_FAULT_TD_FAILED;
            st = st_ff;
        }
    }
    c->alpha_prev = out->pid_scale;
    if (cspr_status_is_success(st)) {
        for (int i = 0; i < m; ++i) out->tensions[i] = c->t_last[i] = td.tensions[i];
        out->n_vertices = td.n_vertices;
        memcpy(out->vertices, td.vertices, sizeof(double) * 2 * (size_t)td.n_vertices);
        out->centroid[0] = td.centroid[0];
        out->centroid[1] = td.centroid[1];
        memcpy(out->tp, td.t_p, sizeof(double) * (size_t)m);
        memcpy(out->nullspace, td.N, sizeof(double) * 2 * (size_t)m);
        out->margin_lambda = td.margin_lambda;
        out->margin_tension = td.margin_tension;
        if (torques(c, out->tensions, out, out->torque)) out->faults |= CSPR_CTRL_FAULT_TORQUE_LIMIT;
    } else {
        out->faults |= CSPR_CTRL_FAULT_TD_HOLD;
        out->margin_lambda = out->margin_tension = 0.0;
        hold_last(c, out);
    }
    if (integrate)
        for (int j = 0; j < 6; ++j) {
            const double lim = cfg->integral_limit[j];
            c->integral[j] = cspr_dmin(cspr_dmax(c->integral[j] + cfg->ki[j] * out->dx[j] * cfg->dt, -lim), lim);
        }
    out->compute_ns = cspr_interval_ns(t0, cspr_interval_stamp());
    return CSPR_OK;
}
