/* Private: quaternions and XYZ Euler angles (R = Rx(phi) Ry(theta) Rz(psi)), inline. */
#ifndef CSPR_ROTATION_H
#define CSPR_ROTATION_H

#include <math.h>

/* R = Rx(phi) Ry(theta) Rz(psi) from the cosines and sines of the three angles (c1 = cos phi, s1 = sin phi, ...):
 * callers that already hold some of them (inverse dynamics) do not evaluate the trig twice. */
static inline void rotation_xyz_cs(double c1, double s1, double c2, double s2, double c3, double s3, double R[9])
{
    R[0] = c2 * c3;
    R[1] = -c2 * s3;
    R[2] = s2;
    R[3] = c1 * s3 + s1 * s2 * c3;
    R[4] = c1 * c3 - s1 * s2 * s3;
    R[5] = -s1 * c2;
    R[6] = s1 * s3 - c1 * s2 * c3;
    R[7] = s1 * c3 + c1 * s2 * s3;
    R[8] = c1 * c2;
}

/* q = qx(phi) * qy(theta) * qz(psi), (w, x, y, z) */
static inline void quat_from_euler_xyz(double phi, double theta, double psi, double q[4])
{
    const double cx = cos(0.5 * phi), sx = sin(0.5 * phi);
    const double cy = cos(0.5 * theta), sy = sin(0.5 * theta);
    const double cz = cos(0.5 * psi), sz = sin(0.5 * psi);
    /* qx * qy */
    const double w1 = cx * cy, x1 = sx * cy, y1 = cx * sy, z1 = sx * sy;
    /* (qx qy) * qz, qz = (cz, 0, 0, sz) */
    q[0] = w1 * cz - z1 * sz;
    q[1] = x1 * cz + y1 * sz;
    q[2] = y1 * cz - x1 * sz;
    q[3] = z1 * cz + w1 * sz;
}

static inline void quat_to_matrix(const double q[4], double R[9])
{
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1.0 - 2.0 * (y * y + z * z);
    R[1] = 2.0 * (x * y - w * z);
    R[2] = 2.0 * (x * z + w * y);
    R[3] = 2.0 * (x * y + w * z);
    R[4] = 1.0 - 2.0 * (x * x + z * z);
    R[5] = 2.0 * (y * z - w * x);
    R[6] = 2.0 * (x * z - w * y);
    R[7] = 2.0 * (y * z + w * x);
    R[8] = 1.0 - 2.0 * (x * x + y * y);
}

/* q <- exp(omega dt / 2) * q (omega in the base frame [rad/s]), renormalised */
static inline void quat_integrate_world(double q[4], const double omega[3], double dt)
{
    const double wx = omega[0] * dt, wy = omega[1] * dt, wz = omega[2] * dt;
    const double angle = sqrt(wx * wx + wy * wy + wz * wz);
    double dw, dx, dy, dz;
    if (angle < 1e-12) {
        dw = 1.0, dx = 0.5 * wx, dy = 0.5 * wy, dz = 0.5 * wz;
    } else if (angle < 1e-3) {
        /* a substep turns the platform by ~1e-4 rad: the series of cos(a/2) and sin(a/2)/a to a^4, whose first
         * omitted terms (a^6/46080, a^6/645120) are below 2.2e-23 -- 1e-7 of an ulp of 1 -- cost less than sin and
         * cos; within 2 ulp of them (3.3e-16 on the quaternion over 0 < a < 1e-3) */
        const double a2 = angle * angle;
        dw = 1.0 - a2 * (1.0 / 8.0) + a2 * a2 * (1.0 / 384.0);
        const double s = 0.5 - a2 * (1.0 / 48.0) + a2 * a2 * (1.0 / 3840.0);
        dx = s * wx, dy = s * wy, dz = s * wz;
    } else {
        const double s = sin(0.5 * angle) / angle;
        dw = cos(0.5 * angle), dx = s * wx, dy = s * wy, dz = s * wz;
    }
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    double n0 = dw * w - dx * x - dy * y - dz * z;
    double n1 = dw * x + dx * w + dy * z - dz * y;
    double n2 = dw * y - dx * z + dy * w + dz * x;
    double n3 = dw * z + dx * y - dy * x + dz * w;
    const double n = 1.0 / sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3);
    q[0] = n0 * n, q[1] = n1 * n, q[2] = n2 * n, q[3] = n3 * n;
}

/* Euler angles of R = Rx(phi) Ry(theta) Rz(psi), theta in [-pi/2, pi/2] */
static inline void euler_xyz_from_matrix(const double R[9], double e[3])
{
    const double s = R[2] > 1.0 ? 1.0 : (R[2] < -1.0 ? -1.0 : R[2]);
    e[1] = asin(s);
    e[0] = atan2(-R[5], R[8]);
    e[2] = atan2(-R[1], R[0]);
}

/* Euler rates from the base-frame angular velocity, the inverse of eq. (19) (singular at theta = +-pi/2), from
 * R = Rx(phi) Ry(theta) Rz(psi) itself (theta in [-pi/2, pi/2], so cos theta >= 0): cos and sin of phi and theta
 * are entries of R, no trig evaluated */
static inline void euler_rates_from_omega_R(const double R[9], const double w[3], double rates[3])
{
    const double ct = sqrt(R[0] * R[0] + R[1] * R[1]), st = R[2];
    const double inv_ct = 1.0 / ct;
    const double cp = R[8] * inv_ct, sp = -R[5] * inv_ct;
    const double r3 = (-sp * w[1] + cp * w[2]) * inv_ct;
    const double r2 = cp * w[1] + sp * w[2];
    rates[2] = r3;
    rates[1] = r2;
    rates[0] = w[0] - st * r3;
}

#endif
