/* Tension distribution entry point: input checks, nullspace, the chosen method, the final admissibility check.
 * See cspr/tension_distribution.h. */
#include "cspr/tension_distribution.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "linalg_qr.h"
#include "minmax.h"
#include "td_internal.h"
#include "td_polygon.h"

static const char *const METHOD_NAMES[CSPR_TD_METHOD_COUNT] = {"centroid", "enumeration", "closed_form"};

const char *cspr_td_method_name(int method)
{
    return (method >= 0 && method < CSPR_TD_METHOD_COUNT) ? METHOD_NAMES[method] : "unknown";
}

/* Inputs larger than this in magnitude are rejected: products would overflow or lose all precision. */
#define MAX_INPUT_MAGNITUDE 1e12

/* Every |x_i| <= MAX_INPUT_MAGNITUDE, NaN and inf excluded. On the bit patterns: for a double with its sign bit
 * cleared, IEEE order is unsigned-integer order, and NaN / inf patterns lie above every finite one, so |x| <= M
 * (false for NaN) is exactly bits(|x|) <= bits(M). The test is then integer subtract / shift / or, with no
 * dependency between elements but the or (the scalar compare-and-set loop cost ~9 instructions a value). */
static inline __attribute__((always_inline)) int values_ok(const double *x, const int n)
{
    const uint64_t mask = 0x7fffffffffffffffull;
    uint64_t limit, over = 0u;
    const double lim_d = MAX_INPUT_MAGNITUDE;
    memcpy(&limit, &lim_d, sizeof limit);
    for (int i = 0; i < n; ++i) {
        uint64_t b;
        memcpy(&b, &x[i], sizeof b);
        over |= (limit - (b & mask)) >> 63; /* 1 when bits(|x|) > limit (both < 2^63: no wrap otherwise) */
    }
    return over == 0u;
}

cspr_status cspr_td_nullspace(const double *W, const double *f, int m, double *t_p, double *N)
{
    if (!W || !f || !t_p || !N || m < CSPR_DOF || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    cspr_qr_wt qr;
    const cspr_status st = cspr_qr_wt_factor(W, m, &qr);
    if (st != CSPR_OK) return st;
    cspr_qr_wt_pinv_apply(&qr, f, t_p);
    cspr_qr_wt_nullspace(&qr, N);
    return CSPR_OK;
}

/* The result's scalar fields (reset_result also clears the per-cable arrays). */
static void reset_fields(cspr_td_result *out, int m)
{
    out->status = CSPR_OK;
    out->m = m;
    out->n_vertices = 0;
    out->centroid[0] = out->centroid[1] = 0.0;
    out->area = 0.0;
    out->margin_lambda = 0.0;
    out->margin_tension = 0.0;
    out->iterations = 0;
    out->warm_started = 0;
    out->compute_ns = 0;
}

/* Clear the fields every path reads or returns, so that a failure never leaves stale or uninitialised numbers
 * behind: the scalars and the first m (2m) entries of the per-cable arrays. Vertices are written before
 * n_vertices counts them, so entries past n_vertices are never meaningful and are not cleared (clearing the whole
 * 1.4 kB struct cost ~40 ns a call). */
static void reset_result(cspr_td_result *out, int m)
{
    reset_fields(out, m);
    const int mm = (m >= 0 && m <= CSPR_MAX_CABLES) ? m : CSPR_MAX_CABLES;
    for (int k = 0; k < mm; ++k) {
        out->tensions[k] = 0.0;
        out->t_p[k] = 0.0;
        out->N[2 * k] = out->N[2 * k + 1] = 0.0;
    }
}

/* The tensions t = t_p + N lambda_c, checked against the bounds. Within TD_TOL_TENSION * scale of a bound they are
 * clipped into the box (degenerate polygons put the centroid on the boundary), provided the clipping moves no
 * tension by more than 1e-10 of the largest one, so that W t = f still holds to about 1e-9 relative; otherwise, and
 * beyond the tolerance, the problem counts as infeasible. */
static cspr_status finish_polygon(const td_polygon *P, const double *t_min, const double *t_max, cspr_status st,
                                  cspr_td_result *out)
{
    const int m = P->m;
    const double tol_t = TD_TOL_TENSION * P->scale;
    double margin = INFINITY, clip = 0.0, largest = 0.0;
    for (int k = 0; k < m; ++k) {
        const double raw = out->t_p[k] + out->N[2 * k] * out->centroid[0] + out->N[2 * k + 1] * out->centroid[1];
        if (!isfinite(raw) || raw < t_min[k] - tol_t || raw > t_max[k] + tol_t) return CSPR_INFEASIBLE;
        const double t = cspr_dmin(cspr_dmax(raw, t_min[k]), t_max[k]);
        clip = cspr_dmax(clip, fabs(t - raw));
        largest = cspr_dmax(largest, fabs(t));
        out->tensions[k] = t;
        margin = cspr_dmin(margin, cspr_dmin(t - t_min[k], t_max[k] - t));
    }
    if (clip > 1e-10 * largest) return CSPR_INFEASIBLE;
    out->margin_tension = margin;
    out->margin_lambda = cspr_dmax(td_min_slack(P, out->centroid), 0.0);
    return st;
}

/* W's 6 m entries; a constant count for m = 8 lets the compiler vectorise the scan (two values an instruction). */
static int wrench_ok(const double *W, int m)
{
    return (m == CSPR_DOF + 2) ? values_ok(W, CSPR_DOF * (CSPR_DOF + 2)) : values_ok(W, CSPR_DOF * m);
}

static int bounds_ok(const double *t_min, const double *t_max, int m)
{
    int ok = 1;
    for (int k = 0; k < m; ++k)
        ok &= (fabs(t_min[k]) <= MAX_INPUT_MAGNITUDE) & (fabs(t_max[k]) <= MAX_INPUT_MAGNITUDE) & (t_min[k] < t_max[k]);
    return ok;
}

/* Everything after the factorisation of W^T. W is needed only by the closed form (NULL otherwise allowed). */
static cspr_status solve_factored(const cspr_qr_wt *qr, const double *W, const double *f, const double *t_min,
                                  const double *t_max, int m, cspr_td_method method, cspr_td_warm_start *ws,
                                  cspr_td_result *out)
{
    if (method == CSPR_TD_CLOSED_FORM) {
        cspr_qr_wt_pinv_apply(qr, f, out->t_p);
        /* Pott: t = t_m + W+ (f - W t_m) with t_m the middle of the box */
        double tm[CSPR_MAX_CABLES], g[CSPR_DOF], corr[CSPR_MAX_CABLES];
        for (int k = 0; k < m; ++k) tm[k] = 0.5 * (t_min[k] + t_max[k]);
        for (int r = 0; r < CSPR_DOF; ++r) {
            double s = f[r];
            for (int k = 0; k < m; ++k) s -= W[r * m + k] * tm[k];
            g[r] = s;
        }
        cspr_qr_wt_pinv_apply(qr, g, corr);
        double margin = INFINITY;
        for (int k = 0; k < m; ++k) {
            const double t = tm[k] + corr[k];
            if (!(t >= t_min[k] && t <= t_max[k])) return CSPR_BOUNDS_VIOLATED;
            out->tensions[k] = t;
            margin = cspr_dmin(margin, cspr_dmin(t - t_min[k], t_max[k] - t));
        }
        out->margin_tension = margin;
        return CSPR_OK;
    }

    /* t_p = W+ f and N in one pass over the reflectors (the same operations as pinv_apply + nullspace) */
    cspr_qr_wt_pinv_nullspace(qr, f, out->t_p, out->N);
    td_polygon P;
    cspr_status st = td_polygon_build(out->t_p, out->N, t_min, t_max, m, &P);
    if (st != CSPR_OK) return st;
    st = (method == CSPR_TD_CENTROID) ? td_centroid_walk(&P, ws, out) : td_enumerate_vertices(&P, out);
    if (st != CSPR_OK && st != CSPR_DEGENERATE) return st;
    if (method == CSPR_TD_CENTROID)
        out->area = td_polygon_centroid(out->vertices, out->n_vertices, P.tol, out->centroid);
    if (out->area <= 0.0) st = CSPR_DEGENERATE;
    st = finish_polygon(&P, t_min, t_max, st, out);
    if (cspr_status_is_success(st) && ws) {
        ws->n_pairs = out->n_vertices;
        for (int i = 0; i < out->n_vertices; ++i) {
            ws->pairs[i][0] = out->vertex_lines[2 * i];
            ws->pairs[i][1] = out->vertex_lines[2 * i + 1];
        }
    }
    return st;
}

static cspr_status solve(const double *W, const double *f, const double *t_min, const double *t_max, int m,
                         cspr_td_method method, cspr_td_warm_start *ws, cspr_td_result *out)
{
    if (!W || !f || !t_min || !t_max) return CSPR_INVALID_INPUT;
    if (m < CSPR_DOF || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    if (!wrench_ok(W, m) || !values_ok(f, CSPR_DOF) || !bounds_ok(t_min, t_max, m)) return CSPR_INVALID_INPUT;
    if (method != CSPR_TD_CENTROID && method != CSPR_TD_ENUMERATION && method != CSPR_TD_CLOSED_FORM)
        return CSPR_INVALID_INPUT;
    if (method != CSPR_TD_CLOSED_FORM && m != CSPR_DOF + 2) return CSPR_UNSUPPORTED;
    cspr_qr_wt qr;
    const cspr_status st = cspr_qr_wt_factor(W, m, &qr);
    if (st != CSPR_OK) return st;
    return solve_factored(&qr, W, f, t_min, t_max, m, method, ws, out);
}

/* Failures never leave tensions behind; the polygon is kept where it helps diagnosis. */
static void scrub_failure(cspr_status st, cspr_td_result *out)
{
    if (cspr_status_is_success(st)) return;
    memset(out->tensions, 0, sizeof out->tensions);
    out->margin_tension = 0.0;
    out->margin_lambda = 0.0;
    if (st != CSPR_INFEASIBLE && st != CSPR_BOUNDS_VIOLATED && st != CSPR_ITERATION_LIMIT) out->n_vertices = 0;
}

cspr_status cspr_td_solve_factored(const cspr_qr_wt *qr, const double *f, const double *t_min, const double *t_max,
                                   cspr_td_warm_start *ws, cspr_td_result *out)
{
    if (!out) return CSPR_INVALID_INPUT;
    const int m = qr ? qr->m : 0;
    cspr_status st;
    if (!qr || !f || !t_min || !t_max || !values_ok(f, CSPR_DOF) || !bounds_ok(t_min, t_max, m)) {
        reset_result(out, m);
        st = CSPR_INVALID_INPUT;
    } else if (m != CSPR_DOF + 2) {
        reset_result(out, m);
        st = CSPR_UNSUPPORTED;
    } else {
        /* the centroid's solve writes t_p and N before anything can fail, and the tensions on success (a failure
         * clears them below): clearing the three arrays first was 24 stores a call for nothing */
        reset_fields(out, m);
        st = solve_factored(qr, NULL, f, t_min, t_max, m, CSPR_TD_CENTROID, ws, out);
    }
    scrub_failure(st, out);
    out->status = st;
    return st;
}

cspr_status cspr_td_solve(const double *W, const double *f, const double *t_min, const double *t_max, int m,
                          cspr_td_method method, cspr_td_warm_start *ws, cspr_td_result *out)
{
    if (!out) return CSPR_INVALID_INPUT;
    reset_result(out, m);
    const cspr_status st = solve(W, f, t_min, t_max, m, method, ws, out);
    scrub_failure(st, out);
    out->status = st;
    return st;
}
