/* Simulated cable robot: rigid platform, elastic unilateral cables, winches with implicit Coulomb friction.
 * See cspr/plant.h for the model. */
#include "cspr/plant.h"

#include <math.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "cspr/transmission.h"
#include "minmax.h"
#include "rotation.h"
#include "simd_v2.h"
#include "vec3.h"

cspr_status cspr_plant_init(cspr_plant *p, const cspr_robot_model *model, const double x0[6], const double t0[],
                            int n_substeps)
{
    if (!p || !model || !x0 || !t0 || n_substeps < 1 || n_substeps > 64) return CSPR_INVALID_INPUT;
    cspr_status st = cspr_robot_model_check(model);
    if (st != CSPR_OK) return st;
    for (int i = 0; i < 6; ++i)
        if (!isfinite(x0[i])) return CSPR_INVALID_INPUT;
    memset(p, 0, sizeof *p);
    p->model = *model;
    for (int i = 0; i < model->m; ++i)
        for (int j = 0; j < 3; ++j) p->geo_a[j][i] = model->a[i][j], p->geo_b[j][i] = model->b[i][j];
    /* the inverse of the body-frame inertia, once: each substep then rotates vectors instead of rotating the tensor
     * and solving a 3 x 3 system (a chain of three square roots and nine divisions) */
    for (int c = 0; c < 3; ++c) {
        double e[3] = {0.0, 0.0, 0.0}, col[3];
        e[c] = 1.0;
        if (!spd3_solve(model->inertia_com, e, col)) return CSPR_INVALID_INPUT; /* not positive definite */
        for (int r = 0; r < 3; ++r) p->inertia_inv_body[3 * r + c] = col[r];
    }
    p->n_substeps = n_substeps;
    const int m = model->m;
    double R[9], rc[3], L[CSPR_MAX_CABLES];
    cspr_rotation_xyz(x0[3], x0[4], x0[5], R);
    mat3_vec(R, model->com, rc);
    for (int i = 0; i < 3; ++i) p->pc[i] = x0[i] + rc[i];
    quat_from_euler_xyz(x0[3], x0[4], x0[5], p->quat);
    st = cspr_cable_lengths(&model->a[0][0], &model->b[0][0], m, x0, L);
    if (st != CSPR_OK) return st;
    for (int i = 0; i < m; ++i) {
        if (!isfinite(t0[i]) || t0[i] < 0.0) return CSPR_INVALID_INPUT;
        /* t0 = EA (L - l_u) / l_u  =>  l_u = EA L / (EA + t0): the unstretched length that holds t0 */
        const double lu = model->cable_EA * L[i] / (model->cable_EA + t0[i]);
        p->q[i] = cspr_tx_angle(model, i, lu);
        p->tension[i] = t0[i];
        p->length[i] = L[i];
    }
    return CSPR_OK;
}

/* The cables' forces on the platform at its current state: tensions and lengths per cable, the total force F [N]
 * and moment about the COM tau [N m], the slack mask. P, vP: the reference point and its velocity. */
static void cable_forces_scalar(cspr_plant *p, const double R[9], const double P[3], const double vP[3], double F[3],
                                double tau[3], int *slack_out)
{
    const cspr_robot_model *md = &p->model;
    const int m = md->m;
    /* The cable loop in named scalars, not 3-arrays: the same operations in the same order (bit-identical), but the
     * compiler no longer packs half-written stack arrays into vector loads (store-forwarding stalls that cost more
     * than the arithmetic). */
    double F0 = 0.0, F1 = 0.0, F2 = 0.0, tau0 = 0.0, tau1 = 0.0, tau2 = 0.0;
    int slack = 0;
    const double M = md->mass;
    const double EA = md->cable_EA, zeta2 = 2.0 * md->cable_damping_ratio;
    /* k M / m: for m a power of two (8 on CoGiRo) the division is an exact scaling, the same bits as multiplying by
     * 1 / m; otherwise it stays a division */
    const int m_pow2 = (m & (m - 1)) == 0;
    const double inv_m = 1.0 / m;
    const double w0 = p->omega[0], w1 = p->omega[1], w2 = p->omega[2];
    const double pc0 = p->pc[0], pc1 = p->pc[1], pc2 = p->pc[2];
    for (int i = 0; i < m; ++i) {
        const double *b = md->b[i], *a = md->a[i];
        /* R b_i, omega x R b_i, the attachment point s and the cable vector d = a_i - s [m] */
        const double rb0 = R[0] * b[0] + R[1] * b[1] + R[2] * b[2];
        const double rb1 = R[3] * b[0] + R[4] * b[1] + R[5] * b[2];
        const double rb2 = R[6] * b[0] + R[7] * b[1] + R[8] * b[2];
        const double wr0 = w1 * rb2 - w2 * rb1, wr1 = w2 * rb0 - w0 * rb2, wr2 = w0 * rb1 - w1 * rb0;
        const double s0 = P[0] + rb0, s1 = P[1] + rb1, s2 = P[2] + rb2;
        const double d0 = a[0] - s0, d1 = a[1] - s1, d2 = a[2] - s2;
        const double vs0 = vP[0] + wr0, vs1 = vP[1] + wr1, vs2 = vP[2] + wr2;
        const double L = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
        const double inv_L = 1.0 / L; /* one division, not three: ~1e-16 relative on u */
        const double u0 = d0 * inv_L, u1 = d1 * inv_L, u2 = d2 * inv_L;
        const double Ldot = -(u0 * vs0 + u1 * vs1 + u2 * vs2);
        const double lu = cspr_tx_length(md, i, p->q[i]); /* unstretched length [m] (16) */
        const double lud = cspr_tx_length_rate(md, i, p->qd[i]);
        double t = 0.0;
        if (lu > 0.0 && L > lu) {
            const double k = EA / lu;                                        /* [N/m] */
            const double kM = k * M;
            const double c = zeta2 * sqrt(m_pow2 ? kM * inv_m : kM / m);     /* [N s/m] */
            t = cspr_dmax(k * (L - lu) + c * (Ldot - lud), 0.0);             /* unilateral: never pushes */
        }
        if (t == 0.0) slack |= 1 << i;
        p->tension[i] = t;
        p->length[i] = L;
        const double fi0 = t * u0, fi1 = t * u1, fi2 = t * u2;
        F0 += fi0;
        F1 += fi1;
        F2 += fi2;
        /* moment about the COM: (s - c) x f_i */
        const double arm0 = s0 - pc0, arm1 = s1 - pc1, arm2 = s2 - pc2;
        tau0 += arm1 * fi2 - arm2 * fi1;
        tau1 += arm2 * fi0 - arm0 * fi2;
        tau2 += arm0 * fi1 - arm1 * fi0;
    }
    F[0] = F0, F[1] = F1, F[2] = F2, tau[0] = tau0, tau[1] = tau1, tau[2] = tau2;
    *slack_out = slack;
}

/* The same for m = 8, two cables a vector (simd_v2.h): each lane does the scalar loop's operations in its order, and
 * the sums over the cables are taken cable by cable in the scalar order, so the results are bit for bit the scalar
 * loop's (backend/core/tests/test_control.c). */
static void cable_forces_v2_m8(cspr_plant *p, const double R[9], const double P[3], const double vP[3], double F[3],
                               double tau[3], int *slack_out)
{
    enum { M = CSPR_DOF + 2 };
    const cspr_robot_model *md = &p->model;
    const cspr_v2 R0 = v2_splat(R[0]), R1 = v2_splat(R[1]), R2 = v2_splat(R[2]), R3 = v2_splat(R[3]),
                  R4 = v2_splat(R[4]), R5 = v2_splat(R[5]), R6 = v2_splat(R[6]), R7 = v2_splat(R[7]),
                  R8 = v2_splat(R[8]);
    const cspr_v2 w0 = v2_splat(p->omega[0]), w1 = v2_splat(p->omega[1]), w2 = v2_splat(p->omega[2]);
    const cspr_v2 P0 = v2_splat(P[0]), P1 = v2_splat(P[1]), P2 = v2_splat(P[2]);
    const cspr_v2 vP0 = v2_splat(vP[0]), vP1 = v2_splat(vP[1]), vP2 = v2_splat(vP[2]);
    const cspr_v2 pc0 = v2_splat(p->pc[0]), pc1 = v2_splat(p->pc[1]), pc2 = v2_splat(p->pc[2]);
    const cspr_v2 EA = v2_splat(md->cable_EA), Mv = v2_splat(md->mass);
    const cspr_v2 zeta2 = v2_splat(2.0 * md->cable_damping_ratio);
    const cspr_v2 inv_m = v2_splat(1.0 / M), zero = v2_splat(0.0), one = v2_splat(1.0); /* 1 / 8: exact */
    double F0 = 0.0, F1 = 0.0, F2 = 0.0, tau0 = 0.0, tau1 = 0.0, tau2 = 0.0;
    int slack = 0;
    for (int i = 0; i < M; i += 2) {
        const cspr_v2 b0 = v2_load(&p->geo_b[0][i]), b1 = v2_load(&p->geo_b[1][i]), b2 = v2_load(&p->geo_b[2][i]);
        const cspr_v2 rb0 = R0 * b0 + R1 * b1 + R2 * b2;
        const cspr_v2 rb1 = R3 * b0 + R4 * b1 + R5 * b2;
        const cspr_v2 rb2 = R6 * b0 + R7 * b1 + R8 * b2;
        const cspr_v2 wr0 = w1 * rb2 - w2 * rb1, wr1 = w2 * rb0 - w0 * rb2, wr2 = w0 * rb1 - w1 * rb0;
        const cspr_v2 s0 = P0 + rb0, s1 = P1 + rb1, s2 = P2 + rb2;
        const cspr_v2 d0 = v2_load(&p->geo_a[0][i]) - s0, d1 = v2_load(&p->geo_a[1][i]) - s1,
                      d2 = v2_load(&p->geo_a[2][i]) - s2;
        const cspr_v2 vs0 = vP0 + wr0, vs1 = vP1 + wr1, vs2 = vP2 + wr2;
        const cspr_v2 L = v2_sqrt(d0 * d0 + d1 * d1 + d2 * d2);
        const cspr_v2 inv_L = one / L;
        const cspr_v2 u0 = d0 * inv_L, u1 = d1 * inv_L, u2 = d2 * inv_L;
        const cspr_v2 Ldot = -(u0 * vs0 + u1 * vs1 + u2 * vs2);
        const cspr_v2 r = v2_load(&md->r[i]);
        const cspr_v2 lu = v2_load(&md->l0[i]) - r * v2_load(&p->q[i]); /* unstretched length [m] (16) */
        const cspr_v2 lud = -r * v2_load(&p->qd[i]);
        /* taut lanes: k (L - lu) + c (L' - lu'), never pushing; the others 0 (their k, c may be NaN: not taken) */
        const cspr_v2 k = EA / lu;
        const cspr_v2 c = zeta2 * v2_sqrt(k * Mv * inv_m);
        const cspr_v2 raw = k * (L - lu) + c * (Ldot - lud);
        const cspr_v2 t = v2_select((lu > zero) & (L > lu) & (raw > zero), raw, zero);
        slack |= (t[0] == 0.0) << i | (t[1] == 0.0) << (i + 1);
        v2_store(&p->tension[i], t);
        v2_store(&p->length[i], L);
        const cspr_v2 fi0 = t * u0, fi1 = t * u1, fi2 = t * u2;
        /* moment about the COM: (s - c) x f_i */
        const cspr_v2 arm0 = s0 - pc0, arm1 = s1 - pc1, arm2 = s2 - pc2;
        const cspr_v2 m0 = arm1 * fi2 - arm2 * fi1, m1 = arm2 * fi0 - arm0 * fi2, m2 = arm0 * fi1 - arm1 * fi0;
        for (int l = 0; l < 2; ++l) { /* cable i, then i + 1: the scalar loop's order of the sums */
            F0 += fi0[l];
            F1 += fi1[l];
            F2 += fi2[l];
            tau0 += m0[l];
            tau1 += m1[l];
            tau2 += m2[l];
        }
    }
    F[0] = F0, F[1] = F1, F[2] = F2, tau[0] = tau0, tau[1] = tau1, tau[2] = tau2;
    *slack_out = slack;
}

static void substep(cspr_plant *p, const double *torque, double dt)
{
    const cspr_robot_model *md = &p->model;
    const int m = md->m;
    double R[9], rc[3], P[3], vP[3], wrc[3];
    quat_to_matrix(p->quat, R);
    mat3_vec(R, md->com, rc);
    cross3(p->omega, rc, wrc);
    for (int j = 0; j < 3; ++j) {
        P[j] = p->pc[j] - rc[j];  /* platform reference point */
        vP[j] = p->vc[j] - wrc[j]; /* its velocity: v_c + omega x (P - c) */
    }
    const double M = md->mass;
    double F[3], tau[3];
    int slack = 0;
    if (m == CSPR_DOF + 2 && !p->scalar_cables)
        cable_forces_v2_m8(p, R, P, vP, F, tau, &slack);
    else
        cable_forces_scalar(p, R, P, vP, F, tau, &slack);
    p->slack_mask = slack;
    if (slack) ++p->slack_events;
    /* platform: semi-implicit Euler (velocities first, then positions with the new velocities) */
    for (int j = 0; j < 3; ++j) {
        p->vc[j] += dt * (F[j] / M + md->gravity[j]);
        p->pc[j] += dt * p->vc[j];
    }
    /* Euler's equation in the base frame, I_w w' = tau - w x (I_w w) with I_w = R I R^T, through the body frame:
     * I_w w = R (I (R^T w)) and w' = R (I^-1 (R^T (tau - w x I_w w))) */
    double wb[3], hb[3], h[3], gyro[3], rhs[3], rhs_b[3], wdot_b[3], wdot[3];
    mat3_tvec(R, p->omega, wb);
    mat3_vec(md->inertia_com, wb, hb);
    mat3_vec(R, hb, h);
    cross3(p->omega, h, gyro);
    for (int j = 0; j < 3; ++j) rhs[j] = tau[j] - gyro[j];
    mat3_tvec(R, rhs, rhs_b);
    mat3_vec(p->inertia_inv_body, rhs_b, wdot_b);
    mat3_vec(R, wdot_b, wdot);
    for (int j = 0; j < 3; ++j) p->omega[j] += dt * wdot[j];
    quat_integrate_world(p->quat, p->omega, dt);
    /* winches: implicit viscous and Coulomb friction (exact stiction, stable at any step); brakes hold them */
    if (p->brake) {
        for (int i = 0; i < m; ++i) p->qd[i] = 0.0;
        return;
    }
    if (dt != p->h_cached) { /* once per step size: the substep is fixed, so once per run */
        for (int i = 0; i < m; ++i) {
            p->winch_inv_den[i] = 1.0 / (md->motor_inertia[i] + dt * md->viscous[i]);
            p->winch_fr[i] = dt * md->dry[i] * p->winch_inv_den[i];
        }
        p->h_cached = dt;
    }
    for (int i = 0; i < m; ++i) {
        const double net = torque[i] - cspr_tx_torque(md, i, p->tension[i]);
        const double v_free = (md->motor_inertia[i] * p->qd[i] + dt * net) * p->winch_inv_den[i];
        const double fr = p->winch_fr[i];
        p->qd[i] = (v_free > fr) ? v_free - fr : (v_free < -fr) ? v_free + fr : 0.0;
        p->q[i] += dt * p->qd[i];
    }
}

cspr_status cspr_plant_step(cspr_plant *p, const double torque[], double dt)
{
    if (!p || !torque || !(dt > 0.0) || !isfinite(dt)) return CSPR_INVALID_INPUT;
    for (int i = 0; i < p->model.m; ++i)
        if (!isfinite(torque[i])) return CSPR_INVALID_INPUT;
    const double h = dt / p->n_substeps;
    for (int k = 0; k < p->n_substeps; ++k) substep(p, torque, h);
    return CSPR_OK;
}

void cspr_plant_pose(const cspr_plant *p, double x[6], double xd[6])
{
    double R[9];
    cspr_plant_pose_R(p, x, xd, R);
    euler_xyz_from_matrix(R, x + 3);
}

void cspr_plant_pose_R(const cspr_plant *p, double x[6], double xd[6], double R[9])
{
    double rc[3], wrc[3];
    quat_to_matrix(p->quat, R);
    mat3_vec(R, p->model.com, rc);
    cross3(p->omega, rc, wrc);
    for (int j = 0; j < 3; ++j) {
        x[j] = p->pc[j] - rc[j];
        xd[j] = p->vc[j] - wrc[j];
    }
    /* Euler rates = S^-1 omega */
    euler_rates_from_omega_R(R, p->omega, xd + 3);
}

void cspr_plant_encoders(const cspr_plant *p, double q_meas[])
{
    const double cpr = p->model.encoder_counts_per_rev;
    const int m = p->model.m;
    if (cpr > 0.0) {
        /* [counts per rad] and [rad per count], once a call: a multiplication a cable instead of a division */
        const double per_rad = cpr / (2.0 * 3.14159265358979323846), step = 2.0 * 3.14159265358979323846 / cpr;
        for (int i = 0; i < m; ++i) q_meas[i] = floor(p->q[i] * per_rad) * step; /* whole counts below q */
    } else {
        for (int i = 0; i < m; ++i) q_meas[i] = p->q[i];
    }
}
