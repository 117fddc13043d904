/* Private: the feasible polygon of the tension distribution in the nullspace plane (lambda coordinates).
 *
 * With t = t_p + N lambda (N m x 2, orthonormal columns), cable k gives the two half-planes (4) of the paper:
 *   n_k . lambda <= t_max_k - t_p_k   (id 2k)      -n_k . lambda <= -(t_min_k - t_p_k)   (id 2k + 1)
 * Each is stored with a unit normal a_h so that slacks c_h - a_h . lambda are distances [N].
 * A cable whose row n_k is (numerically) zero has its tension fixed by W alone: it contributes no half-plane,
 * but makes the problem infeasible if t_p_k is out of bounds.
 */
#ifndef CSPR_TD_POLYGON_H
#define CSPR_TD_POLYGON_H

#include <stdint.h>

#include "cspr/tension_distribution.h"

typedef struct {
    int m;
    uint32_t valid;                     /* bit h set: half-plane h exists (cable row not zero); the others have a
                                         * null normal and c = +inf, so loops need not test the bit */
    double ax[CSPR_MAX_HALFPLANES];     /* unit outward normal, x */
    double ay[CSPR_MAX_HALFPLANES];     /* unit outward normal, y */
    double c[CSPR_MAX_HALFPLANES];      /* offset [N]: a . lambda <= c */
    double scale;                       /* max(|t_min|, |t_max|, |t_p|) [N] (1 if all zero) */
    double tol;                         /* feasibility / activity tolerance [N] */
} td_polygon;

/* Threshold below which |n_k| counts as a zero row (rows of an orthonormal basis have norm <= 1). */
#define TD_ZERO_ROW 1e-9
/* Relative tolerances (times scale). */
#define TD_TOL_FEASIBLE 1e-9
#define TD_TOL_TENSION 1e-9
/* Directions: sines / cosines below this count as zero (parallel lines). Rows of a numerically computed nullspace
 * carry relative errors around 1e-10 when W is ill-conditioned: lines closer to parallel than that have crossings
 * that are noise, not vertices. */
#define TD_EPS_DIR 1e-9
/* Largest violation rate a_j . d accepted for an outgoing edge when no direction is strictly admissible. */
#define TD_EPS_RELAXED 1e-6

/* Build the half-planes. Returns CSPR_INFEASIBLE if a zero-row cable's fixed tension is out of bounds. */
cspr_status td_polygon_build(const double *t_p, const double *N, const double *t_min, const double *t_max, int m,
                             td_polygon *P);

/* Crossing of the lines of half-planes p and q; 0 if (near) parallel. */
int td_intersect(const td_polygon *P, int p, int q, double v[2]);

/* 1 if v satisfies every half-plane within tol. */
int td_feasible(const td_polygon *P, const double v[2]);

/* Half-planes whose slack at v is <= tol. */
uint32_t td_active_set(const td_polygon *P, const double v[2]);

/* The same, also writing every half-plane's slack c_h - a_h . v into slack[] (+inf for absent ones). */
uint32_t td_slacks(const td_polygon *P, const double v[2], double slack[]);

/* Both: the slacks and active set at v, and 1 if v is feasible (the same test as td_feasible). */
int td_slacks_feasible(const td_polygon *P, const double v[2], double slack[], uint32_t *act);

/* Smallest slack of v over all half-planes: its distance to the nearest edge line when v is inside [N]. */
double td_min_slack(const td_polygon *P, const double v[2]);

/* Area-weighted centroid of an ordered (CCW) polygon of q vertices, computed relative to the first vertex for
 * accuracy ((14)-(15) of the paper). Returns the area, or 0 when the polygon is a point or a segment thinner than
 * tol (area <= tol * diameter): the centroid is then the midpoint of its two farthest vertices. */
double td_polygon_centroid(const double *vertices, int q, double tol, double centroid[2]);

/* The two methods that find the polygon. Fill out->vertices, vertex_lines, n_vertices, iterations, warm_started.
 * Return CSPR_OK (area > 0), CSPR_DEGENERATE (segment or point), CSPR_INFEASIBLE or CSPR_ITERATION_LIMIT. */
cspr_status td_centroid_walk(const td_polygon *P, const cspr_td_warm_start *ws, cspr_td_result *out);
cspr_status td_enumerate_vertices(const td_polygon *P, cspr_td_result *out);

#endif
