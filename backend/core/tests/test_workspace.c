/* C tests of the static wrench-feasible workspace grid (cspr_workspace_grid): agreement with per-point cold
 * cspr_td_solve calls, the reference cases of shared/data/cogiro.json (one feasible, one infeasible), bad input,
 * and the time of a 61 x 45 and a 201 x 201 grid (printed). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "test_support.h"
#include "cspr/kinematics.h"
#include "cspr/tension_distribution.h"
#include "cspr/workspace.h"

#define PI 3.14159265358979323846
#define M 8
#define MAX_CELLS (201 * 201)

static const double G[3] = {0.0, 0.0, -9.81};
static double T_MIN[M], T_MAX[M];

/* caller-provided outputs, static: 201 x 201 doubles would be large on the stack */
static unsigned char g_feasible[MAX_CELLS];
static double g_margin[MAX_CELLS];

static const double *A = &COGIRO_A[0][0], *B = &COGIRO_B[0][0];

static void set_bounds(double lo, double hi)
{
    for (int k = 0; k < M; ++k) {
        T_MIN[k] = lo;
        T_MAX[k] = hi;
    }
}

/* The grid function's sampling, restated: numpy.linspace. */
static double sample(double lo, double hi, int n, int i)
{
    if (n == 1) return lo;
    if (i == n - 1) return hi;
    return (double)i * ((hi - lo) / (double)(n - 1)) + lo;
}

static cspr_status grid(double mass, double z, const double rpy[3], double x0, double x1, int nx, double y0, double y1,
                        int ny, int64_t *ns)
{
    return cspr_workspace_grid(A, B, M, mass, COGIRO_COM, G, T_MIN, T_MAX, z, rpy, x0, x1, nx, y0, y1, ny, g_feasible,
                               g_margin, ns);
}

/* Every grid point against a cold, independent cspr_td_solve at the same pose. */
static void check_agreement(double mass, double z, const double rpy[3], int nx, int ny)
{
    const double x0 = -7.0, x1 = 7.0, y0 = -5.0, y1 = 5.0;
    int64_t ns = -1;
    CHECK(grid(mass, z, rpy, x0, x1, nx, y0, y1, ny, &ns) == CSPR_OK, "grid");
    CHECK(ns > 0, "compute_ns %lld", (long long)ns);
    int mismatches = 0, n_feasible = 0;
    double worst = 0.0;
    for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
            const double pose[6] = {sample(x0, x1, nx, i), sample(y0, y1, ny, j), z, rpy[0], rpy[1], rpy[2]};
            double W[6 * M], f[6];
            cspr_td_result r;
            int ok = 0;
            if (cspr_wrench_matrix(A, B, M, pose, W, NULL) == CSPR_OK) {
                CHECK(cspr_static_wrench(mass, COGIRO_COM, pose, G, f) == CSPR_OK, "static wrench");
                ok = cspr_status_is_success(cspr_td_solve(W, f, T_MIN, T_MAX, M, CSPR_TD_CENTROID, NULL, &r));
            }
            const int k = j * nx + i;
            if (g_feasible[k] != ok) ++mismatches;
            n_feasible += ok;
            const double want = ok ? r.margin_tension : 0.0;
            worst = fmax(worst, fabs(g_margin[k] - want) / (1.0 + fabs(want)));
        }
    CHECK(mismatches == 0, "%d of %d points disagree (mass %g, z %g)", mismatches, nx * ny, mass, z);
    CHECK(worst < 1e-9, "margin differs by %.3g relative", worst);
    CHECK(n_feasible > 0 && n_feasible < nx * ny, "%d of %d feasible: the grid should cross the boundary", n_feasible,
          nx * ny);
    printf("agreement (mass %g kg, z %g m, rpy %g %g %g rad): %d x %d, %d feasible, worst margin diff %.2g\n", mass, z,
           rpy[0], rpy[1], rpy[2], nx, ny, n_feasible, worst);
}

/* shared/data/cogiro.json reference_static_cases: (0, 0, 2) level is feasible, min centroid tension 346.717 N;
 * (6.5, 4.5, 0.5) level is infeasible. t in [100, 5000] N, the 2016 platform (91.058 kg). */
static void test_reference_points(void)
{
    const double level[3] = {0.0, 0.0, 0.0};
    memset(g_feasible, 7, 4);
    CHECK(grid(COGIRO_MASS, 2.0, level, 0.0, 0.0, 1, 0.0, 0.0, 1, NULL) == CSPR_OK, "single point");
    CHECK(g_feasible[0] == 1, "(0, 0, 2) should be feasible");
    CHECK(fabs(g_margin[0] - (346.717 - 100.0)) < 2e-3, "margin %.4f N, want 246.717", g_margin[0]);

    CHECK(grid(COGIRO_MASS, 0.5, level, 6.5, 6.5, 1, 4.5, 4.5, 1, NULL) == CSPR_OK, "single point");
    CHECK(g_feasible[0] == 0 && g_margin[0] == 0.0, "(6.5, 4.5, 0.5) should be infeasible");

    /* the same points inside grids: x in {-6.5, 0, 6.5}, y in {-4.5, 0, 4.5} */
    CHECK(grid(COGIRO_MASS, 2.0, level, -6.5, 6.5, 3, -4.5, 4.5, 3, NULL) == CSPR_OK, "3 x 3");
    CHECK(g_feasible[1 * 3 + 1] == 1, "centre of the 3 x 3 grid at z = 2");
    CHECK(fabs(g_margin[1 * 3 + 1] - 246.717) < 2e-3, "margin %.4f N", g_margin[4]);
    CHECK(grid(COGIRO_MASS, 0.5, level, -6.5, 6.5, 3, -4.5, 4.5, 3, NULL) == CSPR_OK, "3 x 3");
    CHECK(g_feasible[2 * 3 + 2] == 0 && g_margin[2 * 3 + 2] == 0.0, "corner (6.5, 4.5) of the grid at z = 0.5");

    /* NULL margin is allowed */
    CHECK(cspr_workspace_grid(A, B, M, COGIRO_MASS, COGIRO_COM, G, T_MIN, T_MAX, 2.0, level, 0.0, 0.0, 1, 0.0, 0.0, 1,
                              g_feasible, NULL, NULL) == CSPR_OK && g_feasible[0] == 1,
          "margin NULL");
}

static void test_bad_inputs(void)
{
    const double level[3] = {0.0, 0.0, 0.0}, bad_rpy[3] = {0.0, INFINITY, 0.0};
    const double nan = NAN, mass = COGIRO_MASS;
    double a_nan[M * 3], lo[M], hi[M];
    memcpy(a_nan, A, sizeof a_nan);
    a_nan[7] = NAN;
    memcpy(lo, T_MIN, sizeof lo);
    memcpy(hi, T_MAX, sizeof hi);
    lo[3] = hi[3];
    memset(g_feasible, 7, 16);
    int64_t ns = -1;
#define WS(a_, m_, mass_, lo_, hi_, z_, rpy_, x0, x1, nx, y0, y1, ny, feas)                                          \
    cspr_workspace_grid(a_, B, m_, mass_, COGIRO_COM, G, lo_, hi_, z_, rpy_, x0, x1, nx, y0, y1, ny, feas, g_margin, \
                        &ns)
    const cspr_status INV = CSPR_INVALID_INPUT;
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 0, -1.0, 1.0, 2, g_feasible) == INV, "nx = 0");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 1025, -1.0, 1.0, 2, g_feasible) == INV, "nx = 1025");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, -3, g_feasible) == INV, "ny < 0");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 1025, g_feasible) == INV, "ny = 1025");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, 1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "x_min == x_max");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, 1.0, -1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "x_min > x_max");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, 1.0, -1.0, 1, -1.0, 1.0, 2, g_feasible) == INV, "nx 1, reversed");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, 0.5, 0.5, 2, g_feasible) == INV, "y_min == y_max");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1e308, 1e308, 2, -1.0, 1.0, 2, g_feasible) == INV, "span inf");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, nan, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "z NaN");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, nan, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "x_min NaN");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, INFINITY, 2, g_feasible) == INV, "y_max inf");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, bad_rpy, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "rpy inf");
    CHECK(WS(a_nan, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "a NaN");
    CHECK(WS(A, M, -1.0, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "mass < 0");
    CHECK(WS(A, M, nan, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "mass NaN");
    CHECK(WS(A, M, mass, lo, hi, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "t_min == t_max");
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, NULL) == INV, "feasible NULL");
    CHECK(WS(NULL, M, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "a NULL");
    CHECK(WS(A, 5, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "m = 5");
    CHECK(WS(A, 17, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "m = 17");
    CHECK(ns >= 0, "compute_ns written on failure");
    for (int k = 0; k < 16; ++k) CHECK(g_feasible[k] == 7, "output %d touched by a refused call", k);
    CHECK(WS(A, 6, mass, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == CSPR_UNSUPPORTED,
          "m = 6: the centroid method needs m = 8");
    /* a weight beyond the TD's magnitude bound is refused by the TD at the first point: outputs zeroed */
    CHECK(WS(A, M, 1e13, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == INV, "huge mass");
    for (int k = 0; k < 4; ++k) CHECK(g_feasible[k] == 0 && g_margin[k] == 0.0, "output %d not zeroed", k);
    /* nx == 1 with x_min == x_max, and an empty platform (mass 0: only the t_min pre-tension balance) are valid */
    CHECK(WS(A, M, mass, T_MIN, T_MAX, 2.0, level, 0.3, 0.3, 1, -1.0, 1.0, 3, g_feasible) == CSPR_OK, "nx = 1");
    CHECK(WS(A, M, 0.0, T_MIN, T_MAX, 2.0, level, -1.0, 1.0, 2, -1.0, 1.0, 2, g_feasible) == CSPR_OK, "mass 0");
#undef WS
}

static void time_grid(int nx, int ny)
{
    const double level[3] = {0.0, 0.0, 0.0};
    int64_t best = INT64_MAX;
    for (int rep = 0; rep < 5; ++rep) {
        int64_t ns = 0;
        CHECK(grid(COGIRO_MASS, 2.0, level, -7.0, 7.0, nx, -5.0, 5.0, ny, &ns) == CSPR_OK, "timed grid");
        if (ns < best) best = ns;
    }
    int n_feasible = 0;
    for (int k = 0; k < nx * ny; ++k) n_feasible += g_feasible[k];
    printf("time: %d x %d grid (%d points, z 2 m, level, %g kg, x in [-7, 7], y in [-5, 5] m): %.2f ms best of 5, "
           "%.2f us per point, %.1f %% feasible\n",
           nx, ny, nx * ny, COGIRO_MASS, (double)best * 1e-6, (double)best * 1e-3 / (nx * ny),
           100.0 * n_feasible / (nx * ny));
}

int main(void)
{
    set_bounds(100.0, 5000.0);
    const double level[3] = {0.0, 0.0, 0.0}, tilted[3] = {10.0 * PI / 180, -5.0 * PI / 180, 20.0 * PI / 180};
    check_agreement(COGIRO_MASS, 2.0, level, 29, 21);
    check_agreement(COGIRO_MASS + 300.0, 1.0, tilted, 29, 21);
    check_agreement(COGIRO_MASS, 4.5, level, 29, 21);
    test_reference_points();
    test_bad_inputs();
    time_grid(61, 45);
    time_grid(201, 201);
    return test_summary();
}
