/* Inverse kinematics, wrench matrix and static wrench (point-exit cable model). See cspr/kinematics.h. */
#include "cspr/kinematics.h"

#include <math.h>
#include <stddef.h>

#include "rotation.h"

/* Below this length [m] a cable direction is undefined. */
#define MIN_CABLE_LENGTH_M 1e-9

void cspr_rotation_xyz(double phi, double theta, double psi, double R[9])
{
    /* Rx(phi) Ry(theta) Rz(psi) */
    rotation_xyz_cs(cos(phi), sin(phi), cos(theta), sin(theta), cos(psi), sin(psi), R);
}

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* Platform attachment point in the base frame, p + R b [m], and the cable vector a - (p + R b). */
static void cable_vector(const double *a, const double *b, const double R[9], const double pose[6], double rb[3],
                         double l[3])
{
    for (int r = 0; r < 3; ++r) {
        rb[r] = R[3 * r] * b[0] + R[3 * r + 1] * b[1] + R[3 * r + 2] * b[2];
        l[r] = a[r] - (pose[r] + rb[r]);
    }
}

cspr_status cspr_cable_lengths(const double *a, const double *b, int m, const double pose[6], double *lengths)
{
    if (!a || !b || !pose || !lengths || m < 1 || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    if (!all_finite(pose, 6) || !all_finite(a, 3 * m) || !all_finite(b, 3 * m)) return CSPR_INVALID_INPUT;
    double R[9], rb[3], l[3];
    cspr_rotation_xyz(pose[3], pose[4], pose[5], R);
    for (int i = 0; i < m; ++i) {
        cable_vector(a + 3 * i, b + 3 * i, R, pose, rb, l);
        lengths[i] = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    }
    return CSPR_OK;
}

cspr_status cspr_wrench_matrix(const double *a, const double *b, int m, const double pose[6], double *W, double *lengths)
{
    if (!a || !b || !pose || !W || m < 1 || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    if (!all_finite(pose, 6) || !all_finite(a, 3 * m) || !all_finite(b, 3 * m)) return CSPR_INVALID_INPUT;
    double R[9], rb[3], l[3];
    cspr_rotation_xyz(pose[3], pose[4], pose[5], R);
    for (int i = 0; i < m; ++i) {
        cable_vector(a + 3 * i, b + 3 * i, R, pose, rb, l);
        const double L = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
        if (!(L > MIN_CABLE_LENGTH_M)) return CSPR_DEGENERATE_GEOMETRY;
        if (lengths) lengths[i] = L;
        const double u0 = l[0] / L, u1 = l[1] / L, u2 = l[2] / L;
        W[0 * m + i] = u0;
        W[1 * m + i] = u1;
        W[2 * m + i] = u2;
        /* moment about the platform reference point: (R b_i) x u_i */
        W[3 * m + i] = rb[1] * u2 - rb[2] * u1;
        W[4 * m + i] = rb[2] * u0 - rb[0] * u2;
        W[5 * m + i] = rb[0] * u1 - rb[1] * u0;
    }
    return CSPR_OK;
}

cspr_status cspr_static_wrench(double mass, const double com[3], const double pose[6], const double gravity[3], double f[6])
{
    if (!com || !pose || !gravity || !f) return CSPR_INVALID_INPUT;
    if (!isfinite(mass) || mass < 0.0 || !all_finite(com, 3) || !all_finite(pose, 6) || !all_finite(gravity, 3))
        return CSPR_INVALID_INPUT;
    double R[9], rc[3];
    cspr_rotation_xyz(pose[3], pose[4], pose[5], R);
    for (int r = 0; r < 3; ++r) rc[r] = R[3 * r] * com[0] + R[3 * r + 1] * com[1] + R[3 * r + 2] * com[2];
    const double F[3] = {mass * gravity[0], mass * gravity[1], mass * gravity[2]}; /* weight [N] */
    /* the cables balance the weight: f = -[F ; (R c) x F] */
    f[0] = -F[0];
    f[1] = -F[1];
    f[2] = -F[2];
    f[3] = -(rc[1] * F[2] - rc[2] * F[1]);
    f[4] = -(rc[2] * F[0] - rc[0] * F[2]);
    f[5] = -(rc[0] * F[1] - rc[1] * F[0]);
    return CSPR_OK;
}
