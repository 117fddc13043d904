/* Drum <-> cable transmission, eqs. (16)-(17). See cspr/transmission.h. */
#include "cspr/transmission.h"

#include <math.h>

#define PI 3.14159265358979323846

cspr_status cspr_tx_drum_ratio(double d_pr, double pitch, double reduction, double *r)
{
    if (!r || !isfinite(d_pr) || !isfinite(pitch) || !isfinite(reduction) || !(d_pr > 0.0) || !(pitch >= 0.0) ||
        !(reduction > 0.0))
        return CSPR_INVALID_INPUT;
    /* one drum turn (2 pi r_R motor radians) unwinds the helix length sqrt((2 pi d_PR)^2 + pitch^2) */
    *r = sqrt(4.0 * PI * PI * d_pr * d_pr + pitch * pitch) / (2.0 * PI * reduction);
    return CSPR_OK;
}

cspr_status cspr_tx_lengths(const cspr_robot_model *md, const double q[], double L[])
{
    if (!md || !q || !L || md->m < 1 || md->m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    for (int i = 0; i < md->m; ++i) L[i] = cspr_tx_length(md, i, q[i]);
    return CSPR_OK;
}

cspr_status cspr_tx_angles(const cspr_robot_model *md, const double L[], double q[])
{
    if (!md || !q || !L || md->m < 1 || md->m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    for (int i = 0; i < md->m; ++i) q[i] = cspr_tx_angle(md, i, L[i]);
    return CSPR_OK;
}

cspr_status cspr_tx_home(cspr_robot_model *md, const double q[], const double L[])
{
    if (!md || !q || !L || md->m < 1 || md->m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    for (int i = 0; i < md->m; ++i)
        if (!isfinite(q[i]) || !isfinite(L[i])) return CSPR_INVALID_INPUT;
    for (int i = 0; i < md->m; ++i) md->l0[i] = L[i] + md->r[i] * q[i];
    return CSPR_OK;
}
