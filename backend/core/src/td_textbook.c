/* A textbook vertex enumeration (Mikelsons et al., the paper's [14], as the paper compares against it): every
 * crossing of two of the 2m lines of (4) is checked against every bound (no early exit), the feasible crossings'
 * convex hull is built (Andrew's monotone chain) and its centroid taken ((14)-(15)). For benchmarks only: the
 * core's own enumeration (td_enumeration.c) stops at the first violated bound and orders by angle instead.
 * Private (td_internal.h). */
#include <math.h>

#include "linalg_qr.h"
#include "minmax.h"
#include "td_internal.h"
#include "td_polygon.h"

#define TB_MAX_POINTS (CSPR_MAX_HALFPLANES * CSPR_MAX_HALFPLANES / 2)

static double cross3(const double o[2], const double a[2], const double b[2])
{
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

cspr_status cspr_td_solve_textbook(const double *W, const double *f, const double *t_min, const double *t_max, int m,
                                   cspr_td_result *out)
{
    out->n_vertices = 0;
    out->status = CSPR_INVALID_INPUT;
    if (m != CSPR_DOF + 2) return CSPR_UNSUPPORTED;
    cspr_qr_wt qr;
    cspr_status st = cspr_qr_wt_factor(W, m, &qr);
    if (st != CSPR_OK) return out->status = st;
    cspr_qr_wt_pinv_nullspace(&qr, f, out->t_p, out->N);
    td_polygon P;
    st = td_polygon_build(out->t_p, out->N, t_min, t_max, m, &P);
    if (st != CSPR_OK) return out->status = st;
    const int H = 2 * m;
    double pts[TB_MAX_POINTS][2];
    int n = 0;
    for (int p = 0; p < H; ++p)
        for (int q = p + 1; q < H; ++q) {
            double v[2];
            if (!td_intersect(&P, p, q, v)) continue; /* parallel (also a cable's own two lines) */
            int violated = 0;
            for (int h = 0; h < H; ++h) violated += P.c[h] - (P.ax[h] * v[0] + P.ay[h] * v[1]) < -P.tol;
            if (violated) continue;
            pts[n][0] = v[0];
            pts[n][1] = v[1];
            ++n;
        }
    if (n == 0) return out->status = CSPR_INFEASIBLE;
    /* sort by (x, y): insertion sort */
    for (int i = 1; i < n; ++i) {
        const double x = pts[i][0], y = pts[i][1];
        int j = i - 1;
        while (j >= 0 && (pts[j][0] > x || (pts[j][0] == x && pts[j][1] > y))) {
            pts[j + 1][0] = pts[j][0];
            pts[j + 1][1] = pts[j][1];
            --j;
        }
        pts[j + 1][0] = x;
        pts[j + 1][1] = y;
    }
    /* monotone chain: lower then upper hull, counter-clockwise, collinear points dropped */
    double hull[2 * TB_MAX_POINTS][2];
    int k = 0;
    for (int i = 0; i < n; ++i) {
        while (k >= 2 && cross3(hull[k - 2], hull[k - 1], pts[i]) <= 0.0) --k;
        hull[k][0] = pts[i][0];
        hull[k][1] = pts[i][1];
        ++k;
    }
    for (int i = n - 2, lower = k + 1; i >= 0; --i) {
        while (k >= lower && cross3(hull[k - 2], hull[k - 1], pts[i]) <= 0.0) --k;
        hull[k][0] = pts[i][0];
        hull[k][1] = pts[i][1];
        ++k;
    }
    const int q = (k > 1) ? k - 1 : k; /* the last point repeats the first */
    if (q > CSPR_MAX_VERTICES) return out->status = CSPR_ITERATION_LIMIT;
    for (int i = 0; i < q; ++i) {
        out->vertices[2 * i] = hull[i][0];
        out->vertices[2 * i + 1] = hull[i][1];
    }
    out->n_vertices = q;
    out->area = td_polygon_centroid(out->vertices, q, P.tol, out->centroid);
    for (int i = 0; i < m; ++i) {
        const double t = out->t_p[i] + out->N[2 * i] * out->centroid[0] + out->N[2 * i + 1] * out->centroid[1];
        out->tensions[i] = cspr_dmin(cspr_dmax(t, t_min[i]), t_max[i]);
    }
    return out->status = (out->area > 0.0) ? CSPR_OK : CSPR_DEGENERATE;
}
