/* Simulated cable robot: rigid platform, elastic unilateral cables, winches with implicit Coulomb friction.
 * See cspr/plant.h for the model. */
#include "cspr/plant.h"

#include <math.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "cspr/transmission.h"
#include "minmax.h"
#include "rotation.h"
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
    double F[3] = {0.0, 0.0, 0.0}, tau[3] = {0.0, 0.0, 0.0};
    int slack = 0;
    const double M = md->mass;
    for (int i = 0; i < m; ++i) {
        double rb[3], s[3], d[3], w_rb[3], vs[3];
        mat3_vec(R, md->b[i], rb);
        cross3(p->omega, rb, w_rb);
        for (int j = 0; j < 3; ++j) {
            s[j] = P[j] + rb[j];
            d[j] = md->a[i][j] - s[j];
            vs[j] = vP[j] + w_rb[j];
        }
        const double L = norm3(d);
        const double u[3] = {d[0] / L, d[1] / L, d[2] / L};
        const double Ldot = -dot3(u, vs);
        const double lu = cspr_tx_length(md, i, p->q[i]); /* unstretched length [m] (16) */
        const double lud = cspr_tx_length_rate(md, i, p->qd[i]);
        double t = 0.0;
        if (lu > 0.0 && L > lu) {
            const double k = md->cable_EA / lu;                                 /* [N/m] */
            const double c = 2.0 * md->cable_damping_ratio * sqrt(k * M / m); /* [N s/m] */
            t = cspr_dmax(k * (L - lu) + c * (Ldot - lud), 0.0);              /* unilateral: never pushes */
        }
        if (t == 0.0) slack |= 1 << i;
        p->tension[i] = t;
        p->length[i] = L;
        double fi[3] = {t * u[0], t * u[1], t * u[2]}, arm[3], mo[3];
        for (int j = 0; j < 3; ++j) {
            F[j] += fi[j];
            arm[j] = s[j] - p->pc[j];
        }
        cross3(arm, fi, mo);
        for (int j = 0; j < 3; ++j) tau[j] += mo[j];
    }
    p->slack_mask = slack;
    if (slack) ++p->slack_events;
    /* platform: semi-implicit Euler (velocities first, then positions with the new velocities) */
    for (int j = 0; j < 3; ++j) {
        p->vc[j] += dt * (F[j] / M + md->gravity[j]);
        p->pc[j] += dt * p->vc[j];
    }
    double Iw[9], Iwo[3], gyro[3], rhs[3], wdot[3];
    mat3_rotate_tensor(R, md->inertia_com, Iw);
    mat3_vec(Iw, p->omega, Iwo);
    cross3(p->omega, Iwo, gyro);
    for (int j = 0; j < 3; ++j) rhs[j] = tau[j] - gyro[j];
    if (spd3_solve(Iw, rhs, wdot))
        for (int j = 0; j < 3; ++j) p->omega[j] += dt * wdot[j];
    quat_integrate_world(p->quat, p->omega, dt);
    /* winches: implicit viscous and Coulomb friction (exact stiction, stable at any step); brakes hold them */
    if (p->brake) {
        for (int i = 0; i < m; ++i) p->qd[i] = 0.0;
        return;
    }
    for (int i = 0; i < m; ++i) {
        const double I = md->motor_inertia[i];
        const double net = torque[i] - cspr_tx_torque(md, i, p->tension[i]);
        const double den = I + dt * md->viscous[i];
        const double v_free = (I * p->qd[i] + dt * net) / den;
        const double fr = dt * md->dry[i] / den;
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
    double R[9], rc[3], wrc[3];
    quat_to_matrix(p->quat, R);
    mat3_vec(R, p->model.com, rc);
    cross3(p->omega, rc, wrc);
    for (int j = 0; j < 3; ++j) {
        x[j] = p->pc[j] - rc[j];
        xd[j] = p->vc[j] - wrc[j];
    }
    euler_xyz_from_matrix(R, x + 3);
    /* Euler rates = S^-1 omega */
    euler_rates_from_omega(x[3], x[4], p->omega, xd + 3);
}

void cspr_plant_encoders(const cspr_plant *p, double q_meas[])
{
    const double cpr = p->model.encoder_counts_per_rev;
    for (int i = 0; i < p->model.m; ++i) {
        if (cpr > 0.0) {
            const double step = 2.0 * 3.14159265358979323846 / cpr; /* [rad per count] */
            q_meas[i] = floor(p->q[i] / step) * step;
        } else {
            q_meas[i] = p->q[i];
        }
    }
}
