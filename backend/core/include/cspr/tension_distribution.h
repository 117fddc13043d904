/* Tension distribution (TD): find cable tensions t with W t = f and t_min <= t <= t_max.
 *
 * Methods:
 *   CSPR_TD_CENTROID     the reference paper's method (Lamaury & Gouttefarde, Section II): t = t_p + N lambda,
 *                        walk the vertices of the feasible polygon in the 2-D nullspace plane and take its centroid.
 *                        m = 8 only (degree of redundancy 2). Warm-started from the previous call's vertices.
 *   CSPR_TD_ENUMERATION  baseline of Mikelsons et al. (the paper's [14]): all 2 x 2 intersections of the 2m lines,
 *                        feasible ones kept, centroid by fan triangulation. Same result, slower. m = 8 only.
 *   CSPR_TD_CLOSED_FORM  Pott's closed form t = t_m + W+ (f - W t_m), t_m = (t_min + t_max) / 2. Any m >= 6;
 *                        CSPR_BOUNDS_VIOLATED when its solution leaves the box.
 *
 * All calls are real-time safe: no allocation, no I/O, no locks, no clock reads; bounded loops. The core does not
 * time itself (two clock reads were ~60 ns of a ~600 ns call): compute_ns is 0 from the core and filled by callers
 * that time the call (the Python binding does).
 */
#ifndef CSPR_TENSION_DISTRIBUTION_H
#define CSPR_TENSION_DISTRIBUTION_H

#include <stdint.h>

#include "cspr/limits.h"
#include "cspr/status.h"

typedef enum { CSPR_TD_CENTROID = 0, CSPR_TD_ENUMERATION = 1, CSPR_TD_CLOSED_FORM = 2 } cspr_td_method;
#define CSPR_TD_METHOD_COUNT 3

/* "centroid", "enumeration", "closed_form" (enum order); "unknown" out of range. */
const char *cspr_td_method_name(int method);

/* Half-plane ids: 2k is "t_k <= t_max_k", 2k + 1 is "t_k >= t_min_k". A vertex is the crossing of two of them. */
#define CSPR_HALFPLANE(cable, is_min) (2 * (cable) + (is_min))

/* Warm-start memory carried from one call to the next along a trajectory (caller-owned, zero it to start cold). */
typedef struct {
    int n_pairs;                           /* number of remembered vertices (0: cold start) */
    int pairs[CSPR_MAX_VERTICES][2];       /* half-plane ids of the previous polygon's vertices */
} cspr_td_warm_start;

typedef struct {
    int status;                            /* cspr_status */
    int m;                                 /* number of cables */
    double tensions[CSPR_MAX_CABLES];      /* t [N]; finite only on success, else zeros */
    double t_p[CSPR_MAX_CABLES];           /* particular solution W+ f [N] */
    double N[CSPR_MAX_CABLES * 2];         /* orthonormal nullspace basis, m x 2 row-major (centroid/enumeration) */
    int n_vertices;                        /* vertices of the feasible polygon (0 if none) */
    double vertices[CSPR_MAX_VERTICES * 2];/* lambda coordinates [N], counter-clockwise, row-major q x 2; entries
                                            * past n_vertices are unspecified (not cleared, for speed) */
    int vertex_lines[CSPR_MAX_VERTICES * 2];/* the two half-plane ids that cross at each vertex */
    double centroid[2];                    /* lambda_c [N] */
    double area;                           /* polygon area in the lambda plane [N^2] */
    double margin_lambda;                  /* distance of lambda_c to the nearest polygon edge line [N] */
    double margin_tension;                 /* min over cables of min(t - t_min, t_max - t) [N] */
    int iterations;                        /* walk steps (centroid) or pairs tested (enumeration) */
    int warm_started;                      /* 1 if the first vertex came from the warm start */
    int64_t compute_ns;                    /* wall time of this call [ns] if the caller timed it, else 0 */
} cspr_td_result;

/* Solve one problem. W: 6 x m row-major; f: 6; t_min, t_max: m each (per-cable bounds [N]).
 * ws may be NULL (cold start); on success it is updated with this polygon's vertices. out must not be NULL. */
cspr_status cspr_td_solve(const double *W, const double *f, const double *t_min, const double *t_max, int m,
                          cspr_td_method method, cspr_td_warm_start *ws, cspr_td_result *out);

/* Particular solution and nullspace only (Householder QR of W^T): t_p = W+ f (m), N (m x (m - 6), row-major).
 * CSPR_RANK_DEFICIENT if rank(W) < 6. */
cspr_status cspr_td_nullspace(const double *W, const double *f, int m, double *t_p, double *N);

#endif
