/* C tests of the trajectory generator (cspr/trajectory.h): exact endpoints and rest at every waypoint, limits
 * respected on a fine sampling and reached by the binding constraint, C^1 / C^2 continuity by finite differences,
 * straight-line synchronisation of the 6 axes, the paper's Table I sequence, single and duplicate waypoints, the
 * 64-waypoint bound, clamping of t, segment index, bad input. Built plainly and with ASan + UBSan by `make test`. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "test_support.h"
#include "cspr/trajectory.h"

#define PI 3.14159265358979323846
#define DEG (PI / 180.0)

/* Peaks of the quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: s' (1.875), |s''| (10/sqrt(3)), |s'''| (60, at the
 * segment ends). Written out here rather than taken from the implementation. */
#define PEAK_V 1.875
#define PEAK_A (10.0 / sqrt(3.0))
#define PEAK_J 60.0

#define H_FD 0.5e-3 /* finite-difference step and grid: one 2 kHz control period [s] */


/* A path exercising all four constraints (see expected_binding), rotations, a duplicate waypoint and the dwell. */
static const double W_MIX[8][6] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {1.2, -0.4, 0.8, 0.1, -0.2, 0.3},      /* long translation: linear speed binds */
    {1.25, -0.4, 0.8, 0.1, -0.2, 0.3},     /* 5 cm: linear acceleration binds */
    {1.25, -0.4, 0.8, 0.9, -0.2, 0.3},     /* pure rotation of phi: angular rate binds */
    {1.25, -0.38, 0.8, 0.9, -0.25, 0.3},   /* small rotation of theta: angular acceleration binds */
    {-2.0, 1.5, 2.5, -0.5, 0.4, -1.2},     /* everything moves */
    {-2.0, 1.5, 2.5, -0.5, 0.4, -1.2},     /* duplicate */
    {0.3, 0.2, 1.0, 0.0, 0.0, 0.0},
};
static const cspr_traj_limits LIM_MIX = {0.8, 1.5, 0.6, 2.0, 0.25};

/* The paper's Table I pick-and-place sequence [m, deg] */
static const double TABLE1[10][6] = {
    {0, 0, 0, 0, 0, 0},       {0.5, 0.5, 2, 0, 0, 0},  {2.5, 2.5, 2, 0, 0, 0}, {3, 3, 0, 0, 0, 0},
    {3, 2.5, 2, 0, 0, 0},     {2.5, -2.5, 2, 0, 0, 0}, {2.5, -3, 2, 0, 0, 0},  {-3, -3, 0, 0, 0, 0},
    {-2.5, -2.5, 2, 0, 0, 0}, {-0.5, -0.5, 2, 0, 0, 0},
};

static double norm3(const double *v) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

static double lin_dist(const double *a, const double *b)
{
    const double d[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    return norm3(d);
}

/* Constraint c of a segment: 0 linear speed, 1 linear acceleration, 2 + 2j rate / 3 + 2j acceleration of angle j.
 * Its own minimal duration [s] from the limit formula (independent of the implementation). */
static double constraint_duration(const double *a, const double *b, const cspr_traj_limits *lim, int c)
{
    const double d = (c < 2) ? lin_dist(a, b) : fabs(b[3 + (c - 2) / 2] - a[3 + (c - 2) / 2]);
    const int is_acc = (c % 2 == 1);
    const double limit =
        (c < 2) ? (is_acc ? lim->a_max_lin : lim->v_max_lin) : (is_acc ? lim->a_max_ang : lim->v_max_ang);
    return is_acc ? sqrt(d * PEAK_A / limit) : d * PEAK_V / limit;
}

static double expected_duration(const double *a, const double *b, const cspr_traj_limits *lim, int *binding)
{
    double T = 0.0;
    if (binding) *binding = -1;
    for (int c = 0; c < 8; ++c) {
        const double Tc = constraint_duration(a, b, lim, c);
        if (Tc > T) {
            T = Tc;
            if (binding) *binding = c;
        }
    }
    return T;
}

/* Time at which waypoint k is reached / left [s] */
static double arrival(const cspr_trajectory *tr, int k)
{
    return k == 0 ? 0.0 : tr->seg_start[k - 1] + tr->seg_duration[k - 1];
}
static double departure(const cspr_trajectory *tr, int k) { return k == tr->n - 1 ? tr->total : tr->seg_start[k]; }

static int all_zero(const double *v)
{
    for (int i = 0; i < 6; ++i)
        if (v[i] != 0.0) return 0;
    return 1;
}
static int equal6(const double *u, const double *v)
{
    for (int i = 0; i < 6; ++i)
        if (u[i] != v[i]) return 0;
    return 1;
}

static void plan_ok(cspr_trajectory *tr, const double (*w)[6], int n, const cspr_traj_limits *lim, const char *what)
{
    const cspr_status st = cspr_trajectory_plan(tr, w, n, lim);
    CHECK(st == CSPR_OK, "%s: status %s", what, cspr_status_name(st));
}

/* --- properties checked on every planned trajectory -------------------------------------------------------- */

/* Durations match the formula; the pose at every waypoint is exact, with zero velocity and acceleration, on
 * arrival, in the middle of the dwell and on departure. */
static void check_waypoints(const cspr_trajectory *tr, const double (*w)[6], const cspr_traj_limits *lim,
                            const char *what)
{
    double x[6], xd[6], xdd[6];
    CHECK(tr->n >= 1, "%s: n = %d", what, tr->n);
    for (int k = 0; k + 1 < tr->n; ++k) {
        const double T = expected_duration(w[k], w[k + 1], lim, NULL);
        CHECK(fabs(tr->seg_duration[k] - T) <= 1e-12 * T, "%s: segment %d duration %.17g, expected %.17g", what, k,
              tr->seg_duration[k], T);
        const double dwell = (k + 2 < tr->n) ? lim->dwell_s : 0.0;
        CHECK(fabs(departure(tr, k + 1) - arrival(tr, k + 1) - dwell) <= 1e-12 * (1.0 + tr->total),
              "%s: dwell at waypoint %d", what, k + 1);
    }
    CHECK(tr->total == arrival(tr, tr->n - 1), "%s: total", what);
    CHECK(cspr_trajectory_duration(tr) == tr->total, "%s: duration()", what);
    for (int k = 0; k < tr->n; ++k) {
        const double times[3] = {arrival(tr, k), 0.5 * (arrival(tr, k) + departure(tr, k)), departure(tr, k)};
        for (int j = 0; j < 3; ++j) {
            cspr_trajectory_eval(tr, times[j], x, xd, xdd);
            CHECK(equal6(x, w[k]), "%s: waypoint %d not hit exactly at t = %.17g", what, k, times[j]);
            CHECK(all_zero(xd) && all_zero(xdd), "%s: waypoint %d not at rest at t = %.17g", what, k, times[j]);
        }
    }
}

/* Limits respected on a fine sampling of each segment (to 1e-9 relative), and reached: the binding constraint
 * comes within 1e-6 of its limit. Also: the motion is the straight line, all axes on the same s. */
static void check_limits(const cspr_trajectory *tr, const cspr_traj_limits *lim, const char *what)
{
    const int N = 20000; /* samples per segment: tau step 5e-5, peak missed by < 5e-8 relative */
    double x[6], xd[6], xdd[6];
    for (int k = 0; k + 1 < tr->n; ++k) {
        const double *a = tr->waypoints[k], *b = tr->waypoints[k + 1];
        const double T = tr->seg_duration[k];
        if (T == 0.0) continue;
        double peak[8] = {0};                 /* max over samples of each constraint's quantity */
        double worst_line = 0.0;              /* deviation from the straight line through a, b */
        for (int j = 0; j <= N; ++j) {
            cspr_trajectory_eval(tr, tr->seg_start[k] + T * j / N, x, xd, xdd);
            peak[0] = fmax(peak[0], norm3(xd));
            peak[1] = fmax(peak[1], norm3(xdd));
            for (int i = 0; i < 3; ++i) {
                peak[2 + 2 * i] = fmax(peak[2 + 2 * i], fabs(xd[3 + i]));
                peak[3 + 2 * i] = fmax(peak[3 + 2 * i], fabs(xdd[3 + i]));
            }
            /* same s on every moving axis, constant on the others */
            double s_ref = NAN;
            for (int i = 0; i < 6; ++i) {
                const double d = b[i] - a[i];
                if (d == 0.0) {
                    worst_line = fmax(worst_line, fabs(x[i] - a[i]) + fabs(xd[i]) + fabs(xdd[i]));
                    continue;
                }
                const double s = (x[i] - a[i]) / d;
                if (isnan(s_ref)) s_ref = s;
                worst_line = fmax(worst_line, fabs(s - s_ref));
            }
        }
        CHECK(worst_line < 1e-12, "%s: segment %d leaves the straight line by %g", what, k, worst_line);
        double best = 0.0;
        for (int c = 0; c < 8; ++c) {
            const int is_acc = (c % 2 == 1);
            const double limit =
                (c < 2) ? (is_acc ? lim->a_max_lin : lim->v_max_lin) : (is_acc ? lim->a_max_ang : lim->v_max_ang);
            CHECK(peak[c] <= limit * (1.0 + 1e-9), "%s: segment %d constraint %d: %.17g > limit %.17g", what, k, c,
                  peak[c], limit);
            best = fmax(best, peak[c] / limit);
        }
        CHECK(best >= 1.0 - 1e-6, "%s: segment %d: no limit reached (best ratio %.12f)", what, k, best);
    }
}

/* Largest finite-difference error over a 0.5 ms grid, each divided by its allowed value (so <= 1 passes):
 *   C^1: |(x(t+h) - x(t-h)) / 2h - xd(t)|   <= J h^2 / 6  (Taylor, |x'''| <= J piecewise)
 *   C^2: |(xd(t+h) - xd(t-h)) / 2h - xdd(t)| <= J h / 2    (mean of xdd over [t-h, t+h], xdd J-Lipschitz)
 * J: per-axis bound of the jerk, 60 |d| / T^3 over the segments; 1e-9 added for rounding. A jump of the velocity
 * or of the acceleration gives an error of a quarter of the jump or more, far above these bounds. */
static double fd_error(const cspr_trajectory *tr, double *worst_c2)
{
    double J[6] = {0};
    for (int k = 0; k + 1 < tr->n; ++k) {
        const double T = tr->seg_duration[k];
        if (T == 0.0) continue;
        const double *a = tr->waypoints[k], *b = tr->waypoints[k + 1];
        const double dl = lin_dist(a, b);
        for (int i = 0; i < 6; ++i) {
            const double d = (i < 3) ? dl : fabs(b[i] - a[i]); /* linear: bound each axis by the norm */
            J[i] = fmax(J[i], PEAK_J * d / (T * T * T));
        }
    }
    const double h = H_FD;
    double worst1 = 0.0, worst2 = 0.0;
    const long steps = (long)ceil(tr->total / h) + 4;
    for (long j = -2; j <= steps; ++j) { /* a little before 0 and after the end: clamped, at rest */
        const double t = j * h;
        double xm[6], xdm[6], xddm[6], x0[6], xd0[6], xdd0[6], xp[6], xdp[6], xddp[6];
        cspr_trajectory_eval(tr, t - h, xm, xdm, xddm);
        cspr_trajectory_eval(tr, t, x0, xd0, xdd0);
        cspr_trajectory_eval(tr, t + h, xp, xdp, xddp);
        for (int i = 0; i < 6; ++i) {
            const double e1 = fabs((xp[i] - xm[i]) / (2.0 * h) - xd0[i]);
            const double e2 = fabs((xdp[i] - xdm[i]) / (2.0 * h) - xdd0[i]);
            worst1 = fmax(worst1, e1 / (J[i] * h * h / 6.0 + 1e-9));
            worst2 = fmax(worst2, e2 / (J[i] * h / 2.0 + 1e-9));
        }
    }
    *worst_c2 = worst2;
    return worst1;
}

static void check_continuity(const cspr_trajectory *tr, const char *what)
{
    double c2 = 0.0;
    const double c1 = fd_error(tr, &c2);
    CHECK(c1 <= 1.0, "%s: C1 finite-difference error %.3g x allowed", what, c1);
    CHECK(c2 <= 1.0, "%s: C2 finite-difference error %.3g x allowed", what, c2);
}

/* Segment index: in range, non-decreasing in t, k during segment k and its dwell, n - 1 once finished. */
static void check_segment_index(const cspr_trajectory *tr, const char *what)
{
    const int n = tr->n;
    int prev = 0, ok_range = 1, ok_monotone = 1;
    const long steps = (long)ceil(tr->total / H_FD) + 2;
    for (long j = 0; j <= steps; ++j) {
        const int s = cspr_trajectory_segment(tr, j * H_FD);
        if (s < 0 || s > n - 1) ok_range = 0;
        if (s < prev) ok_monotone = 0;
        prev = s;
    }
    CHECK(ok_range && ok_monotone, "%s: segment index range %d monotone %d", what, ok_range, ok_monotone);
    for (int k = 0; k + 1 < n; ++k) {
        const double t0 = tr->seg_start[k], t_end = departure(tr, k + 1); /* motion + dwell after it */
        if (t_end > t0) { /* segments with an empty slot (zero length, no dwell) are never reported */
            CHECK(cspr_trajectory_segment(tr, t0) == k, "%s: segment at start of %d", what, k);
            CHECK(cspr_trajectory_segment(tr, 0.5 * (t0 + t_end)) == k, "%s: segment inside %d", what, k);
        }
    }
    CHECK(cspr_trajectory_segment(tr, tr->total) == n - 1, "%s: finished", what);
    CHECK(cspr_trajectory_segment(tr, tr->total + 10.0) == n - 1, "%s: after the end", what);
    if (tr->n >= 2 && tr->seg_duration[n - 2] > 0.0)
        CHECK(cspr_trajectory_segment(tr, tr->total * (1.0 - 1e-12)) == n - 2, "%s: just before the end", what);
}

static void check_all(const cspr_trajectory *tr, const double (*w)[6], const cspr_traj_limits *lim, const char *what)
{
    check_waypoints(tr, w, lim, what);
    check_limits(tr, lim, what);
    check_continuity(tr, what);
    check_segment_index(tr, what);
}

/* --- tests ----------------------------------------------------------------------------------------------- */

static void test_mixed(void)
{
    cspr_trajectory tr;
    plan_ok(&tr, W_MIX, 8, &LIM_MIX, "mixed");
    check_all(&tr, W_MIX, &LIM_MIX, "mixed");
    /* the data exercises every kind of binding constraint: linear v, linear a, angular v, angular a */
    int seen[4] = {0};
    for (int k = 0; k < 7; ++k) {
        int c;
        if (expected_duration(W_MIX[k], W_MIX[k + 1], &LIM_MIX, &c) > 0.0) seen[c < 2 ? c : 2 + c % 2] = 1;
    }
    CHECK(seen[0] && seen[1] && seen[2] && seen[3], "binding kinds %d %d %d %d", seen[0], seen[1], seen[2], seen[3]);
    CHECK(tr.seg_duration[5] == 0.0, "duplicate segment duration %g", tr.seg_duration[5]);

    /* the continuity check is not vacuous: starting segment 1 in the middle of segment 0 makes x jump */
    cspr_trajectory bad = tr;
    bad.seg_start[1] = 0.5 * bad.seg_duration[0];
    double c2 = 0.0;
    CHECK(fd_error(&bad, &c2) > 1.0, "corrupted trajectory passes the C1 check");

    /* no dwell: the same path, back to back; the dwells add exactly 6 x dwell_s (6 intermediate waypoints) */
    const double with_dwell = cspr_trajectory_duration(&tr);
    cspr_traj_limits lim = LIM_MIX;
    lim.dwell_s = 0.0;
    plan_ok(&tr, W_MIX, 8, &lim, "mixed, no dwell");
    check_all(&tr, W_MIX, &lim, "mixed, no dwell");
    CHECK(fabs(with_dwell - cspr_trajectory_duration(&tr) - 6 * LIM_MIX.dwell_s) < 1e-12, "mixed: dwell total");
    printf("mixed path: 8 waypoints, duration %.6f s with dwell %.2f s, %.6f s without\n", with_dwell,
           LIM_MIX.dwell_s, cspr_trajectory_duration(&tr));
}

static void test_table1(void)
{
    double w[10][6];
    for (int k = 0; k < 10; ++k)
        for (int i = 0; i < 6; ++i) w[k][i] = (i < 3) ? TABLE1[k][i] : TABLE1[k][i] * DEG;
    const cspr_traj_limits lim = {0.5, 0.5, 0.5, 0.5, 0.0};
    cspr_trajectory tr;
    plan_ok(&tr, w, 10, &lim, "Table I");
    check_all(&tr, w, &lim, "Table I");
    double sum = 0.0;
    printf("Table I (v_max_lin 0.5 m/s, a_max_lin 0.5 m/s^2, no dwell): segments");
    for (int k = 0; k < 9; ++k) {
        int c;
        sum += expected_duration(w[k], w[k + 1], &lim, &c);
        printf(" %.4f%s", tr.seg_duration[k], c == 1 ? "(a)" : "");
        CHECK(c == 0 || c == 1, "Table I segment %d bound by an angle (%d)", k, c);
    }
    printf(" s\n");
    CHECK(fabs(cspr_trajectory_duration(&tr) - sum) <= 1e-12 * sum, "Table I total %.17g, expected %.17g",
          cspr_trajectory_duration(&tr), sum);
    printf("Table I total duration: %.6f s\n", cspr_trajectory_duration(&tr));
}

static void test_single_waypoint(void)
{
    const double w[1][6] = {{0.3, -1.2, 2.0, 0.1, -0.2, 0.3}};
    cspr_trajectory tr;
    double x[6], xd[6], xdd[6];
    plan_ok(&tr, w, 1, &LIM_MIX, "single");
    CHECK(tr.n == 1 && cspr_trajectory_duration(&tr) == 0.0, "single: n %d duration %g", tr.n,
          cspr_trajectory_duration(&tr));
    const double times[5] = {-1.0, 0.0, 0.5e-3, 7.0, INFINITY};
    for (int j = 0; j < 5; ++j) {
        cspr_trajectory_eval(&tr, times[j], x, xd, xdd);
        CHECK(equal6(x, w[0]) && all_zero(xd) && all_zero(xdd), "single: eval at %g", times[j]);
        CHECK(cspr_trajectory_segment(&tr, times[j]) == 0, "single: segment at %g", times[j]);
    }
}

static void test_duplicates(void)
{
    const double p0[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0}, p1[6] = {1.0, 2.0, 1.5, 0.2, 0.0, -0.3};
    const double p2[6] = {-1.0, 0.5, 0.5, 0.0, 0.4, 0.0};
    double w[7][6];
    const double *seq[7] = {p0, p0, p1, p1, p1, p2, p2};
    for (int k = 0; k < 7; ++k) memcpy(w[k], seq[k], sizeof w[k]);
    for (int with_dwell = 0; with_dwell < 2; ++with_dwell) {
        cspr_traj_limits lim = LIM_MIX;
        lim.dwell_s = with_dwell ? 0.4 : 0.0;
        const char *what = with_dwell ? "duplicates, dwell" : "duplicates";
        cspr_trajectory tr;
        plan_ok(&tr, w, 7, &lim, what);
        check_all(&tr, w, &lim, what);
        const double moving = expected_duration(p0, p1, &lim, NULL) + expected_duration(p1, p2, &lim, NULL);
        CHECK(fabs(tr.total - (moving + 5 * lim.dwell_s)) <= 1e-12 * tr.total, "%s: total %.17g", what, tr.total);
        int finite = 1;
        double x[6], xd[6], xdd[6];
        for (long j = 0; j <= (long)(tr.total / H_FD) + 1; ++j) {
            cspr_trajectory_eval(&tr, j * H_FD, x, xd, xdd);
            for (int i = 0; i < 6; ++i) finite &= isfinite(x[i]) && isfinite(xd[i]) && isfinite(xdd[i]);
        }
        CHECK(finite, "%s: non-finite output", what);
    }
    /* all the same pose: nothing moves, only the dwells take time */
    const double same[3][6] = {{1, 2, 3, 0.1, 0.2, 0.3}, {1, 2, 3, 0.1, 0.2, 0.3}, {1, 2, 3, 0.1, 0.2, 0.3}};
    cspr_trajectory tr;
    double x[6], xd[6], xdd[6];
    plan_ok(&tr, same, 3, &LIM_MIX, "all same");
    CHECK(tr.total == LIM_MIX.dwell_s, "all same: total %g", tr.total);
    cspr_trajectory_eval(&tr, 0.1, x, xd, xdd);
    CHECK(equal6(x, same[0]) && all_zero(xd) && all_zero(xdd), "all same: eval");
    CHECK(cspr_trajectory_segment(&tr, 0.1) == 0, "all same: segment %d", cspr_trajectory_segment(&tr, 0.1));
    cspr_traj_limits lim = LIM_MIX;
    lim.dwell_s = 0.0;
    plan_ok(&tr, same, 3, &lim, "all same, no dwell");
    CHECK(tr.total == 0.0 && cspr_trajectory_segment(&tr, 0.0) == 2, "all same, no dwell: total %g", tr.total);
    cspr_trajectory_eval(&tr, 0.0, x, xd, xdd);
    CHECK(equal6(x, same[2]) && all_zero(xd) && all_zero(xdd), "all same, no dwell: eval");
}

static void test_clamp(void)
{
    cspr_trajectory tr;
    double x0[6], xd0[6], xdd0[6], x[6], xd[6], xdd[6];
    plan_ok(&tr, W_MIX, 8, &LIM_MIX, "clamp");
    cspr_trajectory_eval(&tr, 0.0, x0, xd0, xdd0);
    const double before[3] = {-1e-9, -5.0, -INFINITY};
    for (int j = 0; j < 3; ++j) {
        cspr_trajectory_eval(&tr, before[j], x, xd, xdd);
        CHECK(equal6(x, x0) && equal6(xd, xd0) && equal6(xdd, xdd0), "clamp before 0: t = %g", before[j]);
        CHECK(cspr_trajectory_segment(&tr, before[j]) == 0, "segment before 0: t = %g", before[j]);
    }
    cspr_trajectory_eval(&tr, NAN, x, xd, xdd);
    CHECK(equal6(x, W_MIX[0]) && all_zero(xd) && all_zero(xdd), "NaN time gives the start");
    const double after[3] = {tr.total, tr.total + 1e-9, INFINITY};
    for (int j = 0; j < 3; ++j) {
        cspr_trajectory_eval(&tr, after[j], x, xd, xdd);
        CHECK(equal6(x, W_MIX[7]) && all_zero(xd) && all_zero(xdd), "clamp after the end: t = %g", after[j]);
        CHECK(cspr_trajectory_segment(&tr, after[j]) == 7, "segment after the end: t = %g", after[j]);
    }
    /* NULL outputs are allowed */
    cspr_trajectory_eval(&tr, 1.0, x, NULL, NULL);
    cspr_trajectory_eval(&tr, 1.0, NULL, xd, NULL);
    cspr_trajectory_eval(&tr, 1.0, NULL, NULL, xdd);
    cspr_trajectory_eval(&tr, 1.0, x0, xd0, xdd0);
    CHECK(equal6(x, x0) && equal6(xd, xd0) && equal6(xdd, xdd0), "NULL outputs");
}

static void test_max_waypoints(void)
{
    static double w[CSPR_MAX_WAYPOINTS][6];
    for (int k = 0; k < CSPR_MAX_WAYPOINTS; ++k) {
        w[k][0] = 0.1 * k;
        w[k][1] = (k % 2) ? 0.5 : -0.5; /* zigzag */
        w[k][2] = 1.0 + 0.01 * k;
        w[k][3] = 0.02 * (k % 5);
        w[k][4] = 0.0;
        w[k][5] = -0.01 * k;
    }
    cspr_trajectory tr;
    plan_ok(&tr, w, CSPR_MAX_WAYPOINTS, &LIM_MIX, "CSPR_MAX_WAYPOINTS waypoints");
    check_all(&tr, w, &LIM_MIX, "CSPR_MAX_WAYPOINTS waypoints");

    /* re-plan from the trajectory's own storage, with other limits: same as from a copy */
    cspr_traj_limits lim = LIM_MIX;
    lim.v_max_lin = 0.3;
    cspr_trajectory ref;
    plan_ok(&ref, w, CSPR_MAX_WAYPOINTS, &lim, "CSPR_MAX_WAYPOINTS waypoints, slower");
    plan_ok(&tr, (const double(*)[6])tr.waypoints, tr.n, &lim, "re-plan in place");
    int same = tr.n == ref.n && tr.total == ref.total;
    for (int k = 0; k < CSPR_MAX_WAYPOINTS; ++k) same &= equal6(tr.waypoints[k], ref.waypoints[k]);
    for (int k = 0; k + 1 < CSPR_MAX_WAYPOINTS; ++k)
        same &= tr.seg_start[k] == ref.seg_start[k] && tr.seg_duration[k] == ref.seg_duration[k];
    CHECK(same, "re-plan in place differs from planning a copy");
}

/* Plan a valid trajectory into tr first, so that the reset to empty is visible. */
static void expect_invalid(const double (*w)[6], int n, const cspr_traj_limits *lim, const char *what)
{
    cspr_trajectory tr;
    double x[6], xd[6], xdd[6];
    plan_ok(&tr, W_MIX, 8, &LIM_MIX, "valid before bad input");
    const cspr_status st = cspr_trajectory_plan(&tr, w, n, lim);
    CHECK(st == CSPR_INVALID_INPUT, "%s: status %s", what, cspr_status_name(st));
    CHECK(tr.n == 0 && cspr_trajectory_duration(&tr) == 0.0 && cspr_trajectory_segment(&tr, 1.0) == -1,
          "%s: trajectory not emptied (n %d)", what, tr.n);
    for (int i = 0; i < 6; ++i) x[i] = xd[i] = xdd[i] = 1.0;
    cspr_trajectory_eval(&tr, 1.0, x, xd, xdd);
    CHECK(all_zero(x) && all_zero(xd) && all_zero(xdd), "%s: eval of the empty trajectory", what);
}

static void test_bad_input(void)
{
    static double big[CSPR_MAX_WAYPOINTS + 1][6];
    char what[96];
    expect_invalid(W_MIX, 0, &LIM_MIX, "n = 0");
    expect_invalid(W_MIX, -1, &LIM_MIX, "n = -1");
    expect_invalid(big, CSPR_MAX_WAYPOINTS + 1, &LIM_MIX, "n = CSPR_MAX_WAYPOINTS + 1");
    expect_invalid(NULL, 3, &LIM_MIX, "NULL waypoints");
    expect_invalid(W_MIX, 3, NULL, "NULL limits");
    CHECK(cspr_trajectory_plan(NULL, W_MIX, 3, &LIM_MIX) == CSPR_INVALID_INPUT, "NULL trajectory");

    double w[8][6];
    const double bad_values[3] = {NAN, INFINITY, -INFINITY};
    for (int v = 0; v < 3; ++v)
        for (int i = 0; i < 6; ++i) {
            memcpy(w, W_MIX, sizeof w);
            w[i % 2 ? 7 : 3][i] = bad_values[v];
            snprintf(what, sizeof what, "waypoint coordinate %d = %g", i, bad_values[v]);
            expect_invalid(w, 8, &LIM_MIX, what);
        }

    const double bad_limits[5] = {0.0, -1.0, NAN, INFINITY, -INFINITY};
    for (int f = 0; f < 4; ++f)
        for (int v = 0; v < 5; ++v) {
            cspr_traj_limits lim = LIM_MIX;
            double *field[4] = {&lim.v_max_lin, &lim.a_max_lin, &lim.v_max_ang, &lim.a_max_ang};
            *field[f] = bad_limits[v];
            snprintf(what, sizeof what, "limit %d = %g", f, bad_limits[v]);
            expect_invalid(W_MIX, 8, &lim, what);
        }
    const double bad_dwell[4] = {-1e-12, -1.0, NAN, INFINITY};
    for (int v = 0; v < 4; ++v) {
        cspr_traj_limits lim = LIM_MIX;
        lim.dwell_s = bad_dwell[v];
        snprintf(what, sizeof what, "dwell = %g", bad_dwell[v]);
        expect_invalid(W_MIX, 8, &lim, what);
    }

    /* finite input whose plan overflows: the difference of two waypoints, the duration, the total */
    const double far[2][6] = {{-1e308, 0, 0, 0, 0, 0}, {1e308, 0, 0, 0, 0, 0}};
    expect_invalid(far, 2, &LIM_MIX, "waypoint difference overflows");
    cspr_traj_limits lim = LIM_MIX;
    lim.v_max_lin = 1e-320;
    expect_invalid(W_MIX, 8, &lim, "duration overflows");
    lim = LIM_MIX;
    lim.dwell_s = 1e308;
    expect_invalid(W_MIX, 8, &lim, "total overflows");

    /* the read functions accept NULL and an empty trajectory */
    double x[6] = {1, 1, 1, 1, 1, 1};
    cspr_trajectory_eval(NULL, 0.0, x, NULL, NULL);
    CHECK(all_zero(x), "eval(NULL)");
    CHECK(cspr_trajectory_duration(NULL) == 0.0 && cspr_trajectory_segment(NULL, 0.0) == -1, "NULL trajectory reads");
    cspr_trajectory empty;
    memset(&empty, 0, sizeof empty);
    CHECK(cspr_trajectory_duration(&empty) == 0.0 && cspr_trajectory_segment(&empty, 0.0) == -1, "empty reads");
}

int main(void)
{
    test_mixed();
    test_table1();
    test_single_waypoint();
    test_duplicates();
    test_clamp();
    test_max_waypoints();
    test_bad_input();
    return test_summary();
}
