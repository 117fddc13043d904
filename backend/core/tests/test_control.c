/* C tests of the control stack: Euler / quaternion helpers (src/rotation.h), the Euler-rate map and angular
 * velocity / acceleration, the inverse dynamics against an independent Newton-Euler written here from the rotation
 * matrix and its time derivatives, the joint inverse kinematics (finite differences), the simulated plant (static
 * hold, conservative oscillation, slack, Coulomb stiction, encoder quantisation, bad input) and the controller
 * (configuration checks, a model it cannot run refused, bad input, tensions always admissible, the TD failure
 * policy, the motor-side share of a saturated correction) and the real-time loop's overrun rule (missed deadlines
 * skipped, counted).
 * Built plainly and with ASan + UBSan by `make test`. Usage: test_control [random_count] (default 20000). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define TEST_RNG_SEED 0x2545F4914F6CDD1Dull
#include "controller_internal.h"
#include "interval_clock.h"
#include "test_support.h"
#include "cspr/controller.h"
#include "cspr/dynamics.h"
#include "cspr/kinematics.h"
#include "cspr/plant.h"
#include "cspr/rt_loop.h"
#include "cspr/tension_distribution.h"
#include "rotation.h"

#define PI 3.14159265358979323846


static const double MASS = 91.058, COM[3] = {-0.034, -0.013, 0.264};
static const double INERTIA[9] = {36.598, -0.453, 3.012, -0.453, 35.982, -1.539, 3.012, -1.539, 25.439};
static const double GRAV[3] = {0.0, 0.0, -9.81};
static const double HOME[6] = {0.0, 0.0, 2.0, 0.0, 0.0, 0.0};

static void cogiro_model(cspr_robot_model *md)
{
    memset(md, 0, sizeof *md);
    md->m = 8;
    memcpy(md->a, COGIRO_A, sizeof COGIRO_A);
    memcpy(md->b, COGIRO_B, sizeof COGIRO_B);
    md->mass = MASS;
    memcpy(md->com, COM, sizeof COM);
    memcpy(md->inertia_com, INERTIA, sizeof INERTIA);
    memcpy(md->gravity, GRAV, sizeof GRAV);
    double L[8];
    cspr_cable_lengths(&COGIRO_A[0][0], &COGIRO_B[0][0], 8, HOME, L);
    /* eq. (17): r = sqrt((2 pi d)^2 + pitch^2) / (2 pi gear) */
    const double r = hypot(2.0 * PI * 0.0675, 0.005) / (2.0 * PI * 3.0);
    for (int i = 0; i < 8; ++i) {
        md->t_min[i] = 100.0;
        md->t_max[i] = 5000.0;
        md->r[i] = r;
        md->l0[i] = L[i]; /* q = 0 at the home pose */
        md->motor_inertia[i] = 0.03;
        md->viscous[i] = 0.05;
        md->dry[i] = 1.5;
        md->torque_max[i] = 120.0;
    }
    md->cable_EA = 100e9 * 8.2051e-6;
    md->cable_damping_ratio = 0.05;
    md->encoder_counts_per_rev = 1048576.0;
}


/* ---- small independent 3 x 3 algebra (row-major), written here rather than taken from src/vec3.h ------------- */
static void mm3(const double X[9], const double Y[9], double Z[9])
{
    double T[9];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            double s = 0.0;
            for (int k = 0; k < 3; ++k) s += X[3 * r + k] * Y[3 * k + c];
            T[3 * r + c] = s;
        }
    memcpy(Z, T, sizeof T);
}
static void tr3(const double X[9], double Y[9])
{
    double T[9];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) T[3 * c + r] = X[3 * r + c];
    memcpy(Y, T, sizeof T);
}
static void mv3(const double X[9], const double v[3], double o[3])
{
    double t[3];
    for (int r = 0; r < 3; ++r) t[r] = X[3 * r] * v[0] + X[3 * r + 1] * v[1] + X[3 * r + 2] * v[2];
    memcpy(o, t, sizeof t);
}
static void cross(const double a[3], const double b[3], double c[3])
{
    const double t[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    memcpy(c, t, sizeof t);
}
static double maxabs(const double *x, int n)
{
    double m = 0.0;
    for (int i = 0; i < n; ++i) m = fmax(m, fabs(x[i]));
    return m;
}
static double maxdiff(const double *x, const double *y, int n)
{
    double m = 0.0;
    for (int i = 0; i < n; ++i) m = fmax(m, fabs(x[i] - y[i]));
    return m;
}
/* vector of a (nearly) skew-symmetric matrix, from its antisymmetric part */
static void vee(const double S[9], double w[3])
{
    w[0] = 0.5 * (S[7] - S[5]);
    w[1] = 0.5 * (S[2] - S[6]);
    w[2] = 0.5 * (S[3] - S[1]);
}

/* Elementary rotations and their first and second derivatives with respect to the angle. */
static void rot_axis(int axis, double a, int deriv, double M[9])
{
    double c = cos(a), s = sin(a);
    /* d/da (c, s) = (-s, c); d2/da2 (c, s) = (-c, -s); the constant 1 on the axis becomes 0 */
    double one = 1.0;
    if (deriv == 1) {
        const double t = c;
        c = -s, s = t, one = 0.0;
    } else if (deriv == 2) {
        c = -c, s = -s, one = 0.0;
    }
    memset(M, 0, 9 * sizeof(double));
    if (axis == 0) {
        M[0] = one, M[4] = c, M[5] = -s, M[7] = s, M[8] = c;
    } else if (axis == 1) {
        M[4] = one, M[0] = c, M[2] = s, M[6] = -s, M[8] = c;
    } else {
        M[8] = one, M[0] = c, M[1] = -s, M[3] = s, M[4] = c;
    }
}

/* R = X Y Z and its first two time derivatives for Euler angles e with rates ed and accelerations edd. */
static void euler_R_derivs(const double e[3], const double ed[3], const double edd[3], double R[9], double Rd[9],
                           double Rdd[9])
{
    double E[3][9], E1[3][9], E2[3][9]; /* E[k]: rotation, E1[k]: its time derivative, E2[k]: second */
    for (int k = 0; k < 3; ++k) {
        double d1[9], d2[9];
        rot_axis(k, e[k], 0, E[k]);
        rot_axis(k, e[k], 1, d1);
        rot_axis(k, e[k], 2, d2);
        for (int j = 0; j < 9; ++j) {
            E1[k][j] = ed[k] * d1[j];
            E2[k][j] = edd[k] * d1[j] + ed[k] * ed[k] * d2[j];
        }
    }
    double T[9];
    mm3(E[0], E[1], T);
    mm3(T, E[2], R);
    /* product rule over the three factors: sum over (i0, i1, i2) of the derivative orders, multinomial weights */
    memset(Rd, 0, 9 * sizeof(double));
    memset(Rdd, 0, 9 * sizeof(double));
    double(*F[3])[9] = {E, E1, E2};
    for (int i0 = 0; i0 <= 2; ++i0)
        for (int i1 = 0; i1 <= 2 - i0; ++i1)
            for (int i2 = 0; i2 <= 2 - i0 - i1; ++i2) {
                const int order = i0 + i1 + i2;
                if (order == 0) continue;
                /* 2! / (i0! i1! i2!) for order 2, 1 for order 1 */
                const double wgt = (order == 2 && (i0 == 1 || i1 == 1 || i2 == 1)) ? 2.0 : 1.0;
                double P[9];
                mm3(F[i0][0], F[i1][1], P);
                mm3(P, F[i2][2], P);
                double *dst = (order == 1) ? Rd : Rdd;
                for (int j = 0; j < 9; ++j) dst[j] += wgt * P[j];
            }
}

/* Angular velocity and acceleration (base frame) from R: [w]x = Rd R^T, [alpha]x = Rdd R^T + Rd Rd^T. */
static void omega_alpha_from_R(const double R[9], const double Rd[9], const double Rdd[9], double w[3], double al[3])
{
    double Rt[9], Rdt[9], S[9], S2[9];
    tr3(R, Rt);
    tr3(Rd, Rdt);
    mm3(Rd, Rt, S);
    vee(S, w);
    mm3(Rdd, Rt, S);
    mm3(Rd, Rdt, S2);
    for (int j = 0; j < 9; ++j) S[j] += S2[j];
    vee(S, al);
}

/* A smooth pose trajectory: x_j(t) = c_j + a_j sin(w_j t + p_j), with its exact derivatives. */
typedef struct {
    double c[6], a[6], w[6], p[6];
} smooth_traj;

static void smooth_random(smooth_traj *tr, const double centre[6], double amp_lin, double amp_ang)
{
    for (int j = 0; j < 6; ++j) {
        tr->c[j] = centre[j];
        tr->a[j] = uniform(0.3, 1.0) * (j < 3 ? amp_lin : amp_ang);
        tr->w[j] = uniform(0.5, 2.5);
        tr->p[j] = uniform(-PI, PI);
    }
}

static void smooth_eval(const smooth_traj *tr, double t, double x[6], double xd[6], double xdd[6])
{
    for (int j = 0; j < 6; ++j) {
        const double ph = tr->w[j] * t + tr->p[j];
        if (x) x[j] = tr->c[j] + tr->a[j] * sin(ph);
        if (xd) xd[j] = tr->a[j] * tr->w[j] * cos(ph);
        if (xdd) xdd[j] = -tr->a[j] * tr->w[j] * tr->w[j] * sin(ph);
    }
}

static void static_td(const cspr_robot_model *md, const double x[6], double t[8])
{
    double W[48], f[6];
    CHECK(cspr_wrench_matrix(&md->a[0][0], &md->b[0][0], md->m, x, W, NULL) == CSPR_OK, "W");
    CHECK(cspr_static_wrench(md->mass, md->com, x, md->gravity, f) == CSPR_OK, "static wrench");
    cspr_td_result r;
    const cspr_status st = cspr_td_solve(W, f, md->t_min, md->t_max, md->m, CSPR_TD_CENTROID, NULL, &r);
    CHECK(cspr_status_is_success(st), "static TD at (%g %g %g): %s", x[0], x[1], x[2], cspr_status_name(st));
    memcpy(t, r.tensions, sizeof(double) * 8);
}

/* The plant at rest at HOME in static equilibrium (t0: its tensions [N]), 2 substeps a tick. */
static void plant_at_home(cspr_plant *p, const cspr_robot_model *md, double t0[8])
{
    static_td(md, HOME, t0);
    CHECK(cspr_plant_init(p, md, HOME, t0, 2) == CSPR_OK, "init");
}

/* ==== 1. rotation helpers ==================================================================================== */
static void test_rotation_helpers(void)
{
    double worst_R = 0.0, worst_rt = 0.0, worst_rates = 0.0, worst_norm = 0.0;
    for (int k = 0; k < 2000; ++k) {
        const double phi = uniform(-PI, PI), theta = uniform(-0.49 * PI, 0.49 * PI), psi = uniform(-PI, PI);
        double q[4], Rq[9], R[9];
        quat_from_euler_xyz(phi, theta, psi, q);
        quat_to_matrix(q, Rq);
        cspr_rotation_xyz(phi, theta, psi, R);
        worst_R = fmax(worst_R, maxdiff(Rq, R, 9));
        worst_norm = fmax(worst_norm, fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0));
        /* Euler angles back from the matrix (theta in (-pi/2, pi/2): unique) */
        double e[3];
        euler_xyz_from_matrix(R, e);
        const double ref[3] = {phi, theta, psi};
        worst_rt = fmax(worst_rt, maxdiff(e, ref, 3));
        /* euler_rates_from_omega_R (the plant's) inverts S (eq. (19)), from R alone */
        double S[9], rates[3], w[3], back[3];
        cspr_euler_rate_matrix(phi, theta, S);
        for (int j = 0; j < 3; ++j) rates[j] = uniform(-2.0, 2.0);
        mv3(S, rates, w);
        euler_rates_from_omega_R(R, w, back);
        worst_rates = fmax(worst_rates, maxdiff(back, rates, 3) / (1.0 / cos(theta)));
    }
    CHECK(worst_R < 1e-14, "quat_to_matrix(quat_from_euler_xyz) vs cspr_rotation_xyz: %.3g", worst_R);
    CHECK(worst_norm < 1e-14, "|q| - 1 = %.3g", worst_norm);
    CHECK(worst_rt < 1e-12, "euler_xyz_from_matrix round trip: %.3g rad", worst_rt);
    CHECK(worst_rates < 1e-13, "euler_rates_from_omega_R(S r) - r: %.3g (scaled by 1/cos theta)", worst_rates);
    printf("rotation helpers: |R_q - R| %.2g, Euler round trip %.2g rad, rates %.2g\n", worst_R, worst_rt,
           worst_rates);

    /* matrix -> Euler -> matrix also for theta at +-pi/2 exactly (gimbal lock: the angles are not unique) */
    const double lock[2] = {0.5 * PI, -0.5 * PI};
    for (int s = 0; s < 2; ++s) {
        double R[9], e[3], R2[9];
        cspr_rotation_xyz(0.3, lock[s], -0.7, R);
        euler_xyz_from_matrix(R, e);
        cspr_rotation_xyz(e[0], e[1], e[2], R2);
        CHECK(maxdiff(R, R2, 9) < 1e-7, "gimbal lock %d: %.3g", s, maxdiff(R, R2, 9));
    }

    /* quat_integrate_world with a constant omega: R(t) = exp([w]x t) R0 (Rodrigues) */
    double q[4], w[3] = {0.4, -0.9, 0.25};
    quat_from_euler_xyz(0.2, -0.3, 1.1, q);
    double R0[9];
    quat_to_matrix(q, R0);
    const double dt = 1e-3;
    const int n = 3000;
    for (int k = 0; k < n; ++k) quat_integrate_world(q, w, dt);
    const double T = n * dt, wn = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    const double u[3] = {w[0] / wn, w[1] / wn, w[2] / wn}, th = wn * T;
    const double K[9] = {0, -u[2], u[1], u[2], 0, -u[0], -u[1], u[0], 0};
    double K2[9], E[9], Rexp[9], Rq[9];
    mm3(K, K, K2);
    for (int j = 0; j < 9; ++j) E[j] = (j % 4 == 0 ? 1.0 : 0.0) + sin(th) * K[j] + (1.0 - cos(th)) * K2[j];
    mm3(E, R0, Rexp);
    quat_to_matrix(q, Rq);
    CHECK(maxdiff(Rq, Rexp, 9) < 1e-11, "quat_integrate_world vs Rodrigues: %.3g", maxdiff(Rq, Rexp, 9));
    CHECK(fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0) < 1e-14, "unit quaternion");
}

/* ==== 2. angular velocity and acceleration vs finite differences of R(t) ===================================== */
static void test_angular_velocity(void)
{
    const double h = 1e-5;
    double worst_w = 0.0, worst_a = 0.0, worst_an = 0.0;
    for (int k = 0; k < 200; ++k) {
        smooth_traj tr;
        const double centre[6] = {0, 0, 2, uniform(-0.5, 0.5), uniform(-0.5, 0.5), uniform(-PI, PI)};
        smooth_random(&tr, centre, 0.5, 0.6);
        const double t = uniform(0.0, 10.0);
        double x[6], xd[6], xdd[6], w[3], al[3];
        smooth_eval(&tr, t, x, xd, xdd);
        cspr_angular_velocity_acceleration(x, xd, xdd, w, al);
        /* [w]x = Rdot R^T, Rdot by central differences of the rotation matrix along the trajectory */
        double xp[6], xm[6], Rp[9], Rm[9], R[9], Rd[9], Rt[9], S[9], wfd[3];
        smooth_eval(&tr, t + h, xp, NULL, NULL);
        smooth_eval(&tr, t - h, xm, NULL, NULL);
        cspr_rotation_xyz(xp[3], xp[4], xp[5], Rp);
        cspr_rotation_xyz(xm[3], xm[4], xm[5], Rm);
        cspr_rotation_xyz(x[3], x[4], x[5], R);
        for (int j = 0; j < 9; ++j) Rd[j] = (Rp[j] - Rm[j]) / (2.0 * h);
        tr3(R, Rt);
        mm3(Rd, Rt, S);
        /* Rdot R^T must be skew-symmetric */
        double sym = 0.0;
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) sym = fmax(sym, fabs(S[3 * r + c] + S[3 * c + r]));
        CHECK(sym < 1e-8, "Rdot R^T not skew: %.3g", sym);
        vee(S, wfd);
        worst_w = fmax(worst_w, maxdiff(w, wfd, 3) / (1.0 + maxabs(w, 3)));
        /* alpha = d omega / dt by central differences of omega */
        double xdp[6], xddp[6], xdm[6], xddm[6], wp[3], wm[3], ap[3], am[3], afd[3];
        smooth_eval(&tr, t + h, xp, xdp, xddp);
        smooth_eval(&tr, t - h, xm, xdm, xddm);
        cspr_angular_velocity_acceleration(xp, xdp, xddp, wp, ap);
        cspr_angular_velocity_acceleration(xm, xdm, xddm, wm, am);
        for (int j = 0; j < 3; ++j) afd[j] = (wp[j] - wm[j]) / (2.0 * h);
        worst_a = fmax(worst_a, maxdiff(al, afd, 3) / (1.0 + maxabs(al, 3)));
        /* and the analytic matrix derivatives of this file agree to rounding */
        double Rr[9], Rdd[9], wa[3], aa[3];
        euler_R_derivs(x + 3, xd + 3, xdd + 3, Rr, Rd, Rdd);
        omega_alpha_from_R(Rr, Rd, Rdd, wa, aa);
        worst_an = fmax(worst_an, fmax(maxdiff(w, wa, 3), maxdiff(al, aa, 3)));
    }
    CHECK(worst_w < 1e-8, "omega vs vee(Rdot R^T) by finite differences: %.3g", worst_w);
    CHECK(worst_a < 1e-7, "alpha vs d omega/dt by finite differences: %.3g", worst_a);
    CHECK(worst_an < 1e-13, "omega, alpha vs analytic Rdot, Rddot: %.3g", worst_an);
    printf("angular velocity: FD omega %.2g, FD alpha %.2g (relative), analytic %.2g\n", worst_w, worst_a, worst_an);
}

/* ==== 3. inverse dynamics vs an independent Newton-Euler ======================================================= */
/* From first principles: COM c(t) = p(t) + R(t) c, so a_c = p'' + R'' c; the cables' force F = M a_c - M g. The
 * angular momentum about the COM is H = I_c w with I_c = R I_G R^T, so dH/dt = (R' I_G R^T + R I_G R'^T) w + I_c
 * alpha; the cables' moment about the COM is dH/dt, about P it is dH/dt + (R c) x F. */
static void newton_euler_ref(const cspr_robot_model *md, const double x[6], const double xd[6], const double xdd[6],
                             double f[6])
{
    double R[9], Rd[9], Rdd[9], w[3], al[3];
    euler_R_derivs(x + 3, xd + 3, xdd + 3, R, Rd, Rdd);
    omega_alpha_from_R(R, Rd, Rdd, w, al);
    double Rddc[3], rc[3], F[3];
    mv3(Rdd, md->com, Rddc);
    mv3(R, md->com, rc);
    for (int j = 0; j < 3; ++j) F[j] = md->mass * (xdd[j] + Rddc[j]) - md->mass * md->gravity[j];
    double Rt[9], Rdt[9], T1[9], T2[9], Ic[9], Icd[9];
    tr3(R, Rt);
    tr3(Rd, Rdt);
    mm3(R, md->inertia_com, T1);
    mm3(T1, Rt, Ic);
    mm3(Rd, md->inertia_com, T1);
    mm3(T1, Rt, T1);
    mm3(R, md->inertia_com, T2);
    mm3(T2, Rdt, T2);
    for (int j = 0; j < 9; ++j) Icd[j] = T1[j] + T2[j];
    double Hd1[3], Hd2[3], rcF[3];
    mv3(Icd, w, Hd1);
    mv3(Ic, al, Hd2);
    cross(rc, F, rcF);
    for (int j = 0; j < 3; ++j) {
        f[j] = F[j];
        f[3 + j] = Hd1[j] + Hd2[j] + rcF[j];
    }
}

static void test_inverse_dynamics(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double worst = 0.0, worst_fd = 0.0;
    for (int k = 0; k < 5000; ++k) {
        double x[6], xd[6], xdd[6], f[6], fr[6];
        x[0] = uniform(-5, 5), x[1] = uniform(-4, 4), x[2] = uniform(0.5, 4.5);
        x[3] = uniform(-1.0, 1.0), x[4] = uniform(-1.2, 1.2), x[5] = uniform(-PI, PI);
        for (int j = 0; j < 6; ++j) {
            xd[j] = uniform(-1.5, 1.5);
            xdd[j] = uniform(-3.0, 3.0);
        }
        CHECK(cspr_inverse_dynamics(&md, x, xd, xdd, f) == CSPR_OK, "status");
        newton_euler_ref(&md, x, xd, xdd, fr);
        const double scale = fmax(maxabs(fr, 6), 1.0);
        worst = fmax(worst, maxdiff(f, fr, 6) / scale);
    }
    CHECK(worst < 1e-10, "inverse dynamics vs Newton-Euler: %.3g relative", worst);

    /* the momenta by finite differences along a smooth trajectory (no formula shared with either side) */
    for (int k = 0; k < 100; ++k) {
        smooth_traj tr;
        const double centre[6] = {uniform(-3, 3), uniform(-3, 3), 2.5, uniform(-0.4, 0.4), uniform(-0.4, 0.4), 0.0};
        smooth_random(&tr, centre, 1.0, 0.8);
        const double t = uniform(0.0, 10.0), h = 1e-5;
        double x[6], xd[6], xdd[6], f[6];
        smooth_eval(&tr, t, x, xd, xdd);
        cspr_inverse_dynamics(&md, x, xd, xdd, f);
        /* linear momentum M v_c, v_c = d/dt (p + R c); angular momentum about the COM I_c w, w from Rdot R^T */
        double P[2][3], H[2][3];
        for (int s = 0; s < 2; ++s) {
            const double ts = t + (s ? h : -h);
            double xs[6], xs1[6], xs0[6], R[9], R1[9], R0[9], Rd[9], Rt[9], S[9], w[3], c1[3], c0[3];
            smooth_eval(&tr, ts, xs, NULL, NULL);
            smooth_eval(&tr, ts + h, xs1, NULL, NULL);
            smooth_eval(&tr, ts - h, xs0, NULL, NULL);
            cspr_rotation_xyz(xs[3], xs[4], xs[5], R);
            cspr_rotation_xyz(xs1[3], xs1[4], xs1[5], R1);
            cspr_rotation_xyz(xs0[3], xs0[4], xs0[5], R0);
            mv3(R1, md.com, c1);
            mv3(R0, md.com, c0);
            for (int j = 0; j < 3; ++j) P[s][j] = md.mass * ((xs1[j] + c1[j]) - (xs0[j] + c0[j])) / (2.0 * h);
            for (int j = 0; j < 9; ++j) Rd[j] = (R1[j] - R0[j]) / (2.0 * h);
            tr3(R, Rt);
            mm3(Rd, Rt, S);
            vee(S, w);
            double Ic[9];
            mm3(R, md.inertia_com, Ic);
            mm3(Ic, Rt, Ic);
            mv3(Ic, w, H[s]);
        }
        double fr[6], rc[3], R[9];
        cspr_rotation_xyz(x[3], x[4], x[5], R);
        mv3(R, md.com, rc);
        for (int j = 0; j < 3; ++j) fr[j] = (P[1][j] - P[0][j]) / (2.0 * h) - md.mass * md.gravity[j];
        double rcF[3];
        cross(rc, fr, rcF);
        for (int j = 0; j < 3; ++j) fr[3 + j] = (H[1][j] - H[0][j]) / (2.0 * h) + rcF[j];
        worst_fd = fmax(worst_fd, maxdiff(f, fr, 6) / fmax(maxabs(fr, 6), 1.0));
    }
    /* second differences of positions with h = 1e-5: rounding ~1e-16 * 5 / 1e-10 relative to ~1e3 N */
    CHECK(worst_fd < 1e-5, "inverse dynamics vs momentum rates by finite differences: %.3g", worst_fd);

    /* static case: exactly the static wrench */
    int exact = 1;
    for (int k = 0; k < 1000; ++k) {
        double x[6], z[6] = {0}, f[6], fs[6];
        x[0] = uniform(-5, 5), x[1] = uniform(-4, 4), x[2] = uniform(0.5, 4.5);
        x[3] = uniform(-1.0, 1.0), x[4] = uniform(-1.2, 1.2), x[5] = uniform(-PI, PI);
        cspr_inverse_dynamics(&md, x, z, z, f);
        cspr_static_wrench(md.mass, md.com, x, md.gravity, fs);
        for (int j = 0; j < 6; ++j)
            if (f[j] != fs[j]) exact = 0;
    }
    CHECK(exact, "xd = xdd = 0 does not give exactly cspr_static_wrench");
    /* non-finite input */
    double x[6] = {0, 0, 2, 0, 0, 0}, z[6] = {0}, f[6], bad[6] = {0, 0, 0, NAN, 0, 0};
    CHECK(cspr_inverse_dynamics(&md, bad, z, z, f) == CSPR_INVALID_INPUT, "NaN pose");
    CHECK(cspr_inverse_dynamics(&md, x, bad, z, f) == CSPR_INVALID_INPUT, "NaN rate");
    bad[3] = INFINITY;
    CHECK(cspr_inverse_dynamics(&md, x, z, bad, f) == CSPR_INVALID_INPUT, "Inf acceleration");
    printf("inverse dynamics: vs Newton-Euler %.2g relative (5000 states), vs momentum FD %.2g, static exact %d\n",
           worst, worst_fd, exact);
}

/* ==== 4. joint inverse kinematics ============================================================================== */
static void test_joint_ik(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    const int m = 8;
    double worst_q = 0.0, worst_qd = 0.0, worst_qdd = 0.0, worst_W = 0.0, worst_map = 0.0;
    for (int k = 0; k < 300; ++k) {
        smooth_traj tr;
        const double centre[6] = {uniform(-3, 3), uniform(-2.5, 2.5), uniform(1.5, 3.0), 0, 0, uniform(-1, 1)};
        smooth_random(&tr, centre, 0.8, 0.4);
        const double t = uniform(0.0, 10.0);
        double x[6], xd[6], xdd[6], q[8], qd[8], qdd[8], W[48], Wref[48], L[8];
        smooth_eval(&tr, t, x, xd, xdd);
        CHECK(cspr_inverse_kinematics_joint(&md, x, xd, xdd, q, qd, qdd, W) == CSPR_OK, "IK status");
        CHECK(cspr_wrench_matrix(&md.a[0][0], &md.b[0][0], m, x, Wref, L) == CSPR_OK, "W status");
        worst_W = fmax(worst_W, maxdiff(W, Wref, 48));
        for (int i = 0; i < m; ++i) worst_q = fmax(worst_q, fabs(q[i] - (md.l0[i] - L[i]) / md.r[i]) * md.r[i]);
        /* q(t +- h) by central differences */
        const double h1 = 1e-5, h2 = 1e-3;
        double qp[8], qm[8], qp2[8], qm2[8], d8[8];
        double xs[6], xds[6], xdds[6];
        smooth_eval(&tr, t + h1, xs, xds, xdds);
        cspr_inverse_kinematics_joint(&md, xs, xds, xdds, qp, d8, d8, NULL);
        smooth_eval(&tr, t - h1, xs, xds, xdds);
        cspr_inverse_kinematics_joint(&md, xs, xds, xdds, qm, d8, d8, NULL);
        smooth_eval(&tr, t + h2, xs, xds, xdds);
        cspr_inverse_kinematics_joint(&md, xs, xds, xdds, qp2, d8, d8, NULL);
        smooth_eval(&tr, t - h2, xs, xds, xdds);
        cspr_inverse_kinematics_joint(&md, xs, xds, xdds, qm2, d8, d8, NULL);
        for (int i = 0; i < m; ++i) {
            const double fd1 = (qp[i] - qm[i]) / (2.0 * h1);
            const double fd2 = (qp2[i] - 2.0 * q[i] + qm2[i]) / (h2 * h2);
            /* compared in cable units (r q) [m/s], [m/s^2] */
            worst_qd = fmax(worst_qd, fabs(qd[i] - fd1) * md.r[i]);
            worst_qdd = fmax(worst_qdd, fabs(qdd[i] - fd2) * md.r[i]);
        }
        /* qd = (1/r) W^T [v ; w] with w from this file's Rdot R^T */
        double R[9], Rd[9], Rdd[9], w[3], al[3];
        euler_R_derivs(x + 3, xd + 3, xdd + 3, R, Rd, Rdd);
        omega_alpha_from_R(R, Rd, Rdd, w, al);
        const double tw[6] = {xd[0], xd[1], xd[2], w[0], w[1], w[2]};
        for (int i = 0; i < m; ++i) {
            double s = 0.0;
            for (int r = 0; r < 6; ++r) s += W[r * m + i] * tw[r];
            worst_map = fmax(worst_map, fabs(qd[i] - s / md.r[i]) * md.r[i]);
        }
    }
    CHECK(worst_W < 1e-14, "IK W vs cspr_wrench_matrix: %.3g", worst_W);
    CHECK(worst_q < 1e-13, "q vs (l0 - L) / r: %.3g m", worst_q);
    CHECK(worst_qd < 1e-8, "qd vs central differences of q: %.3g m/s", worst_qd);
    CHECK(worst_qdd < 1e-5, "qdd vs second differences of q: %.3g m/s^2", worst_qdd);
    CHECK(worst_map < 1e-13, "qd vs W^T [v; w] / r: %.3g m/s", worst_map);
    printf("joint IK: W %.2g, q %.2g m, qd FD %.2g m/s, qdd FD %.2g m/s^2, W^T map %.2g m/s\n", worst_W, worst_q,
           worst_qd, worst_qdd, worst_map);

    /* m = 8 runs two cables a vector: bit for bit the scalar loop, over the workspace and its rotations */
    int same = 1;
    for (int k = 0; k < 20000; ++k) {
        const double x[6] = {uniform(-5, 5), uniform(-3.5, 3.5), uniform(0.5, 4), uniform(-0.4, 0.4),
                             uniform(-0.4, 0.4), uniform(-0.4, 0.4)};
        double xd[6], xdd[6], q1[8], qd1[8], qdd1[8], W1[48], q2[8], qd2[8], qdd2[8], W2[48];
        for (int j = 0; j < 6; ++j) xd[j] = uniform(-1, 1), xdd[j] = uniform(-2, 2);
        const cspr_status s1 = cspr_inverse_kinematics_joint(&md, x, xd, xdd, q1, qd1, qdd1, W1);
        const cspr_status s2 = cspr_inverse_kinematics_joint_scalar(&md, x, xd, xdd, q2, qd2, qdd2, W2);
        same &= s1 == s2 && !memcmp(q1, q2, sizeof q1) && !memcmp(qd1, qd2, sizeof qd1) &&
                !memcmp(qdd1, qdd2, sizeof qdd1) && !memcmp(W1, W2, sizeof W1);
    }
    CHECK(same, "the vector IK (m = 8) is the scalar one bit for bit");

    /* a cable of zero length: degenerate */
    double x[6] = {COGIRO_A[0][0] - COGIRO_B[0][0], COGIRO_A[0][1] - COGIRO_B[0][1], COGIRO_A[0][2] - COGIRO_B[0][2], 0, 0, 0}, z[6] = {0}, q[8], qd[8], qdd[8];
    CHECK(cspr_inverse_kinematics_joint(&md, x, z, z, q, qd, qdd, NULL) == CSPR_DEGENERATE_GEOMETRY, "zero length");
    CHECK(cspr_inverse_kinematics_joint_scalar(&md, x, z, z, q, qd, qdd, NULL) == CSPR_DEGENERATE_GEOMETRY,
          "zero length (scalar)");
}

/* ==== 5. plant ================================================================================================= */
static void plant_pose_error(const cspr_plant *p, const double x0[6], double *dpos, double *dang)
{
    double x[6], xd[6], R0[9], R[9], Rt[9], D[9];
    cspr_plant_pose(p, x, xd);
    *dpos = sqrt((x[0] - x0[0]) * (x[0] - x0[0]) + (x[1] - x0[1]) * (x[1] - x0[1]) + (x[2] - x0[2]) * (x[2] - x0[2]));
    cspr_rotation_xyz(x0[3], x0[4], x0[5], R0);
    cspr_rotation_xyz(x[3], x[4], x[5], R);
    tr3(R0, Rt);
    mm3(Rt, R, D);
    const double c = fmin(1.0, fmax(-1.0, 0.5 * (D[0] + D[4] + D[8] - 1.0)));
    *dang = acos(c);
}

static int plant_finite(const cspr_plant *p)
{
    int ok = 1;
    for (int j = 0; j < 3; ++j) ok &= isfinite(p->pc[j]) && isfinite(p->vc[j]) && isfinite(p->omega[j]);
    for (int j = 0; j < 4; ++j) ok &= isfinite(p->quat[j]);
    for (int i = 0; i < p->model.m; ++i) ok &= isfinite(p->q[i]) && isfinite(p->qd[i]) && isfinite(p->tension[i]);
    return ok;
}

static void test_plant_static_hold(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    const double poses[3][6] = {{0, 0, 2, 0, 0, 0}, {1.5, -1.0, 2.5, 0.1, -0.05, 0.3}, {-3, -1, 2, -0.5, 0.2, 0.3}};
    const double dt = 5e-4;
    for (int c = 0; c < 4; ++c) {
        const int ns = c < 3 ? 2 : 1; /* the C default (2 substeps) and the Python default (1) */
        double t0[8], torque[8];
        static_td(&md, poses[c % 3], t0);
        cspr_plant p;
        CHECK(cspr_plant_init(&p, &md, poses[c % 3], t0, ns) == CSPR_OK, "init");
        for (int i = 0; i < 8; ++i) {
            torque[i] = md.r[i] * t0[i];
            CHECK(fabs(p.tension[i] - t0[i]) < 1e-9, "initial tension %d", i);
        }
        double dpos0, dang0;
        plant_pose_error(&p, poses[c % 3], &dpos0, &dang0);
        CHECK(dpos0 < 1e-12 && dang0 < 1e-7, "initial pose %.3g m %.3g rad", dpos0, dang0);
        double worst_pos = 0.0, worst_ang = 0.0, worst_t = 0.0;
        for (int k = 0; k < 4000; ++k) { /* 2 s */
            CHECK(cspr_plant_step(&p, torque, dt) == CSPR_OK, "step");
            double dpos, dang;
            plant_pose_error(&p, poses[c % 3], &dpos, &dang);
            worst_pos = fmax(worst_pos, dpos);
            worst_ang = fmax(worst_ang, dang);
            for (int i = 0; i < 8; ++i) worst_t = fmax(worst_t, fabs(p.tension[i] - t0[i]));
        }
        CHECK(worst_pos < 0.05e-3, "pose %d drift %.3g m", c, worst_pos);
        CHECK(worst_ang < 1e-5, "pose %d rotation drift %.3g rad", c, worst_ang);
        CHECK(worst_t < 0.5, "pose %d tension change %.3g N", c, worst_t);
        CHECK(p.slack_events == 0, "slack");
        printf("plant static hold %d (%d substeps, 2 s): drift %.3g m, %.3g rad, tension change %.3g N\n", c % 3, ns,
               worst_pos, worst_ang, worst_t);
    }
}

/* Mechanical energy of the plant for a conservative check: kinetic (platform, motors) + gravity + cables
 * (EA (L - l_u)^2 / (2 l_u)) - work of the constant motor torques. */
static double plant_energy(const cspr_plant *p, const double *torque)
{
    const cspr_robot_model *md = &p->model;
    double R[9], Ic[9], Rt[9], Iw[3];
    quat_to_matrix(p->quat, R);
    tr3(R, Rt);
    mm3(R, md->inertia_com, Ic);
    mm3(Ic, Rt, Ic);
    mv3(Ic, p->omega, Iw);
    double e = 0.5 * md->mass * (p->vc[0] * p->vc[0] + p->vc[1] * p->vc[1] + p->vc[2] * p->vc[2]);
    e += 0.5 * (p->omega[0] * Iw[0] + p->omega[1] * Iw[1] + p->omega[2] * Iw[2]);
    for (int j = 0; j < 3; ++j) e -= md->mass * md->gravity[j] * p->pc[j];
    for (int i = 0; i < md->m; ++i) {
        const double lu = md->l0[i] - md->r[i] * p->q[i];
        const double s = p->length[i] - lu;
        e += 0.5 * md->motor_inertia[i] * p->qd[i] * p->qd[i];
        if (s > 0.0) e += 0.5 * md->cable_EA * s * s / lu;
        e -= torque[i] * p->q[i];
    }
    return e;
}

static void test_plant_conservative(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    for (int i = 0; i < 8; ++i) md.viscous[i] = md.dry[i] = 0.0;
    md.cable_damping_ratio = 0.0;
    double t0[8], torque[8];
    cspr_plant p;
    plant_at_home(&p, &md, t0);
    for (int i = 0; i < 8; ++i) torque[i] = md.r[i] * t0[i];
    /* perturbation: a push of 2 mm/s and 5 mrad/s */
    p.vc[0] = 2e-3, p.vc[1] = -1e-3, p.vc[2] = 1.5e-3;
    p.omega[0] = 3e-3, p.omega[2] = -4e-3;
    const double dt = 5e-4;
    double amp_first = 0.0, amp_last = 0.0, e_min = INFINITY, e_max = -INFINITY;
    const double e0 = plant_energy(&p, torque);
    const int n = 10000; /* 5 s */
    for (int k = 0; k < n; ++k) {
        CHECK(cspr_plant_step(&p, torque, dt) == CSPR_OK, "step");
        double dpos, dang;
        plant_pose_error(&p, HOME, &dpos, &dang);
        const double a = dpos + dang; /* [m] + [rad], both ~1e-4 */
        if (k < n / 5) amp_first = fmax(amp_first, a);
        if (k >= n - n / 5) amp_last = fmax(amp_last, a);
        const double e = plant_energy(&p, torque);
        e_min = fmin(e_min, e), e_max = fmax(e_max, e);
    }
    /* kinetic energy of the perturbation, the scale of the oscillation's energy */
    const double ek = 0.5 * MASS * (4e-6 + 1e-6 + 2.25e-6) + 0.5 * (36.598 * 9e-6 + 25.439 * 16e-6);
    CHECK(plant_finite(&p), "finite state");
    CHECK(amp_last < 1.5 * amp_first, "oscillation grows: first second %.3g, last second %.3g", amp_first, amp_last);
    CHECK(amp_last > 0.2 * amp_first, "oscillation decays without damping: %.3g -> %.3g", amp_first, amp_last);
    CHECK(p.slack_events == 0, "slack");
    /* plant_energy is conserved only up to O(strain) terms (the winch sees r t, while t = EA (L - l_u) / l_u has
     * no exact potential in (L, l_u)): it must stay bounded, of the order of the perturbation, without drift
     * (measured over 120 s: the same swing, no growth). */
    CHECK(e_max - e_min < 2.0 * ek, "energy swing %.3g J vs perturbation %.3g J", e_max - e_min, ek);
    printf("plant, no friction or damping (5 s): amplitude (m + rad) first 1 s %.3g, last 1 s %.3g; energy swing "
           "%.3g J (perturbation %.3g J, total %.6g J)\n",
           amp_first, amp_last, e_max - e_min, ek, e0);
}

static void test_plant_slack(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double t0[8], torque[8];
    cspr_plant p;
    plant_at_home(&p, &md, t0);
    /* Motor 0 lets go (zero torque); motors 1-7 hold their angle (a stiff PD around r t0, as a position-
     * controlled winch would). Were they torque-driven too, the unbalanced platform would drag cable 0 along. */
    double q_hold[8];
    memcpy(q_hold, p.q, sizeof q_hold);
    const double kp = 2000.0, kd = 2.0 * sqrt(kp * md.motor_inertia[0]); /* [N m/rad], critically damped */
    const double q_start = p.q[0];
    const double dt = 5e-4;
    int first_slack = -1, negative = 0, finite = 1, unwound_early = 0;
    double max_speed = 0.0;
    for (int k = 0; k < 2000; ++k) { /* 1 s */
        torque[0] = 0.0;
        for (int i = 1; i < 8; ++i) torque[i] = md.r[i] * t0[i] + kp * (q_hold[i] - p.q[i]) - kd * p.qd[i];
        CHECK(cspr_plant_step(&p, torque, dt) == CSPR_OK, "step");
        if (k == 5) unwound_early = p.qd[0] < 0.0 && p.q[0] < q_start;
        for (int i = 0; i < 8; ++i)
            if (p.tension[i] < 0.0) negative = 1;
        if (first_slack < 0 && (p.slack_mask & 1)) first_slack = k;
        finite &= plant_finite(&p);
        max_speed = fmax(max_speed, sqrt(p.vc[0] * p.vc[0] + p.vc[1] * p.vc[1] + p.vc[2] * p.vc[2]));
    }
    double dpos, dang;
    plant_pose_error(&p, HOME, &dpos, &dang);
    /* l_u = l0 - r q: unwinding is q decreasing, l_u increasing */
    CHECK(unwound_early, "motor 0 does not unwind: qd %.3g", p.qd[0]);
    CHECK(p.q[0] < q_start, "motor 0 angle %.6g >= start %.6g", p.q[0], q_start);
    CHECK(first_slack >= 0, "cable 0 never slack (tension %.3g N)", p.tension[0]);
    CHECK(p.tension[0] == 0.0 && (p.slack_mask & 1), "cable 0 at the end: tension %.3g N, mask %d", p.tension[0],
          p.slack_mask);
    CHECK(p.slack_events > 0, "slack events");
    CHECK(!negative, "a negative tension");
    CHECK(finite, "non-finite state");
    CHECK(dpos < 0.1 && max_speed < 1.0, "platform runs away: %.3g m, %.3g m/s", dpos, max_speed);
    printf("plant slack (motor 0 torque 0, others held): slack after %.1f ms, after 1 s motor 0 at %.3g rad/s, "
           "tension 0 = %g N, platform moved %.3g m, %.3g rad (max speed %.3g m/s), slack substeps %d\n",
           (first_slack + 1) * dt * 1e3, p.qd[0], p.tension[0], dpos, dang, max_speed, p.slack_events);
}

/* The controller's interval clock (the time-stamp counter where the kernel keeps time with it) agrees with
 * CLOCK_MONOTONIC over the same 20 ms to 1 % (a clock check, not a speed one). */
static void test_interval_clock(void)
{
    cspr_interval_clock_init();
    cspr_interval_clock_init(); /* idempotent */
    const int64_t s0 = cspr_interval_stamp(), m0 = cspr_monotonic_ns();
    const struct timespec ts = {0, 20000000};
    nanosleep(&ts, NULL);
    const int64_t s1 = cspr_interval_stamp(), m1 = cspr_monotonic_ns();
    const double interval = (double)cspr_interval_ns(s0, s1), mono = (double)(m1 - m0);
    CHECK(fabs(interval - mono) <= 0.01 * mono, "interval clock %.0f ns vs CLOCK_MONOTONIC %.0f ns", interval, mono);
    printf("interval clock: %s, %.4f ns a tick; 20 ms sleep: %.0f vs %.0f ns\n",
           cspr_interval_factor() > 0.0 ? "time-stamp counter" : "CLOCK_MONOTONIC", cspr_interval_factor(), interval,
           mono);
}

/* The m = 8 cable loop runs two cables a vector: the same plant, its state bit for bit the scalar loop's, over 4 s
 * of torques that wind and unwind every cable, the first second with motor 0 unwinding its cable into slack. */
static void test_plant_vector_is_scalar(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double t0[8], torque[8];
    cspr_plant pv, ps;
    plant_at_home(&pv, &md, t0);
    ps = pv;
    ps.scalar_cables = 1;
    int same = 1, slack_seen = 0;
    for (int k = 0; k < 8000; ++k) {
        for (int i = 0; i < 8; ++i) {
            const double wobble = 1.0 + 0.3 * sin(0.004 * k + i); /* +-30 % of the static torque */
            /* motor 0 driven to unwind for 1 s (its cable goes slack), then all back near the static torques */
            torque[i] = (k < 2000 && i == 0) ? -0.5 * md.r[0] * t0[0] : md.r[i] * t0[i] * wobble;
        }
        cspr_plant_step(&pv, torque, 5e-4);
        cspr_plant_step(&ps, torque, 5e-4);
        slack_seen |= pv.slack_mask != 0;
        same &= !memcmp(pv.pc, ps.pc, sizeof pv.pc) && !memcmp(pv.vc, ps.vc, sizeof pv.vc) &&
                !memcmp(pv.quat, ps.quat, sizeof pv.quat) && !memcmp(pv.omega, ps.omega, sizeof pv.omega) &&
                !memcmp(pv.q, ps.q, sizeof pv.q) && !memcmp(pv.qd, ps.qd, sizeof pv.qd) &&
                !memcmp(pv.tension, ps.tension, sizeof pv.tension) &&
                !memcmp(pv.length, ps.length, sizeof pv.length) && pv.slack_mask == ps.slack_mask;
    }
    CHECK(same, "the vector cable loop (m = 8) is the scalar one bit for bit");
    CHECK(slack_seen && plant_finite(&pv), "the run went through slack cables, its state finite");
}

static void test_plant_stiction(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double t0[8], torque[8];
    cspr_plant p;
    plant_at_home(&p, &md, t0);
    /* |Gamma - r t| = 0.9 F_s, alternating signs: no motor moves, nothing moves */
    for (int i = 0; i < 8; ++i) torque[i] = md.r[i] * t0[i] + ((i % 2) ? 0.9 : -0.9) * md.dry[i];
    double q0[8];
    memcpy(q0, p.q, sizeof q0);
    int moved = 0;
    for (int k = 0; k < 2000; ++k) {
        cspr_plant_step(&p, torque, 5e-4);
        for (int i = 0; i < 8; ++i)
            if (p.q[i] != q0[i] || p.qd[i] != 0.0) moved = 1;
    }
    CHECK(!moved, "a motor moved under |Gamma - r t| < F_s");
    double dpos, dang;
    plant_pose_error(&p, HOME, &dpos, &dang);
    CHECK(dpos < 1e-9, "platform moved %.3g m", dpos);

    /* just above the breakaway torque: motor 0 winds in (q increases) and its tension rises */
    plant_at_home(&p, &md, t0);
    for (int i = 0; i < 8; ++i) torque[i] = md.r[i] * t0[i];
    torque[0] += 1.3 * md.dry[0];
    const double q00 = p.q[0];
    for (int k = 0; k < 20; ++k) cspr_plant_step(&p, torque, 5e-4);
    CHECK(p.qd[0] > 0.0 && p.q[0] > q00, "motor 0 does not break away: qd %.3g", p.qd[0]);
    CHECK(p.tension[0] > t0[0], "tension 0 %.3g <= %.3g", p.tension[0], t0[0]);
    /* a moving motor under zero net torque decelerates by friction and sticks */
    plant_at_home(&p, &md, t0);
    for (int i = 0; i < 8; ++i) torque[i] = md.r[i] * t0[i];
    p.qd[0] = 0.5;
    int stuck_at = -1;
    for (int k = 0; k < 200 && stuck_at < 0; ++k) {
        cspr_plant_step(&p, torque, 5e-4);
        if (p.qd[0] == 0.0) stuck_at = k;
    }
    /* F_s / I_m = 50 rad/s^2 plus the rising tension: stops within 10 ms */
    CHECK(stuck_at >= 0 && stuck_at < 20, "motor 0 did not stick: %d, qd %.3g", stuck_at, p.qd[0]);
    /* brakes engaged: the motors hold whatever the torque, the platform stays on its (elastic) cables */
    plant_at_home(&p, &md, t0);
    memcpy(q0, p.q, sizeof q0);
    p.brake = 1;
    for (int i = 0; i < 8; ++i) torque[i] = (i % 2) ? 100.0 : -100.0;
    moved = 0;
    for (int k = 0; k < 2000; ++k) {
        cspr_plant_step(&p, torque, 5e-4);
        for (int i = 0; i < 8; ++i)
            if (p.q[i] != q0[i] || p.qd[i] != 0.0) moved = 1;
    }
    plant_pose_error(&p, HOME, &dpos, &dang);
    CHECK(!moved, "a braked motor moved");
    CHECK(dpos < 1e-9 && dang < 1e-9, "braked platform moved %.3g m %.3g rad", dpos, dang);
    printf("plant stiction: held 1 s at 0.9 F_s; breaks away at 1.3 F_s; a 0.5 rad/s motor sticks after %d ticks; "
           "brakes hold 1 s against 100 N m\n",
           stuck_at + 1);
}

static void test_plant_encoders(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double t0[8];
    cspr_plant p;
    plant_at_home(&p, &md, t0);
    const double step = 2.0 * PI / md.encoder_counts_per_rev;
    double worst_mult = 0.0, lo = INFINITY, hi = -INFINITY;
    for (int k = 0; k < 5000; ++k) {
        for (int i = 0; i < 8; ++i) p.q[i] = uniform(-600.0, 600.0) * (k % 3 ? 1.0 : 1e-4);
        double qm[8];
        cspr_plant_encoders(&p, qm);
        for (int i = 0; i < 8; ++i) {
            const double c = qm[i] / step;
            worst_mult = fmax(worst_mult, fabs(c - nearbyint(c)));
            lo = fmin(lo, (p.q[i] - qm[i]) / step);
            hi = fmax(hi, (p.q[i] - qm[i]) / step);
        }
    }
    CHECK(worst_mult < 1e-6, "encoder reading not a multiple of 2 pi / counts: %.3g counts", worst_mult);
    CHECK(lo > -1e-6 && hi < 1.0 + 1e-6, "q - reading in [%.3g, %.3g] counts", lo, hi);
    /* ideal encoder */
    p.model.encoder_counts_per_rev = 0.0;
    double qm[8];
    cspr_plant_encoders(&p, qm);
    CHECK(memcmp(qm, p.q, sizeof qm) == 0, "ideal encoder reads q");
    printf("encoders: readings within %.3g counts of a multiple, q - reading in [%.3g, %.3g] counts\n", worst_mult,
           lo, hi);
}

static void test_plant_bad_input(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    double t0[8], torque[8];
    cspr_plant p, before;
    plant_at_home(&p, &md, t0);
    for (int i = 0; i < 8; ++i) torque[i] = md.r[i] * t0[i] + 3.0; /* so that the state would change */
    for (int k = 0; k < 10; ++k) cspr_plant_step(&p, torque, 5e-4);
    const double bad[3] = {NAN, INFINITY, -INFINITY};
    for (int b = 0; b < 3; ++b)
        for (int i = 0; i < 8; i += 7) {
            double tq[8];
            memcpy(tq, torque, sizeof tq);
            tq[i] = bad[b];
            memcpy(&before, &p, sizeof p);
            CHECK(cspr_plant_step(&p, tq, 5e-4) == CSPR_INVALID_INPUT, "torque %g on %d", bad[b], i);
            CHECK(memcmp(&before, &p, sizeof p) == 0, "state changed on bad torque %g on %d", bad[b], i);
        }
    const double bad_dt[4] = {0.0, -1e-3, NAN, INFINITY};
    for (int b = 0; b < 4; ++b) {
        memcpy(&before, &p, sizeof p);
        CHECK(cspr_plant_step(&p, torque, bad_dt[b]) == CSPR_INVALID_INPUT, "dt %g", bad_dt[b]);
        CHECK(memcmp(&before, &p, sizeof p) == 0, "state changed on dt %g", bad_dt[b]);
    }
    CHECK(cspr_plant_step(NULL, torque, 5e-4) == CSPR_INVALID_INPUT, "NULL plant");
    CHECK(cspr_plant_step(&p, NULL, 5e-4) == CSPR_INVALID_INPUT, "NULL torque");
    /* init */
    cspr_plant q;
    double tneg[8];
    memcpy(tneg, t0, sizeof tneg);
    tneg[3] = -1.0;
    CHECK(cspr_plant_init(&q, &md, HOME, tneg, 2) == CSPR_INVALID_INPUT, "negative t0");
    tneg[3] = NAN;
    CHECK(cspr_plant_init(&q, &md, HOME, tneg, 2) == CSPR_INVALID_INPUT, "NaN t0");
    const double xnan[6] = {0, 0, NAN, 0, 0, 0};
    CHECK(cspr_plant_init(&q, &md, xnan, t0, 2) == CSPR_INVALID_INPUT, "NaN pose");
    CHECK(cspr_plant_init(&q, &md, HOME, t0, 0) == CSPR_INVALID_INPUT, "0 substeps");
    CHECK(cspr_plant_init(&q, &md, HOME, t0, 65) == CSPR_INVALID_INPUT, "65 substeps");
    cspr_robot_model bm = md;
    bm.cable_EA = 0.0;
    CHECK(cspr_plant_init(&q, &bm, HOME, t0, 2) == CSPR_INVALID_INPUT, "EA 0");
}

/* ==== 6. controller ============================================================================================ */
static int tensions_in_bounds(const cspr_robot_model *md, const double *t)
{
    for (int i = 0; i < md->m; ++i)
        if (!(t[i] >= md->t_min[i] && t[i] <= md->t_max[i])) return 0;
    return 1;
}

static void test_controller_init(void)
{
    cspr_robot_model md;
    cogiro_model(&md);
    cspr_controller_config cfg, bad;
    cspr_controller_default_config(&cfg);
    cspr_controller c;
    CHECK(cspr_controller_init(&c, &md, &cfg) == CSPR_OK, "defaults");
    {
        /* a robot the controller's TD cannot run (degree of redundancy != 2) is refused at init, clearly */
        cspr_robot_model m7 = md;
        m7.m = 7;
        CHECK(cspr_robot_model_check(&m7) == CSPR_OK, "a 7-cable model is a valid model");
        CHECK(cspr_controller_init(&c, &m7, &cfg) == CSPR_UNSUPPORTED, "m = 7 refused as unsupported");
        CHECK(strstr(cspr_status_message(CSPR_UNSUPPORTED), "m = 8") != NULL, "the status says why");
        CHECK(cspr_controller_init(&c, &md, &cfg) == CSPR_OK, "m = 8 accepted again");
    }
    const double bad_vals[3] = {-1.0, NAN, INFINITY};
    int rejected = 0, tried = 0;
    for (int v = 0; v < 3; ++v)
        for (int j = 0; j < 6; ++j) {
            double *fields[4];
            for (int f = 0; f < 4; ++f) {
                bad = cfg;
                fields[0] = bad.kp, fields[1] = bad.ki, fields[2] = bad.kd, fields[3] = bad.integral_limit;
                fields[f][j] = bad_vals[v];
                ++tried;
                if (cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT) ++rejected;
                else fprintf(stderr, "gain %d[%d] = %g accepted\n", f, j, bad_vals[v]);
            }
        }
    CHECK(rejected == tried, "%d of %d bad gains rejected", rejected, tried);
    const double bad_dt[5] = {0.0, -5e-4, NAN, INFINITY, -INFINITY};
    for (int k = 0; k < 5; ++k) {
        bad = cfg;
        bad.dt = bad_dt[k];
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "dt %g", bad_dt[k]);
    }
    const double bad_pos[4] = {0.0, -1.0, NAN, INFINITY};
    for (int k = 0; k < 4; ++k) {
        bad = cfg;
        bad.derivative_cutoff_hz = bad_pos[k];
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "cutoff %g", bad_pos[k]);
        bad = cfg;
        bad.friction_epsilon = bad_pos[k];
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "friction epsilon %g", bad_pos[k]);
        bad = cfg;
        bad.stretch_cutoff_hz = bad_pos[k];
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "stretch cutoff %g", bad_pos[k]);
        bad = cfg;
        bad.friction_error_gain = bad_pos[k] == 0.0 ? -1e-9 : bad_pos[k]; /* 0 is allowed */
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "friction error gain %g",
              bad.friction_error_gain);
    }
    bad = cfg;
    bad.friction_error_gain = 0.0;
    CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_OK, "friction error gain 0");
    const double bad_share[4] = {-1e-9, 10.5, NAN, INFINITY}; /* motor_side_limit: [0, 10] x F_s */
    for (int k = 0; k < 4; ++k) {
        bad = cfg;
        bad.motor_side_limit = bad_share[k];
        CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_INVALID_INPUT, "motor-side limit %g", bad_share[k]);
    }
    bad = cfg;
    bad.motor_side_limit = 0.0;
    CHECK(cspr_controller_init(&c, &md, &bad) == CSPR_OK, "motor-side limit 0 (off)");
    /* bad models */
    cspr_robot_model bm = md;
    bm.m = 5;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "m = 5");
    bm = md;
    bm.m = 17;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "m = 17");
    const double bad_mass[4] = {0.0, -91.0, NAN, INFINITY};
    for (int k = 0; k < 4; ++k) {
        bm = md;
        bm.mass = bad_mass[k];
        CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "mass %g", bad_mass[k]);
    }
    bm = md;
    bm.t_min[2] = bm.t_max[2];
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "t_min = t_max");
    bm = md;
    bm.t_min[5] = 6000.0;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "t_min > t_max");
    bm = md;
    bm.r[1] = 0.0;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "r = 0");
    bm = md;
    bm.a[4][1] = NAN;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "NaN frame point");
    bm = md;
    bm.inertia_com[4] = 0.0;
    CHECK(cspr_controller_init(&c, &bm, &cfg) == CSPR_INVALID_INPUT, "zero inertia");
    CHECK(cspr_controller_init(NULL, &md, &cfg) == CSPR_INVALID_INPUT, "NULL controller");
    CHECK(cspr_controller_init(&c, NULL, &cfg) == CSPR_INVALID_INPUT, "NULL model");
    CHECK(cspr_controller_init(&c, &md, NULL) == CSPR_INVALID_INPUT, "NULL config");
    printf("controller init: %d bad gains, dt, filters and 11 bad models rejected\n", tried);
}

/* A controller holding the static tensions at HOME, as cspr_sim_init leaves it. */
static void seeded_controller(cspr_controller *c, cspr_robot_model *md, double t0[8])
{
    cogiro_model(md);
    cspr_controller_config cfg;
    cspr_controller_default_config(&cfg);
    CHECK(cspr_controller_init(c, md, &cfg) == CSPR_OK, "init");
    static_td(md, HOME, t0);
    cspr_controller_reset(c, t0);
}

static void home_input(const cspr_robot_model *md, cspr_controller_input *in)
{
    memset(in, 0, sizeof *in);
    memcpy(in->x_d, HOME, sizeof HOME);
    double z[6] = {0}, qd[8], qdd[8];
    cspr_inverse_kinematics_joint(md, HOME, z, z, in->q_meas, qd, qdd, NULL);
    in->integrate = 1;
}

static void test_controller_bad_input(void)
{
    cspr_robot_model md;
    cspr_controller c;
    double t0[8];
    seeded_controller(&c, &md, t0);
    cspr_controller_input in;
    cspr_controller_output out;
    home_input(&md, &in);
    /* a few good ticks first */
    for (int k = 0; k < 10; ++k) CHECK(cspr_controller_step(&c, &in, &out) == CSPR_OK, "good tick");
    double t_prev[8];
    memcpy(t_prev, out.tensions, sizeof t_prev);
    CHECK(tensions_in_bounds(&md, t_prev), "good tick in bounds");
    /* non-finite x_d, xd_d, xdd_d, q_meas: CSPR_INVALID_INPUT, the held (admissible) tensions, their torques */
    for (int which = 0; which < 4; ++which)
        for (int j = 0; j < 6; j += 5) {
            cspr_controller_input bad = in;
            double *arr = which == 0 ? bad.x_d : which == 1 ? bad.xd_d : which == 2 ? bad.xdd_d : bad.q_meas;
            arr[j] = (j == 0) ? NAN : INFINITY;
            memset(&out, 0, sizeof out);
            CHECK(cspr_controller_step(&c, &bad, &out) == CSPR_INVALID_INPUT, "input %d[%d]", which, j);
            CHECK(tensions_in_bounds(&md, out.tensions), "held tensions out of bounds (input %d)", which);
            CHECK(maxdiff(out.tensions, t_prev, 8) == 0.0, "not the last admissible tensions (input %d)", which);
            int torque_ok = 1;
            for (int i = 0; i < 8; ++i) torque_ok &= isfinite(out.torque[i]) && fabs(out.torque[i]) <= md.torque_max[i];
            CHECK(torque_ok, "held torques (input %d)", which);
        }
    /* the controller recovers on good input */
    CHECK(cspr_controller_step(&c, &in, &out) == CSPR_OK && tensions_in_bounds(&md, out.tensions), "recovers");
    memcpy(t_prev, out.tensions, sizeof t_prev);

    /* Held torques must not depend on what the caller's output buffer held before the call (regression: the
     * bad-input paths used to reach the winch feedforward before the inverse kinematics had written out->qd_d /
     * out->qdd_d, i.e. stale or, in cspr_sim_step, uninitialised memory). Expected: the torques of the held
     * tensions, r t_last (+ at most F_s from the dry-friction term). */
    const double junk[2] = {NAN, 1.0e6};
    for (int v = 0; v < 2; ++v)
        for (int kind = 0; kind < 3; ++kind) { /* NaN x_d, NaN q_meas, a cable of zero length (IK stops midway) */
            cspr_controller_input bad = in;
            if (kind == 0) bad.x_d[2] = NAN;
            if (kind == 1) bad.q_meas[3] = NAN;
            if (kind == 2)
                for (int j = 0; j < 3; ++j) bad.x_d[j] = COGIRO_A[5][j] - COGIRO_B[5][j];
            for (int i = 0; i < CSPR_MAX_CABLES; ++i) out.qd_d[i] = out.qdd_d[i] = out.q_d[i] = out.dq[i] = junk[v];
            const cspr_status want = kind == 2 ? CSPR_DEGENERATE_GEOMETRY : CSPR_INVALID_INPUT;
            CHECK(cspr_controller_step(&c, &bad, &out) == want, "bad input %d", kind);
            double worst = 0.0;
            int finite = 1;
            for (int i = 0; i < 8; ++i) {
                finite &= isfinite(out.torque[i]);
                worst = fmax(worst, fabs(out.torque[i] - md.r[i] * out.tensions[i]));
            }
            CHECK(finite && worst <= md.dry[0] + 1e-12,
                  "bad input %d: torques depend on the caller's stale output (= %g): |torque - r t_held| up to %g "
                  "N m, finite %d",
                  kind, junk[v], worst, finite);
            CHECK(maxdiff(out.tensions, t_prev, 8) == 0.0, "bad input %d: not the held tensions", kind);
        }

    /* A controller used right after cspr_controller_init (no reset) must hold admissible tensions too (regression:
     * they used to be zeros, below t_min, while controller.h promises tensions "always in [t_min, t_max]"). */
    cspr_controller fresh;
    cspr_controller_config cfg;
    cspr_controller_default_config(&cfg);
    CHECK(cspr_controller_init(&fresh, &md, &cfg) == CSPR_OK, "init");
    cspr_controller_input bad = in;
    bad.x_d[0] = NAN;
    memset(&out, 0, sizeof out);
    CHECK(cspr_controller_step(&fresh, &bad, &out) == CSPR_INVALID_INPUT, "NaN x_d on a fresh controller");
    CHECK(tensions_in_bounds(&md, out.tensions),
          "fresh controller (init, no reset) holds tensions %g..%g N outside [t_min, t_max] on bad input",
          out.tensions[0], out.tensions[7]);
}

static void test_controller_random(int count)
{
    cspr_robot_model md;
    cspr_controller c;
    double t0[8];
    seeded_controller(&c, &md, t0);
    int n_ok = 0, n_pid_dropped = 0, n_hold = 0, n_rejected = 0, n_invalid = 0, bad_bounds = 0, bad_policy = 0;
    int n_scaled = 0;
    int bad_torque = 0, bad_residual = 0;
    double t_prev[8], alpha_prev = 1.0;
    memcpy(t_prev, t0, sizeof t_prev);
    double worst_res = 0.0;
    for (int k = 0; k < count; ++k) {
        cspr_controller_input in;
        memset(&in, 0, sizeof in);
        const int kind = k % 8;
        /* poses over the whole pose box (many statically infeasible), random motion */
        in.x_d[0] = uniform(-7.0, 7.0), in.x_d[1] = uniform(-5.0, 5.0), in.x_d[2] = uniform(0.0, 5.0);
        in.x_d[3] = uniform(-0.6, 0.6), in.x_d[4] = uniform(-0.6, 0.6), in.x_d[5] = uniform(-1.0, 1.0);
        for (int j = 0; j < 6; ++j) {
            in.xd_d[j] = uniform(-1.0, 1.0);
            in.xdd_d[j] = uniform(-2.0, 2.0);
        }
        if (kind <= 2) { /* central region, slow: mostly feasible */
            in.x_d[0] *= 0.3, in.x_d[1] *= 0.3, in.x_d[2] = uniform(1.5, 3.0);
            for (int j = 0; j < 6; ++j) in.xd_d[j] *= 0.2, in.xdd_d[j] *= 0.2;
        }
        if (kind == 3) /* unreachable accelerations: the feedforward alone is infeasible */
            for (int j = 0; j < 6; ++j) in.xdd_d[j] = uniform(-1.0, 1.0) * (k % 16 == 3 ? 1e7 : 1e3);
        if (kind == 6) { /* a cable of zero length: no W */
            for (int j = 0; j < 3; ++j) in.x_d[j] = COGIRO_A[k % 8][j] - COGIRO_B[k % 8][j];
            in.x_d[3] = in.x_d[4] = in.x_d[5] = 0.0;
        }
        double qd[8], qdd[8];
        if (cspr_inverse_kinematics_joint(&md, in.x_d, in.xd_d, in.xdd_d, in.q_meas, qd, qdd, NULL) != CSPR_OK)
            for (int i = 0; i < 8; ++i) in.q_meas[i] = 0.0;
        /* joint errors: 0.01 mm of cable, 1 cm (PID forces of ~kN) or 0.5 m */
        const double err = (kind == 4 ? 0.5 : kind == 5 ? 0.01 : 1e-5) / md.r[0];
        for (int i = 0; i < 8; ++i) in.q_meas[i] += uniform(-err, err);
        if (kind == 7) { /* non-finite input somewhere */
            const int w = (k / 8) % 4;
            double *arr = w == 0 ? in.x_d : w == 1 ? in.xd_d : w == 2 ? in.xdd_d : in.q_meas;
            arr[(k / 32) % 6] = (k % 3) ? NAN : -INFINITY;
        }
        in.integrate = (k % 5) != 0;
        if (k % 3 != 0) cspr_controller_reset(&c, t_prev), alpha_prev = 1.0; /* else keep filters, integrator */
        cspr_controller_output out;
        memset(&out, 0, sizeof out);
        const cspr_status st = cspr_controller_step(&c, &in, &out);
        if (!tensions_in_bounds(&md, out.tensions)) ++bad_bounds;
        for (int i = 0; i < 8; ++i)
            if (!isfinite(out.torque[i]) || fabs(out.torque[i]) > md.torque_max[i]) ++bad_torque;
        if (st == CSPR_INVALID_INPUT) ++n_invalid;
        if ((kind == 7) != (st == CSPR_INVALID_INPUT)) ++bad_policy;
        if (kind == 6 && st != CSPR_DEGENERATE_GEOMETRY) ++bad_policy;
        if (st != CSPR_OK) {
            ++n_rejected;
            if (maxdiff(out.tensions, t_prev, 8) != 0.0) ++bad_policy;
            continue;
        }
        if (out.faults & CSPR_CTRL_FAULT_TD_FAILED) {
            if (cspr_status_is_success(out.td_status)) ++bad_policy;
            const int dropped = (out.faults & CSPR_CTRL_FAULT_PID_DROPPED) != 0;
            const int hold = (out.faults & CSPR_CTRL_FAULT_TD_HOLD) != 0;
            if (dropped == hold) ++bad_policy; /* exactly one of the two */
            if (out.faults & CSPR_CTRL_FAULT_PID_SCALED) ++bad_policy; /* a scaled PID is not a failure */
            if (dropped) {
                ++n_pid_dropped;
                if (maxdiff(out.f, out.f_ff, 6) != 0.0) ++bad_policy;
            }
            if (hold) {
                ++n_hold;
                if (maxdiff(out.tensions, t_prev, 8) != 0.0) ++bad_policy;
            }
        } else if (out.faults & CSPR_CTRL_FAULT_PID_SCALED) {
            /* saturated correction: f = f_ff + alpha f_PID with 0 < alpha < 1, admissible; f_ff + f_PID infeasible,
             * or feasible again while alpha returns to 1 (at most CSPR_PID_ALPHA_RATE above the previous tick's) */
            ++n_scaled;
            if (!(out.pid_scale > 0.0 && out.pid_scale < 1.0)) ++bad_policy;
            if (cspr_status_is_success(out.td_status) && !(out.pid_scale <= alpha_prev + 0.01 + 1e-12)) ++bad_policy;
            if (!(out.motor_side_scale >= 0.0 && out.motor_side_scale <= 1.0)) ++bad_policy;
        } else {
            ++n_ok;
            if (!cspr_status_is_success(out.td_status)) ++bad_policy;
            if (out.faults & (CSPR_CTRL_FAULT_PID_DROPPED | CSPR_CTRL_FAULT_TD_HOLD)) ++bad_policy;
        }
        /* the motor-side share only with a scaled PID, never above the winch's dry friction, and (with the friction
         * feedforward, as here) never taking the cable's expected tension t + tau / r out of [t_min, t_max] */
        for (int i = 0; i < 8; ++i) {
            const double t_exp = out.tensions[i] + out.motor_side[i] / md.r[i];
            if (fabs(out.motor_side[i]) > md.dry[i] + 1e-12 ||
                (out.motor_side[i] != 0.0 && !(out.faults & CSPR_CTRL_FAULT_PID_SCALED)) ||
                t_exp < md.t_min[i] - 1e-9 || t_exp > md.t_max[i] + 1e-9)
                ++bad_policy;
        }
        if (!(out.faults & CSPR_CTRL_FAULT_TD_HOLD)) {
            /* W(x_d) t = f */
            double W[48];
            cspr_wrench_matrix(&md.a[0][0], &md.b[0][0], 8, in.x_d, W, NULL);
            double r = 0.0, sc = 1.0;
            for (int j = 0; j < 6; ++j) {
                double acc = 0.0;
                for (int i = 0; i < 8; ++i) acc += W[j * 8 + i] * out.tensions[i];
                r = fmax(r, fabs(acc - out.f[j]));
                sc = fmax(sc, fabs(out.f[j]));
            }
            worst_res = fmax(worst_res, r / sc);
            if (r / sc > 1e-8) ++bad_residual;
        }
        memcpy(t_prev, out.tensions, sizeof t_prev);
        alpha_prev = out.pid_scale; /* the controller's own memory of it */
    }
    CHECK(bad_bounds == 0, "%d ticks with commanded tensions outside [t_min, t_max]", bad_bounds);
    CHECK(bad_torque == 0, "%d non-finite or over-limit torques", bad_torque);
    CHECK(bad_policy == 0, "%d ticks breaking the failure policy", bad_policy);
    CHECK(bad_residual == 0, "%d ticks with W t != f (worst %.3g)", bad_residual, worst_res);
    CHECK(n_ok > count / 10 && n_pid_dropped > 0 && n_hold > 0 && n_rejected > 0 && n_scaled > 0,
          "all branches: ok %d scaled %d dropped %d hold %d rejected %d", n_ok, n_scaled, n_pid_dropped, n_hold,
          n_rejected);
    printf("controller random (%d ticks): TD ok %d, PID dropped %d, held %d, rejected input/pose %d (invalid %d); "
           "tensions always in bounds, worst residual %.2g\n",
           count, n_ok, n_pid_dropped, n_hold, n_rejected, n_invalid, worst_res);
}

/* The failure policy on a designed case: a static feasible pose with a 1 m joint error (PID wrench infeasible,
 * feedforward feasible) and then an unreachable acceleration (both infeasible). */
static void test_controller_policy(void)
{
    cspr_robot_model md;
    cspr_controller c;
    double t0[8];
    seeded_controller(&c, &md, t0);
    cspr_controller_input in;
    cspr_controller_output out;
    home_input(&md, &in);
    CHECK(cspr_controller_step(&c, &in, &out) == CSPR_OK && out.faults == 0, "good tick, faults %d", out.faults);
    double t_good[8];
    memcpy(t_good, out.tensions, sizeof t_good);
    cspr_controller_input big = in;
    for (int i = 0; i < 8; ++i) big.q_meas[i] += ((i % 2) ? 1.0 : -1.0) * 0.5 / md.r[i];
    CHECK(cspr_controller_step(&c, &big, &out) == CSPR_OK, "PID-infeasible tick");
    CHECK((out.faults & CSPR_CTRL_FAULT_TD_FAILED) && (out.faults & CSPR_CTRL_FAULT_PID_DROPPED) &&
              !(out.faults & CSPR_CTRL_FAULT_TD_HOLD),
          "faults %d", out.faults);
    CHECK(tensions_in_bounds(&md, out.tensions), "dropped-PID tensions in bounds");
    CHECK(maxdiff(out.f, out.f_ff, 6) == 0.0, "f = f_ff after dropping the PID");
    memcpy(t_good, out.tensions, sizeof t_good);
    {
        /* a correction a little too large: scaled down, not dropped, no failure (the motion goes on) */
        cspr_controller cs;
        cspr_robot_model ms;
        double ts[8];
        seeded_controller(&cs, &ms, ts);
        cspr_controller_step(&cs, &in, &out);
        double scale_seen = 1.0;
        int scaled_ok = 0;
        for (double e = 0.002; e < 0.5 && !scaled_ok; e *= 1.3) {
            cspr_controller_input mid = in;
            for (int i = 0; i < 8; ++i) mid.q_meas[i] += ((i % 2) ? 1.0 : -1.0) * e / ms.r[i];
            cspr_controller_reset(&cs, ts);
            cspr_controller_step(&cs, &mid, &out);
            if (out.faults & CSPR_CTRL_FAULT_PID_SCALED) {
                scaled_ok = !(out.faults & CSPR_CTRL_FAULT_TD_FAILED) && tensions_in_bounds(&ms, out.tensions);
                scale_seen = out.pid_scale;
            }
        }
        CHECK(scaled_ok && scale_seen > 0.0 && scale_seen < 1.0, "PID scaled by %g without a TD failure", scale_seen);
        /* the remainder (1 - alpha) f_PID at the motors: W (tau / r) = beta (1 - alpha) f_PID, |tau_i| <= F_s,i,
         * and it is in the torque (torque - r t - tau is the winch feedforward alone, the same without the share) */
        const double alpha = out.pid_scale, beta = out.motor_side_scale;
        double W[48], res = 0.0, sc = 1.0, worst_tau = 0.0;
        cspr_wrench_matrix(&ms.a[0][0], &ms.b[0][0], 8, in.x_d, W, NULL);
        for (int j = 0; j < 6; ++j) {
            double acc = 0.0;
            for (int i = 0; i < 8; ++i) acc += W[j * 8 + i] * out.motor_side[i] / ms.r[i];
            const double f_pid = (out.f[j] - out.f_ff[j]) / alpha;
            res = fmax(res, fabs(acc - beta * (1.0 - alpha) * f_pid));
            sc = fmax(sc, fabs(f_pid));
        }
        double max_tau = 0.0;
        for (int i = 0; i < 8; ++i) {
            worst_tau = fmax(worst_tau, fabs(out.motor_side[i]) - ms.dry[i]);
            max_tau = fmax(max_tau, fabs(out.motor_side[i]));
        }
        CHECK(beta > 0.0 && beta <= 1.0 && res / sc < 1e-9 && worst_tau <= 1e-12,
              "motor-side share: beta %g, wrench residual %.3g, |tau| - F_s up to %.3g N m", beta, res / sc, worst_tau);
        const cspr_controller_output with = out;
        cspr_controller_config off = cs.cfg;
        off.motor_side_limit = 0.0;
        CHECK(cspr_controller_init(&cs, &ms, &off) == CSPR_OK, "init without the motor-side share");
        cspr_controller_reset(&cs, ts);
        cspr_controller_step(&cs, &in, &out);
        cspr_controller_input same = in;
        for (int i = 0; i < 8; ++i) same.q_meas[i] = with.q_d[i] - with.dq[i]; /* the scaled tick's measurement */
        cspr_controller_reset(&cs, ts);
        cspr_controller_step(&cs, &same, &out);
        double worst_ff = 0.0, any = 0.0;
        for (int i = 0; i < 8; ++i) {
            any = fmax(any, fabs(out.motor_side[i]));
            const double ff_with = with.torque[i] - ms.r[i] * with.tensions[i] - with.motor_side[i];
            const double ff_without = out.torque[i] - ms.r[i] * out.tensions[i];
            worst_ff = fmax(worst_ff, fabs(ff_with - ff_without));
        }
        CHECK(any == 0.0 && out.motor_side_scale == 0.0 && (out.faults & CSPR_CTRL_FAULT_PID_SCALED) &&
                  worst_ff < 1e-9,
              "motor_side_limit 0: no share (max %g N m), winch feedforward differs by %.3g N m", any, worst_ff);
        printf("failure policy: PID scaled to %.4f, %.3f of the remainder at the motors (max %.3f N m of F_s %.1f N m)\n",
               alpha, beta, max_tau, ms.dry[0]);
    }
    cspr_controller_input acc = in;
    acc.xdd_d[2] = -50.0; /* 5 g downwards: the cables would have to push */
    CHECK(cspr_controller_step(&c, &acc, &out) == CSPR_OK, "infeasible tick");
    CHECK((out.faults & CSPR_CTRL_FAULT_TD_FAILED) && (out.faults & CSPR_CTRL_FAULT_TD_HOLD), "faults %d", out.faults);
    CHECK(maxdiff(out.tensions, t_good, 8) == 0.0, "held the last admissible tensions");
    int nonneg = 1;
    for (int i = 0; i < 8; ++i) nonneg &= out.tensions[i] >= md.t_min[i];
    CHECK(nonneg, "held tensions below t_min");
}

/* The overrun rule: a tick that runs past its next deadlines makes the loop skip them (counted), never run the
 * missed ticks back to back. One tick of a 1 kHz loop stalls for 10.5 ms. */
typedef struct {
    int64_t start_ns[64];
    int n;
} stall_ctx;

static int stall_tick(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns)
{
    (void)period_ns, (void)prev_compute_ns;
    stall_ctx *s = ctx;
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    s->start_ns[k] = (int64_t)now.tv_sec * 1000000000LL + now.tv_nsec;
    s->n = (int)k + 1;
    if (k == 5) {
        const struct timespec stall = {0, 10500000};
        nanosleep(&stall, NULL);
    }
    return k + 1 >= 40;
}

static void test_rt_overrun_skips(void)
{
    cspr_rt_loop loop;
    memset(&loop, 0, sizeof loop);
    stall_ctx s;
    memset(&s, 0, sizeof s);
    const cspr_rt_config cfg = {1000.0, 0, -1, 0};
    CHECK(cspr_rt_loop_start(&loop, &cfg, stall_tick, &s) == CSPR_OK, "loop start");
    cspr_rt_loop_join(&loop);
    CHECK(s.n == 40, "40 ticks (%d)", s.n);
    CHECK(loop.report.overruns >= 1 && loop.report.skipped >= 9, "overruns %lld, skipped deadlines %lld (>= 9)",
          (long long)loop.report.overruns, (long long)loop.report.skipped);
    /* after the stall: no burst. Back to back (< 0.2 ms apart) would be ~10 ticks under the old rule. */
    int burst = 0;
    for (int k = 7; k < 20; ++k)
        if (s.start_ns[k] - s.start_ns[k - 1] < 200000) ++burst;
    CHECK(burst <= 2, "%d ticks back to back after the stall", burst);
    /* the ticks stay on the original grid of 1 ms deadlines (start - first start close to a whole ms) */
    /* tick 6 starts on a deadline of the grid (a whole number of ms after tick 0, give or take both ticks' wake-up
     * latency), the first free one after the stall ends at 5 + 10.5 ms: about 16 ms, not 15.5 (right after it) */
    const double after = (double)(s.start_ns[6] - s.start_ns[0]) / 1e6;
    CHECK(after > 15.4 && fabs(after - round(after)) < 0.35,
          "tick 6 started %.2f ms after tick 0 (the next free deadline after 5 + 10.5 ms: about 16)", after);
}

int main(int argc, char **argv)
{
    const int count = (argc > 1) ? atoi(argv[1]) : 20000;
    test_rotation_helpers();
    test_angular_velocity();
    test_inverse_dynamics();
    test_joint_ik();
    test_plant_static_hold();
    test_plant_conservative();
    test_plant_slack();
    test_plant_vector_is_scalar();
    test_interval_clock();
    test_plant_stiction();
    test_plant_encoders();
    test_plant_bad_input();
    test_controller_init();
    test_controller_bad_input();
    test_controller_policy();
    test_controller_random(count);
    test_rt_overrun_skips();
    return test_summary();
}
