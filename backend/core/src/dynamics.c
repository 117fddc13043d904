/* Platform inverse dynamics with the COM offset (Newton-Euler about the COM, moments carried to P). */
#include "cspr/dynamics.h"

#include <math.h>

#include "cspr/kinematics.h"
#include "pose_motion.h"
#include "rotation.h"
#include "vec3.h"

/* S of eq. (19) from cos / sin of phi and theta. */
static inline void euler_rate_matrix_cs(double cp, double sp, double ct, double st, double S[9])
{
    S[0] = 1.0;
    S[1] = 0.0;
    S[2] = st;
    S[3] = 0.0;
    S[4] = cp;
    S[5] = -sp * ct;
    S[6] = 0.0;
    S[7] = sp;
    S[8] = cp * ct;
}

void cspr_euler_rate_matrix(double phi, double theta, double S[9])
{
    euler_rate_matrix_cs(cos(phi), sin(phi), cos(theta), sin(theta), S);
}

/* omega and alpha (eqs. (19)-(20)) from cos / sin of phi and theta, evaluated once by the caller. */
static inline void angular_velocity_acceleration_cs(double cp, double sp, double ct, double st, const double xd[6],
                                                    const double xdd[6], double omega[3], double alpha[3])
{
    const double pd = xd[3], td = xd[4], sd = xd[5];
    double S[9];
    euler_rate_matrix_cs(cp, sp, ct, st, S);
    mat3_vec(S, xd + 3, omega);
    /* alpha = S xdd + dS/dt xd */
    double a[3];
    mat3_vec(S, xdd + 3, a);
    const double Sd_col1[3] = {0.0, -sp * pd, cp * pd};
    const double Sd_col2[3] = {ct * td, -cp * ct * pd + sp * st * td, -sp * ct * pd - cp * st * td};
    for (int i = 0; i < 3; ++i) alpha[i] = a[i] + Sd_col1[i] * td + Sd_col2[i] * sd;
}

void cspr_angular_velocity_acceleration(const double x[6], const double xd[6], const double xdd[6], double omega[3],
                                        double alpha[3])
{
    angular_velocity_acceleration_cs(cos(x[3]), sin(x[3]), cos(x[4]), sin(x[4]), xd, xdd, omega, alpha);
}

void cspr_pose_motion_eval(const double x[6], const double xd[6], const double xdd[6], cspr_pose_motion *pm)
{
    /* the rotation and eqs. (19)-(20) share cos / sin of phi and theta */
    const double cp = cos(x[3]), sp = sin(x[3]), ct = cos(x[4]), st = sin(x[4]);
    rotation_xyz_cs(cp, sp, ct, st, cos(x[5]), sin(x[5]), pm->R);
    angular_velocity_acceleration_cs(cp, sp, ct, st, xd, xdd, pm->omega, pm->alpha);
}

void cspr_inverse_dynamics_pm(const cspr_robot_model *model, const cspr_pose_motion *pm, const double xdd[6],
                              double f[6])
{
    const double *R = pm->R, *omega = pm->omega, *alpha = pm->alpha;
    double rc[3];
    mat3_vec(R, model->com, rc);
    /* COM acceleration a_c = p'' + alpha x rc + omega x (omega x rc) [m/s^2] */
    double t1[3], t2[3], t3[3], ac[3];
    cross3(alpha, rc, t1);
    cross3(omega, rc, t2);
    cross3(omega, t2, t3);
    for (int i = 0; i < 3; ++i) ac[i] = xdd[i] + t1[i] + t3[i];
    /* cable force F = M (a_c - g) [N] */
    const double M = model->mass;
    double F[3];
    for (int i = 0; i < 3; ++i) F[i] = M * (ac[i] - model->gravity[i]);
    /* moment about the COM: I_c alpha + omega x I_c omega, I_c = R I_G R^T, applied through the platform frame
     * (I_c v = R (I_G (R^T v)): six matrix-vector products instead of the tensor's rotation and two; then about P:
     * + rc x F */
    double ab[3], wb[3], Iab[3], Iwb[3], Ia[3], Iw[3], wIw[3], rcF[3];
    mat3_tvec(R, alpha, ab);
    mat3_tvec(R, omega, wb);
    mat3_vec(model->inertia_com, ab, Iab);
    mat3_vec(model->inertia_com, wb, Iwb);
    mat3_vec(R, Iab, Ia);
    mat3_vec(R, Iwb, Iw);
    cross3(omega, Iw, wIw);
    cross3(rc, F, rcF);
    for (int i = 0; i < 3; ++i) {
        f[i] = F[i];
        f[3 + i] = Ia[i] + wIw[i] + rcF[i];
    }
}

cspr_status cspr_inverse_dynamics(const cspr_robot_model *model, const double x[6], const double xd[6],
                                  const double xdd[6], double f[6])
{
    for (int i = 0; i < 6; ++i)
        if (!isfinite(x[i]) || !isfinite(xd[i]) || !isfinite(xdd[i])) return CSPR_INVALID_INPUT;
    cspr_pose_motion pm;
    cspr_pose_motion_eval(x, xd, xdd, &pm);
    cspr_inverse_dynamics_pm(model, &pm, xdd, f);
    return CSPR_OK;
}
