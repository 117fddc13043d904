/* Static wrench-feasible workspace on a grid: wrench matrix, static wrench and centroid TD per grid point.
 * See cspr/workspace.h. */
#include "cspr/workspace.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "cspr/tension_distribution.h"
#include "monotonic_clock.h"

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* A grid axis is valid when its ends are finite, ordered (strictly unless n == 1) and their span is finite. */
static int axis_ok(double lo, double hi, int n)
{
    if (n < 1 || n > CSPR_WORKSPACE_MAX_N) return 0;
    if (!isfinite(lo) || !isfinite(hi) || !isfinite(hi - lo)) return 0;
    return n == 1 ? lo <= hi : lo < hi;
}

/* Sample i of n on [lo, hi], as numpy.linspace computes it: lo + i * step, the last one exactly hi. */
static double axis_sample(double lo, double hi, int n, int i)
{
    if (n == 1) return lo;
    if (i == n - 1) return hi;
    return (double)i * ((hi - lo) / (double)(n - 1)) + lo;
}

static cspr_status check_inputs(const double *a, const double *b, int m, double mass, const double com[3],
                                const double gravity[3], const double *t_min, const double *t_max, double z,
                                const double rpy[3], double x_min, double x_max, int nx, double y_min, double y_max,
                                int ny, const unsigned char *feasible)
{
    if (!a || !b || !com || !gravity || !t_min || !t_max || !rpy || !feasible) return CSPR_INVALID_INPUT;
    if (m < CSPR_DOF || m > CSPR_MAX_CABLES) return CSPR_INVALID_INPUT;
    if (!axis_ok(x_min, x_max, nx) || !axis_ok(y_min, y_max, ny)) return CSPR_INVALID_INPUT;
    if (!isfinite(mass) || mass < 0.0 || !isfinite(z)) return CSPR_INVALID_INPUT;
    if (!all_finite(a, 3 * m) || !all_finite(b, 3 * m) || !all_finite(com, 3) || !all_finite(gravity, 3) ||
        !all_finite(rpy, 3) || !all_finite(t_min, m) || !all_finite(t_max, m))
        return CSPR_INVALID_INPUT;
    for (int k = 0; k < m; ++k)
        if (!(t_min[k] < t_max[k])) return CSPR_INVALID_INPUT;
    if (m != CSPR_DOF + 2) return CSPR_UNSUPPORTED;
    return CSPR_OK;
}

/* One grid point: 1 if the centroid TD succeeds (its margin into *margin), 0 if the point is infeasible, -1 with
 * the status in *fatal if the TD refuses the problem itself (the same would happen at every point). */
static int solve_point(const double *a, const double *b, int m, const double pose[6], const double f[6],
                       const double *t_min, const double *t_max, cspr_td_warm_start *ws, cspr_td_result *r,
                       double *margin, cspr_status *fatal)
{
    double W[CSPR_DOF * CSPR_MAX_CABLES];
    *margin = 0.0;
    const cspr_status gst = cspr_wrench_matrix(a, b, m, pose, W, NULL);
    if (gst == CSPR_DEGENERATE_GEOMETRY) return 0; /* a cable of zero length: no wrench matrix here */
    if (gst != CSPR_OK) {
        *fatal = gst;
        return -1;
    }
    const cspr_status st = cspr_td_solve(W, f, t_min, t_max, m, CSPR_TD_CENTROID, ws, r);
    if (cspr_status_is_success(st)) {
        *margin = r->margin_tension;
        return 1;
    }
    if (st == CSPR_INVALID_INPUT || st == CSPR_UNSUPPORTED) {
        *fatal = st;
        return -1;
    }
    return 0; /* infeasible, rank deficient, iteration limit */
}

cspr_status cspr_workspace_grid(const double *a, const double *b, int m, double mass, const double com[3],
                                const double gravity[3], const double *t_min, const double *t_max, double z,
                                const double rpy[3], double x_min, double x_max, int nx, double y_min, double y_max,
                                int ny, unsigned char *feasible, double *margin, int64_t *compute_ns)
{
    const int64_t t0 = cspr_monotonic_ns();
    cspr_status st = check_inputs(a, b, m, mass, com, gravity, t_min, t_max, z, rpy, x_min, x_max, nx, y_min, y_max,
                                  ny, feasible);
    if (st == CSPR_OK) {
        /* the static wrench depends on the orientation only: once for the whole grid */
        double pose[6] = {x_min, y_min, z, rpy[0], rpy[1], rpy[2]};
        double f[CSPR_DOF];
        st = cspr_static_wrench(mass, com, pose, gravity, f);
        cspr_td_result r;
        cspr_td_warm_start ws;
        for (int j = 0; j < ny && st == CSPR_OK; ++j) {
            pose[1] = axis_sample(y_min, y_max, ny, j);
            memset(&ws, 0, sizeof ws); /* each row is a path of its own */
            for (int i = 0; i < nx; ++i) {
                pose[0] = axis_sample(x_min, x_max, nx, i);
                double mg;
                const int ok = solve_point(a, b, m, pose, f, t_min, t_max, &ws, &r, &mg, &st);
                if (ok < 0) break;
                feasible[(size_t)j * (size_t)nx + (size_t)i] = (unsigned char)ok;
                if (margin) margin[(size_t)j * (size_t)nx + (size_t)i] = mg;
            }
        }
        if (st != CSPR_OK) { /* refused midway: leave no partial grid behind */
            memset(feasible, 0, (size_t)nx * (size_t)ny);
            if (margin) memset(margin, 0, (size_t)nx * (size_t)ny * sizeof *margin);
        }
    }
    if (compute_ns) *compute_ns = cspr_monotonic_ns() - t0;
    return st;
}
