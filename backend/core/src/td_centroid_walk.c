/* The paper's real-time vertex walk (Section II-B): a first vertex, then along the polygon boundary, edge by
 * edge, with the ratio test (11)-(13), until the walk closes. Vertices come out counter-clockwise.
 *
 * Robustness beyond the paper:
 *  - the first vertex (from the warm start or the full search) is always checked against every half-plane (6);
 *  - at each vertex the outgoing edge is chosen among all half-planes active there (three or more lines through one
 *    vertex, coincident lines): the one whose direction keeps every other active half-plane satisfied, the most
 *    interior one if several do;
 *  - lines parallel to the current edge (|a_k . d| < eps) never bound it, and no division by a row of N occurs;
 *  - the loop is bounded by 2m + 2 steps (a polygon cut by 2m half-planes has at most 2m vertices).
 */
#include <math.h>

#include "minmax.h"
#include "td_polygon.h"

/* Two doubles in one vector register (GCC / Clang vector extension: SSE2 on x86-64, NEON on arm64). */
typedef double td_v2 __attribute__((vector_size(16)));

#define BIT(h) (1u << (h))

/* Direction of travel along half-plane h's line with the polygon on the left: rot90(a_h). */
static inline void edge_direction(const td_polygon *P, int h, double d[2])
{
    d[0] = -P->ay[h];
    d[1] = P->ax[h];
}

/* Outgoing edge at a vertex with active set act: -1 if none (the polygon is this single point).
 * A direction is admissible when moving along it keeps every other active half-plane satisfied (a_j . d <= 0, to
 * TD_EPS_DIR); among admissible ones the most interior is taken. Lines that are parallel only up to the noise of the
 * computed nullspace (a sliver thinner than the tolerance) may admit no direction strictly: the least violating one
 * is then taken if its violation is below TD_EPS_RELAXED, so that a segment is walked rather than taken for a point.
 * Usually two half-planes are active, so the loops run over set bits only. */
static int choose_outgoing(const td_polygon *P, uint32_t act)
{
    int best = -1;
    double best_worst = INFINITY;
    for (uint32_t hs = act; hs; hs &= hs - 1u) {
        const int h = __builtin_ctz(hs);
        double d[2];
        edge_direction(P, h, d);
        double worst = -INFINITY; /* largest a_j . d over the other active half-planes */
        for (uint32_t js = act & ~BIT(h); js; js &= js - 1u) {
            const int j = __builtin_ctz(js);
            worst = cspr_dmax(worst, P->ax[j] * d[0] + P->ay[j] * d[1]);
        }
        if (worst < best_worst) {
            best_worst = worst;
            best = h;
        }
    }
    return (best_worst <= TD_EPS_RELAXED) ? best : -1;
}

/* Whether line p can hold a feasible vertex: the line {a_p . x = c_p} is parametrised as x0 + s d (x0 = c_p a_p,
 * d = rot90(a_p)) and clipped by every half-plane relaxed by `margin` [N]; 0 when the clipped interval is empty.
 * A filter only, conservative by construction: a crossing of p that td_feasible accepts (every slack >= -tol)
 * satisfies every relaxed half-plane with room margin - tol >> the rounding of this test (margin = 1e4 tol), so
 * lines that this rejects hold no vertex the pair search could find, and skipping them changes no result.
 * 2m bounds, two per division slot, independent of each other, against 2m - 2 crossings each with two divisions
 * and a feasibility test for the pairs of a line that misses the polygon. */
static int line_may_touch(const td_polygon *P, int p, double margin)
{
    enum { M = CSPR_DOF + 2 };
    const double x0 = P->c[p] * P->ax[p], y0 = P->c[p] * P->ay[p], dx = -P->ay[p], dy = P->ax[p];
    double lo = -INFINITY, hi = INFINITY;
    int empty = 0;
    /* A cable's two half-planes have opposite normals: u = a_2k . x0 and rho = a_2k . d serve both, and their two
     * bounds go through the divider together (a 2-lane vector division) */
    _Pragma("GCC unroll 8")
    for (int k = 0; k < M; ++k) {
        const double u = P->ax[2 * k] * x0 + P->ay[2 * k] * y0;
        const double rho = P->ax[2 * k] * dx + P->ay[2 * k] * dy;
        /* slack along the line, sigma - s rho >= -margin, for the max side (rho) and the min side (-rho) */
        const double smax = P->c[2 * k] - u + margin, smin = P->c[2 * k + 1] + u + margin;
        /* rho = 0: p itself, its own cable's other line, absent half-planes (slack +inf): a constant slack */
        const double den = (rho != 0.0) ? rho : 1.0;
        const td_v2 b = (td_v2){smax, smin} / (td_v2){den, -den};
        /* rho > 0: the max side bounds s above, the min side below; rho < 0 the other way round */
        hi = (rho > 0.0) ? cspr_dmin(hi, b[0]) : (rho < 0.0) ? cspr_dmin(hi, b[1]) : hi;
        lo = (rho > 0.0) ? cspr_dmax(lo, b[1]) : (rho < 0.0) ? cspr_dmax(lo, b[0]) : lo;
        empty |= (rho == 0.0) & ((smax < 0.0) | (smin < 0.0));
    }
    return !empty && lo <= hi;
}

/* Full search for a first vertex: every pair of lines of different cables, in order, the first feasible crossing;
 * lines that cannot touch the polygon (line_may_touch) are skipped whole. */
static int search_first_vertex(const td_polygon *P, double v[2], int pair[2], int *tested)
{
    const int H = 2 * P->m;
    const double margin = 1e4 * P->tol;
    for (int p = 0; p < H; ++p) {
        if (!(P->valid & BIT(p))) continue;
        if (H == 2 * (CSPR_DOF + 2) && !line_may_touch(P, p, margin)) continue;
        for (int q = (p | 1) + 1; q < H; ++q) { /* skip p's own cable (parallel lines) */
            if (!(P->valid & BIT(q))) continue;
            ++*tested;
            if (td_intersect(P, p, q, v) && td_feasible(P, v)) {
                pair[0] = p;
                pair[1] = q;
                return 1;
            }
        }
    }
    return 0;
}

/* L1 distance between two points [N] (the walk's closing test uses it). */
static inline double dist1(const double a[2], const double b[2]) { return fabs(a[0] - b[0]) + fabs(a[1] - b[1]); }

/* Rate at which half-plane j's slack falls moving along d: a_j . d, the same bits as the walk's ratio test. */
static inline double rate_along(const td_polygon *P, int j, const double d[2])
{
    const int k2 = j & ~1;
    const double s = P->ax[k2] * d[0] + P->ay[k2] * d[1];
    return (j & 1) ? -s : s;
}

/* 1 when, at a vertex where exactly lines a and b are active, choose_outgoing takes b: a . rot90(a_b) < 0 (the two
 * candidates' values are exact negatives of each other, so exactly one is negative unless the lines are parallel). */
static inline int leaves_along(const td_polygon *P, int a, int b)
{
    return P->ax[a] * -P->ay[b] + P->ay[a] * P->ax[b] < -TD_EPS_DIR;
}

/* The warm start's whole polygon, confirmed instead of walked: along a trajectory the polygon's combinatorics (which
 * lines cross at which vertex, in which order) almost never changes from one tick to the next. The walk's steps are
 * replayed with the lines it took last time (vertex i arrives along lines[i][0] and is blocked by lines[i][1]) --
 * the same operations on the same numbers, so the vertices are bit-identical to the walk's -- with neither the
 * choice of outgoing edge nor the ratio test over every cable. Accepted only when the walk would certainly have
 * made the same choices:
 *  - at every vertex, every other half-plane is strictly satisfied (slack > tol): the active set is the vertex's two
 *    lines, the outgoing edge is the one of the two that keeps the other satisfied, and no other line can block a
 *    segment both of whose ends satisfy it strictly, so the ratio test's winner is the stored line;
 *  - the step back from the last vertex lands on the first one within the walk's closing tolerance, every other
 *    half-plane's slack at the first vertex exceeds tol by more than that tolerance (so it stays strictly satisfied
 *    where the step lands), and no earlier vertex is that close to it (the walk would have closed there); no stored
 *    blocking line is one already active where its step starts.
 * Anything else (a vertex gone, three lines through one vertex, a sliver) is left to the walk.
 * Returns 1 with out->vertices, vertex_lines, n_vertices filled as the walk fills them; 0 if not confirmed (out's
 * vertices are then overwritten by the walk). */
static int confirm_previous(const td_polygon *P, const cspr_td_warm_start *ws, cspr_td_result *out)
{
    enum { M = CSPR_DOF + 2 };
    const int q = ws->n_pairs;
    if (q < 3 || q > CSPR_MAX_VERTICES) return 0;
    for (int i = 0; i < q; ++i) {
        const int p = ws->pairs[i][0], r = ws->pairs[i][1];
        if (p < 0 || r < 0 || p >= 2 * M || r >= 2 * M || !(P->valid & BIT(p)) || !(P->valid & BIT(r))) return 0;
        /* the chain: vertex i >= 2 arrives along the line that blocked vertex i - 1; vertex 1 along one of v0's */
        if (i >= 2 && p != ws->pairs[i - 1][1]) return 0;
    }
    const int p0 = ws->pairs[0][0], q0 = ws->pairs[0][1], h1 = ws->pairs[1][0];
    if (h1 != p0 && h1 != q0) return 0;
    const int last = ws->pairs[q - 1][1], g = (last == p0) ? q0 : p0; /* back to v0 along `last`, blocked by g */
    if ((last != p0 && last != q0) || last == h1) return 0;

    const double close_tol = 10.0 * P->tol; /* the walk's */
    double v[2], slack[CSPR_MAX_HALFPLANES];
    uint32_t act;
    if (!td_intersect(P, p0, q0, v)) return 0;
    const double v0[2] = {v[0], v[1]};
    out->vertices[0] = v[0];
    out->vertices[1] = v[1];
    out->vertex_lines[0] = p0;
    out->vertex_lines[1] = q0;
    int arrived = (h1 == p0) ? q0 : p0; /* at v0 the walk leaves along h1, so the "other" line there is this one */
    for (int i = 1; i <= q; ++i) {
        act = td_slacks(P, v, slack);
        if (act & ~(BIT(arrived) | BIT(i == 1 ? h1 : ws->pairs[i - 1][1]))) return 0; /* a third line active */
        if (i == 1) {
            /* the last step lands within close_tol (L1) of v0, where a line's slack differs from v0's by at most
             * that (unit normals): every line but v0's two must keep a slack above tol there, so that none blocks
             * the last edge before g does */
            uint32_t near = 0u;
            const double keep = P->tol + close_tol;
            _Pragma("GCC unroll 16")
            for (int j = 0; j < 2 * M; ++j) near |= (uint32_t)(slack[j] <= keep) << j;
            if (near & ~(BIT(p0) | BIT(q0))) return 0;
        }
        const int h = (i < q) ? ws->pairs[i][0] : last, l = (i < q) ? ws->pairs[i][1] : g;
        /* the walk leaves along h (the rule of choose_outgoing) and never takes a line active here as blocking */
        if (l == arrived || !leaves_along(P, arrived, h)) return 0;
        const double d[2] = {-P->ay[h], P->ax[h]};
        const double rate = rate_along(P, l, d);
        if (!(rate > TD_EPS_DIR)) return 0;
        const double alpha = cspr_dmax(slack[l], 0.0) / rate;
        const double vn[2] = {v[0] + alpha * d[0], v[1] + alpha * d[1]};
        const double back = dist1(vn, v0);
        if (i == q) {
            if (!(back <= close_tol)) return 0; /* the walk's close */
            break;
        }
        if (!(back > close_tol)) return 0; /* the walk would have closed here */
        out->vertices[2 * i] = vn[0];
        out->vertices[2 * i + 1] = vn[1];
        out->vertex_lines[2 * i] = h;
        out->vertex_lines[2 * i + 1] = l;
        v[0] = vn[0];
        v[1] = vn[1];
        arrived = h;
    }
    out->n_vertices = q;
    return 1;
}

cspr_status td_centroid_walk(const td_polygon *P, const cspr_td_warm_start *ws, cspr_td_result *out)
{
    /* m = 8 (degree of redundancy 2) is the only case the walk serves: a constant trip count lets the compiler unroll
     * the ratio test */
    if (P->m != CSPR_DOF + 2) return CSPR_UNSUPPORTED;
    const int m = CSPR_DOF + 2;
    double v0[2];
    int pair[2] = {-1, -1};
    int found = 0, tested = 0;
    double slack[CSPR_MAX_HALFPLANES];
    uint32_t act_v0 = 0u;
    out->warm_started = 0;
    out->n_vertices = 0;

    if (P->valid == 0u) {
        /* every cable fixed by W alone and in bounds: lambda is free but irrelevant; the polygon is the plane.
         * Cannot happen for an orthonormal m x 2 basis (rows' squared norms sum to 2); treat as numerical. */
        return CSPR_ITERATION_LIMIT;
    }
    if (ws && confirm_previous(P, ws, out)) {
        out->warm_started = 1;
        out->iterations = out->n_vertices; /* the walk's steps, replayed */
        return CSPR_OK;
    }
    out->n_vertices = 0;
    if (ws) {
        const int n = ws->n_pairs < CSPR_MAX_VERTICES ? ws->n_pairs : CSPR_MAX_VERTICES;
        for (int i = 0; i < n && !found; ++i) {
            const int p = ws->pairs[i][0], q = ws->pairs[i][1];
            if (p < 0 || q < 0 || p >= 2 * m || q >= 2 * m) continue;
            if (!(P->valid & BIT(p)) || !(P->valid & BIT(q))) continue;
            ++tested;
            /* the slacks of the candidate decide its feasibility and, if it is kept, start the walk */
            if (td_intersect(P, p, q, v0) && td_slacks_feasible(P, v0, slack, &act_v0)) {
                pair[0] = p;
                pair[1] = q;
                found = 1;
                out->warm_started = 1;
            }
        }
    }
    if (!found) {
        found = search_first_vertex(P, v0, pair, &tested);
        if (found) act_v0 = td_slacks(P, v0, slack);
    }
    out->iterations = 0;
    if (!found) return CSPR_INFEASIBLE;

    /* slacks of every half-plane at the current vertex: give the active set and feed the ratio test */
    const uint32_t act0 = act_v0 | BIT(pair[0]) | BIT(pair[1]);
    uint32_t act = act0;
    double v[2] = {v0[0], v0[1]};
    int q = 0;
    out->vertices[0] = v0[0];
    out->vertices[1] = v0[1];
    out->vertex_lines[0] = pair[0];
    out->vertex_lines[1] = pair[1];
    q = 1;
    const double close_tol = 10.0 * P->tol; /* distinct vertices of a sliver can be a few tol apart */
    const int max_steps = 2 * m + 2;

    for (int step = 0; step < max_steps; ++step) {
        out->iterations = step + 1;
        const int h = choose_outgoing(P, act);
        if (h < 0) {
            if (q == 1) {
                out->n_vertices = 1; /* the polygon is a single point */
                return CSPR_DEGENERATE;
            }
            return CSPR_ITERATION_LIMIT;
        }
        double d[2];
        edge_direction(P, h, d);
        /* ratio test (11): the nearest line crossed moving from v along d; for each cable only the bound that
         * the sign of n_k . d selects (s_k in the paper) can be reached. */
        double alpha = INFINITY;
        int l = -1;
        const int hc = h >> 1;
        /* absent half-planes have a null normal: s = 0, skipped as parallel below, with no test of P->valid */
        _Pragma("GCC unroll 8")
        for (int k = 0; k < m; ++k) {
            if (k == hc) continue;
            const double s = P->ax[2 * k] * d[0] + P->ay[2 * k] * d[1];
            int j;
            double rate;
            if (s > TD_EPS_DIR) {
                j = 2 * k;
                rate = s;
            } else if (s < -TD_EPS_DIR) {
                j = 2 * k + 1;
                rate = -s;
            } else {
                continue; /* parallel to the edge: never bounds it */
            }
            if (act & BIT(j)) continue; /* already active here and not blocking (choose_outgoing checked) */
            /* compare slack / rate with alpha without dividing until a candidate wins */
            if (slack[j] < alpha * rate) {
                alpha = cspr_dmax(slack[j], 0.0) / rate;
                l = j;
            }
        }
        if (l < 0) return CSPR_ITERATION_LIMIT; /* unbounded edge: impossible for a bounded polygon */
        const double vn[2] = {v[0] + alpha * d[0], v[1] + alpha * d[1]};
        const double back = fabs(vn[0] - v0[0]) + fabs(vn[1] - v0[1]);
        /* closed when the new vertex is v0 itself: both its lines (the edge walked and the blocking one) are active
         * at v0, and it lies there; a sliver's far corner can be close to v0 but is not on both of v0's lines */
        if (((act0 & BIT(l)) && (act0 & BIT(h)) && back <= close_tol) || (q >= 2 && back <= P->tol)) {
            out->n_vertices = q;
            return q >= 3 ? CSPR_OK : CSPR_DEGENERATE; /* closed: back at the first vertex */
        }
        if (q >= CSPR_MAX_VERTICES) return CSPR_ITERATION_LIMIT;
        out->vertices[2 * q] = vn[0];
        out->vertices[2 * q + 1] = vn[1];
        out->vertex_lines[2 * q] = h;
        out->vertex_lines[2 * q + 1] = l;
        ++q;
        v[0] = vn[0];
        v[1] = vn[1];
        act = td_slacks(P, v, slack) | BIT(h) | BIT(l);
    }
    return CSPR_ITERATION_LIMIT;
}
