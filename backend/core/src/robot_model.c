/* Validation of a cspr_robot_model. */
#include "cspr/robot_model.h"

#include <math.h>

static int finite_n(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

cspr_status cspr_robot_model_check(const cspr_robot_model *md)
{
    if (!md || md->m < CSPR_DOF || md->m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    const int m = md->m;
    if (!finite_n(&md->a[0][0], 3 * m) || !finite_n(&md->b[0][0], 3 * m)) return CSPR_INVALID_INPUT;
    if (!(md->mass > 0.0) || !isfinite(md->mass) || !finite_n(md->com, 3) || !finite_n(md->inertia_com, 9) ||
        !finite_n(md->gravity, 3))
        return CSPR_INVALID_INPUT;
    if (!(md->inertia_com[0] > 0.0 && md->inertia_com[4] > 0.0 && md->inertia_com[8] > 0.0)) return CSPR_INVALID_INPUT;
    for (int i = 0; i < m; ++i) {
        if (!isfinite(md->t_min[i]) || !isfinite(md->t_max[i]) || !(md->t_min[i] < md->t_max[i]))
            return CSPR_INVALID_INPUT;
        if (!(md->r[i] > 0.0) || !isfinite(md->l0[i]) || !(md->motor_inertia[i] > 0.0) || !(md->viscous[i] >= 0.0) ||
            !(md->dry[i] >= 0.0) || !(md->torque_max[i] > 0.0) || !isfinite(md->r[i]) ||
            !isfinite(md->motor_inertia[i]) || !isfinite(md->viscous[i]) || !isfinite(md->dry[i]) ||
            !isfinite(md->torque_max[i]))
            return CSPR_INVALID_INPUT;
    }
    if (!(md->cable_EA > 0.0) || !isfinite(md->cable_EA) || !(md->cable_damping_ratio >= 0.0) ||
        !isfinite(md->cable_damping_ratio) || !(md->encoder_counts_per_rev >= 0.0) ||
        !isfinite(md->encoder_counts_per_rev))
        return CSPR_INVALID_INPUT;
    return CSPR_OK;
}
