/* Baseline of Mikelsons et al. (the paper's [14]): every 2 x 2 crossing of the 2m lines of (4), the feasible
 * ones kept (merged when they coincide), ordered by angle about their mean, centroid by fan triangulation.
 * O(m^3) work against the walk's O(m^2); kept for comparison and as a cross-check. */
#include <math.h>

#include "td_polygon.h"

#define ENUM_MAX_POINTS (4 * CSPR_MAX_VERTICES)

cspr_status td_enumerate_vertices(const td_polygon *P, cspr_td_result *out)
{
    const int H = 2 * P->m;
    double pts[ENUM_MAX_POINTS][2];
    int lines[ENUM_MAX_POINTS][2];
    int n = 0, tested = 0;
    const double merge_tol = 10.0 * P->tol; /* crossings this close are one vertex (lines through one point) */
    out->warm_started = 0;
    out->n_vertices = 0;
    for (int p = 0; p < H; ++p) {
        if (!(P->valid >> p & 1u)) continue;
        for (int q = (p | 1) + 1; q < H; ++q) {
            if (!(P->valid >> q & 1u)) continue;
            double v[2];
            ++tested;
            if (!td_intersect(P, p, q, v) || !td_feasible(P, v)) continue;
            int dup = 0;
            for (int i = 0; i < n && !dup; ++i)
                dup = fabs(pts[i][0] - v[0]) + fabs(pts[i][1] - v[1]) <= merge_tol;
            if (dup) continue;
            if (n >= ENUM_MAX_POINTS) return CSPR_ITERATION_LIMIT;
            pts[n][0] = v[0];
            pts[n][1] = v[1];
            lines[n][0] = p;
            lines[n][1] = q;
            ++n;
        }
    }
    out->iterations = tested;
    if (n == 0) return CSPR_INFEASIBLE;
    if (n > CSPR_MAX_VERTICES) return CSPR_ITERATION_LIMIT;

    /* order counter-clockwise by angle about the mean (insertion sort: n <= 32) */
    double mx = 0.0, my = 0.0;
    for (int i = 0; i < n; ++i) {
        mx += pts[i][0];
        my += pts[i][1];
    }
    mx /= n;
    my /= n;
    double ang[ENUM_MAX_POINTS];
    for (int i = 0; i < n; ++i) ang[i] = atan2(pts[i][1] - my, pts[i][0] - mx);
    for (int i = 1; i < n; ++i) {
        const double a = ang[i], x = pts[i][0], y = pts[i][1];
        const int l0 = lines[i][0], l1 = lines[i][1];
        int j = i - 1;
        while (j >= 0 && ang[j] > a) {
            ang[j + 1] = ang[j];
            pts[j + 1][0] = pts[j][0];
            pts[j + 1][1] = pts[j][1];
            lines[j + 1][0] = lines[j][0];
            lines[j + 1][1] = lines[j][1];
            --j;
        }
        ang[j + 1] = a;
        pts[j + 1][0] = x;
        pts[j + 1][1] = y;
        lines[j + 1][0] = l0;
        lines[j + 1][1] = l1;
    }
    for (int i = 0; i < n; ++i) {
        out->vertices[2 * i] = pts[i][0];
        out->vertices[2 * i + 1] = pts[i][1];
        out->vertex_lines[2 * i] = lines[i][0];
        out->vertex_lines[2 * i + 1] = lines[i][1];
    }
    out->n_vertices = n;

    /* triangulation centroid: fan of triangles (mean, v_i, v_i+1), area-weighted */
    double area = 0.0, cx = 0.0, cy = 0.0;
    for (int i = 0; i < n; ++i) {
        const int k = (i + 1) % n;
        const double xa = pts[i][0] - mx, ya = pts[i][1] - my, xb = pts[k][0] - mx, yb = pts[k][1] - my;
        const double a = 0.5 * (xa * yb - xb * ya);
        area += a;
        cx += a * (xa + xb) / 3.0;
        cy += a * (ya + yb) / 3.0;
    }
    double seg_mid[2];
    seg_mid[0] = mx;
    seg_mid[1] = my;
    if (n >= 3 && td_polygon_centroid(out->vertices, n, P->tol, seg_mid) > 0.0) {
        out->centroid[0] = mx + cx / area;
        out->centroid[1] = my + cy / area;
        out->area = area;
        return CSPR_OK;
    }
    /* a point or a segment thinner than the tolerance: the midpoint of its extreme vertices */
    out->centroid[0] = seg_mid[0];
    out->centroid[1] = seg_mid[1];
    out->area = 0.0;
    return CSPR_DEGENERATE;
}
