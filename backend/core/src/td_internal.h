/* Private: the centroid TD on an already factored W^T, for the controller, which factors W once per tick for both
 * J+ (the joint-to-Cartesian error map) and the tension distribution. */
#ifndef CSPR_TD_INTERNAL_H
#define CSPR_TD_INTERNAL_H

#include "cspr/tension_distribution.h"
#include "linalg_qr.h"

cspr_status cspr_td_solve_factored(const cspr_qr_wt *qr, const double *f, const double *t_min, const double *t_max,
                                   cspr_td_warm_start *ws, cspr_td_result *out);

/* Benchmark baseline (td_textbook.c): a textbook vertex enumeration, every crossing against every bound, convex hull,
 * centroid. m = 8. Fills tensions, t_p, N, vertices, n_vertices, centroid, area, status; no input checks. */
cspr_status cspr_td_solve_textbook(const double *W, const double *f, const double *t_min, const double *t_max, int m,
                                   cspr_td_result *out);

#endif
