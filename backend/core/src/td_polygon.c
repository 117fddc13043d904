/* The feasible polygon's half-planes and the geometric primitives shared by the centroid walk and the
 * enumeration baseline. See td_polygon.h. */
#include "minmax.h"
#include "td_polygon.h"

#include <math.h>

/* Two doubles in one vector register (GCC / Clang vector extension: SSE2 on x86-64, NEON on arm64). */
typedef double td_v2 __attribute__((vector_size(16)));

cspr_status td_polygon_build(const double *t_p, const double *N, const double *t_min, const double *t_max, int m,
                             td_polygon *P)
{
    P->m = m;
    P->valid = 0u;
    /* three independent running maxima instead of one chain of 3m (max is exact: the same value) */
    double s_lo = 0.0, s_hi = 0.0, s_p = 0.0;
    for (int k = 0; k < m; ++k) {
        s_lo = cspr_dmax(s_lo, fabs(t_min[k]));
        s_hi = cspr_dmax(s_hi, fabs(t_max[k]));
        s_p = cspr_dmax(s_p, fabs(t_p[k]));
    }
    double scale = cspr_dmax(cspr_dmax(s_lo, s_hi), s_p);
    P->scale = (scale > 0.0) ? scale : 1.0; /* relative tolerances: the problem's own magnitude, no unit floor */
    scale = P->scale;
    P->tol = TD_TOL_FEASIBLE * scale;
    const double tol_t = TD_TOL_TENSION * scale;
    for (int k = 0; k < m; ++k) {
        const double nx = N[2 * k], ny = N[2 * k + 1];
        const double r = sqrt(nx * nx + ny * ny);
        const double lo = t_min[k] - t_p[k], hi = t_max[k] - t_p[k];
        if (r < TD_ZERO_ROW) {
            /* t_k = t_p_k whatever lambda: feasible only if it lies in the bounds. */
            if (lo > tol_t || hi < -tol_t) return CSPR_INFEASIBLE;
            /* a null normal with an infinite offset: never active, never violated, never blocking */
            P->ax[2 * k] = P->ay[2 * k] = P->ax[2 * k + 1] = P->ay[2 * k + 1] = 0.0;
            P->c[2 * k] = P->c[2 * k + 1] = INFINITY;
            continue;
        }
        /* (-x) / r is exactly -(x / r) in IEEE arithmetic: the min half-plane reuses the max one's quotients
         * (4 divisions a cable instead of 6, the same bits), and the four go two by two through the divider
         * (a 2-lane vector division is the same correctly rounded IEEE division per lane) */
        const td_v2 rr = {r, r};
        const td_v2 a = (td_v2){nx, ny} / rr, cc = (td_v2){hi, lo} / rr;
        P->ax[2 * k] = a[0];
        P->ay[2 * k] = a[1];
        P->c[2 * k] = cc[0];
        P->ax[2 * k + 1] = -a[0];
        P->ay[2 * k + 1] = -a[1];
        P->c[2 * k + 1] = -cc[1];
        P->valid |= (3u << (2 * k));
    }
    return CSPR_OK;
}

int td_intersect(const td_polygon *P, int p, int q, double v[2])
{
    const double det = P->ax[p] * P->ay[q] - P->ay[p] * P->ax[q]; /* sine of the angle between the lines */
    if (fabs(det) < TD_EPS_DIR) return 0;
    v[0] = (P->c[p] * P->ay[q] - P->ay[p] * P->c[q]) / det;
    v[1] = (P->ax[p] * P->c[q] - P->c[p] * P->ax[q]) / det;
    return isfinite(v[0]) && isfinite(v[1]);
}

/* The two half-planes of cable k have opposite normals (a and -a, see td_polygon_build), so one dot product
 * u = a . v serves both: slack_max = c_2k - u and slack_min = c_2k+1 + u, the same bits as c_2k+1 - ((-a) . v) since
 * negation is exact. Half the multiplications of a loop over half-planes. */
static inline __attribute__((always_inline)) int feasible_n(const td_polygon *P, const double v[2], const int m)
{
    const double v0 = v[0], v1 = v[1], ntol = -P->tol;
    for (int k = 0; k < m; ++k) {
        const double u = P->ax[2 * k] * v0 + P->ay[2 * k] * v1;
        if (P->c[2 * k] - u < ntol || P->c[2 * k + 1] + u < ntol) return 0;
    }
    return 1;
}

int td_feasible(const td_polygon *P, const double v[2])
{
    return (P->m == CSPR_DOF + 2) ? feasible_n(P, v, CSPR_DOF + 2) : feasible_n(P, v, P->m);
}

uint32_t td_active_set(const td_polygon *P, const double v[2])
{
    uint32_t act = 0u;
    const int H = 2 * P->m;
    for (int h = 0; h < H; ++h) {
        act |= (uint32_t)(P->c[h] - (P->ax[h] * v[0] + P->ay[h] * v[1]) <= P->tol) << h;
    }
    return act;
}

/* One dot product per cable for its two half-planes (see feasible_n); fixed trip counts for m = 8 let the compiler
 * unroll the loop (absent half-planes have a null normal and c = +inf: slack +inf, never active). */
static inline __attribute__((always_inline)) uint32_t slacks_n(const td_polygon *P, const double v[2], double slack[],
                                                               const int m)
{
    uint32_t act = 0u;
    const double tol = P->tol, v0 = v[0], v1 = v[1];
    _Pragma("GCC unroll 8")
    for (int k = 0; k < m; ++k) {
        const double u = P->ax[2 * k] * v0 + P->ay[2 * k] * v1;
        const double smax = P->c[2 * k] - u, smin = P->c[2 * k + 1] + u;
        slack[2 * k] = smax;
        slack[2 * k + 1] = smin;
        act |= ((uint32_t)(smax <= tol) | ((uint32_t)(smin <= tol) << 1)) << (2 * k);
    }
    return act;
}

uint32_t td_slacks(const td_polygon *P, const double v[2], double slack[])
{
    return (P->m == CSPR_DOF + 2) ? slacks_n(P, v, slack, CSPR_DOF + 2) : slacks_n(P, v, slack, P->m);
}

int td_slacks_feasible(const td_polygon *P, const double v[2], double slack[], uint32_t *act)
{
    *act = td_slacks(P, v, slack);
    const int H = 2 * P->m;
    int ok = 1;
    for (int h = 0; h < H; ++h) ok &= !(slack[h] < -P->tol);
    return ok;
}

double td_min_slack(const td_polygon *P, const double v[2])
{
    double s = INFINITY;
    for (int k = 0; k < P->m; ++k) {
        const double u = P->ax[2 * k] * v[0] + P->ay[2 * k] * v[1];
        s = cspr_dmin(s, cspr_dmin(P->c[2 * k] - u, P->c[2 * k + 1] + u));
    }
    return s;
}

double td_polygon_centroid(const double *vertices, int q, double tol, double centroid[2])
{
    const double x0 = vertices[0], y0 = vertices[1];
    double area2 = 0.0, cx = 0.0, cy = 0.0;
    for (int p = 0; p < q; ++p) {
        const int n = (p + 1 == q) ? 0 : p + 1;
        const double xa = vertices[2 * p] - x0, ya = vertices[2 * p + 1] - y0;
        const double xb = vertices[2 * n] - x0, yb = vertices[2 * n + 1] - y0;
        const double cross = xa * yb - xb * ya;
        area2 += cross;
        cx += (xa + xb) * cross;
        cy += (ya + yb) * cross;
    }
    /* The area test below needs the diameter only when it could fail: the bounding box's diagonal is at least the
     * diameter, so a polygon passing with it passes with the diameter too (the same decision, no O(q^2) loop). */
    if (q >= 3) {
        double xlo = vertices[0], xhi = xlo, ylo = vertices[1], yhi = ylo;
        for (int p = 1; p < q; ++p) {
            xlo = cspr_dmin(xlo, vertices[2 * p]);
            xhi = cspr_dmax(xhi, vertices[2 * p]);
            ylo = cspr_dmin(ylo, vertices[2 * p + 1]);
            yhi = cspr_dmax(yhi, vertices[2 * p + 1]);
        }
        const double dx = xhi - xlo, dy = yhi - ylo;
        if (0.5 * area2 > tol * sqrt(dx * dx + dy * dy)) {
            centroid[0] = x0 + cx / (3.0 * area2);
            centroid[1] = y0 + cy / (3.0 * area2);
            return 0.5 * area2;
        }
    }
    /* diameter: the farthest pair of vertices (q <= 32) */
    double d2max = 0.0;
    int ia = 0, ib = 0;
    for (int a = 0; a < q; ++a)
        for (int b = a + 1; b < q; ++b) {
            const double dx = vertices[2 * a] - vertices[2 * b], dy = vertices[2 * a + 1] - vertices[2 * b + 1];
            const double d2 = dx * dx + dy * dy;
            if (d2 > d2max) d2max = d2, ia = a, ib = b;
        }
    if (q >= 3 && 0.5 * area2 > tol * sqrt(d2max)) {
        centroid[0] = x0 + cx / (3.0 * area2);
        centroid[1] = y0 + cy / (3.0 * area2);
        return 0.5 * area2;
    }
    /* a point, or a segment (possibly with numerically collinear extra vertices): its midpoint */
    centroid[0] = 0.5 * (vertices[2 * ia] + vertices[2 * ib]);
    centroid[1] = 0.5 * (vertices[2 * ia + 1] + vertices[2 * ib + 1]);
    return 0.0;
}
