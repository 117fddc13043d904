/* Rest-to-rest trajectory through waypoints: straight segments in pose space, quintic time scaling.
 * See cspr/trajectory.h for the method, the timeline and the conventions. No allocation, no I/O. */
#include "cspr/trajectory.h"

#include <math.h>
#include <string.h>

/* Peaks of the quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1]:
 *   s'(tau)  = 30 tau^2 (1 - tau)^2,           max 15/8 = 1.875 at tau = 1/2;
 *   s''(tau) = 60 tau (1 - tau) (1 - 2 tau),   max |.| = 10/sqrt(3) at tau = (3 -+ sqrt(3))/6.
 * The full-precision 10/sqrt(3) is used, not 5.7735: with the rounded value the planned peak acceleration would be
 * 5e-7 (relative) above the limit instead of equal to it up to rounding. */
#define QUINTIC_PEAK_VEL 1.875
#define QUINTIC_PEAK_ACC 5.77350269189625764509 /* 10 / sqrt(3) */

#define N_SEG_MAX (CSPR_MAX_WAYPOINTS - 1)

static int finite_positive(double v) { return isfinite(v) && v > 0.0; }

/* Smallest T [s] with dist 1.875 / T <= v_max and dist 5.7735 / T^2 <= a_max, dist >= 0 in [m] or [rad];
 * 0 for dist = 0 (no division by zero later: eval never divides by a zero T). inf if the ratio overflows. */
static double min_duration(double dist, double v_max, double a_max)
{
    if (dist == 0.0) return 0.0;
    const double t_vel = dist * QUINTIC_PEAK_VEL / v_max;
    const double t_acc = sqrt(dist * QUINTIC_PEAK_ACC / a_max);
    return fmax(t_vel, t_acc);
}

/* Validate and plan into tr. tr is written only once everything is known to be valid, so waypoints may alias
 * tr->waypoints; the caller empties tr on error. */
static cspr_status plan_checked(cspr_trajectory *tr, const double waypoints[][6], int n, const cspr_traj_limits *lim)
{
    if (waypoints == NULL || lim == NULL || n < 1 || n > CSPR_MAX_WAYPOINTS) return CSPR_INVALID_INPUT;
    if (!finite_positive(lim->v_max_lin) || !finite_positive(lim->a_max_lin) || !finite_positive(lim->v_max_ang) ||
        !finite_positive(lim->a_max_ang) || !(isfinite(lim->dwell_s) && lim->dwell_s >= 0.0))
        return CSPR_INVALID_INPUT;
    for (int k = 0; k < n; ++k)
        for (int i = 0; i < 6; ++i)
            if (!isfinite(waypoints[k][i])) return CSPR_INVALID_INPUT;

    double start[N_SEG_MAX], dur[N_SEG_MAX];
    double t = 0.0, total = 0.0; /* [s] */
    for (int k = 0; k + 1 < n; ++k) {
        const double *a = waypoints[k], *b = waypoints[k + 1];
        /* One straight line, one s for all axes: the reference point moves |dp| along a line, so its speed is
         * |dp| s' / T and its acceleration |dp| |s''| / T^2. hypot: no overflow of the squares. */
        const double dp = hypot(hypot(b[0] - a[0], b[1] - a[1]), b[2] - a[2]);
        double T = min_duration(dp, lim->v_max_lin, lim->a_max_lin);
        for (int i = 3; i < 6; ++i) T = fmax(T, min_duration(fabs(b[i] - a[i]), lim->v_max_ang, lim->a_max_ang));
        if (!isfinite(T)) return CSPR_INVALID_INPUT; /* a difference or a ratio overflowed */
        start[k] = t;
        dur[k] = T;
        /* Same expression as in eval (seg_start + seg_duration), so eval at the stored end time holds the waypoint
         * exactly. The dwell follows every intermediate waypoint, also after a zero-length segment. */
        total = start[k] + dur[k];
        t = (k + 2 < n) ? total + lim->dwell_s : total;
        if (!isfinite(t)) return CSPR_INVALID_INPUT;
    }

    memmove(tr->waypoints, waypoints, (size_t)n * sizeof tr->waypoints[0]);
    if (n < CSPR_MAX_WAYPOINTS)
        memset(tr->waypoints[n], 0, (size_t)(CSPR_MAX_WAYPOINTS - n) * sizeof tr->waypoints[0]);
    memset(tr->seg_start, 0, sizeof tr->seg_start);
    memset(tr->seg_duration, 0, sizeof tr->seg_duration);
    for (int k = 0; k + 1 < n; ++k) {
        tr->seg_start[k] = start[k];
        tr->seg_duration[k] = dur[k];
    }
    tr->total = total;
    tr->n = n;
    return CSPR_OK;
}

cspr_status cspr_trajectory_plan(cspr_trajectory *tr, const double waypoints[][6], int n, const cspr_traj_limits *lim)
{
    if (tr == NULL) return CSPR_INVALID_INPUT;
    const cspr_status st = plan_checked(tr, waypoints, n, lim);
    if (st != CSPR_OK) memset(tr, 0, sizeof *tr);
    return st;
}

/* A trajectory eval may read: guards against an uninitialised or corrupted struct indexing out of bounds. */
static int usable(const cspr_trajectory *tr) { return tr != NULL && tr->n >= 1 && tr->n <= CSPR_MAX_WAYPOINTS; }

/* t clamped to [0, total] [s]; fmax(NaN, 0) = 0, so a NaN time gives the start. */
static double clamp_time(const cspr_trajectory *tr, double t) { return fmin(fmax(t, 0.0), tr->total); }

/* Largest k in [0, n - 2] with seg_start[k] <= t (n >= 2, t >= 0 = seg_start[0]). Binary search: at most 6 steps.
 * Of several segments starting at the same time (zero length, no dwell) the last is taken: the others are empty. */
static int find_segment(const cspr_trajectory *tr, double t)
{
    int lo = 0, hi = tr->n - 2;
    while (lo < hi) {
        const int mid = (lo + hi + 1) / 2;
        if (tr->seg_start[mid] <= t)
            lo = mid;
        else
            hi = mid - 1;
    }
    return lo;
}

static void put(double *v, int i, double value)
{
    if (v != NULL) v[i] = value;
}

/* Rest at a pose: x = w, zero velocity and acceleration. w == NULL: zeros everywhere. */
static void hold(const double *w, double x[6], double xd[6], double xdd[6])
{
    for (int i = 0; i < 6; ++i) {
        put(x, i, w != NULL ? w[i] : 0.0);
        put(xd, i, 0.0);
        put(xdd, i, 0.0);
    }
}

void cspr_trajectory_eval(const cspr_trajectory *tr, double t, double x[6], double xd[6], double xdd[6])
{
    if (!usable(tr)) {
        hold(NULL, x, xd, xdd);
        return;
    }
    if (tr->n == 1) {
        hold(tr->waypoints[0], x, xd, xdd);
        return;
    }
    t = clamp_time(tr, t);
    const int k = find_segment(tr, t);
    const double *a = tr->waypoints[k], *b = tr->waypoints[k + 1];
    const double t0 = tr->seg_start[k], T = tr->seg_duration[k]; /* [s] */
    /* Past the end of the motion: dwell at waypoint k + 1 or the end of the trajectory. A zero-length segment
     * (T = 0) always lands here, so the division below only sees T > 0. */
    if (!(t < t0 + T)) {
        hold(b, x, xd, xdd);
        return;
    }
    const double tau = fmin((t - t0) / T, 1.0); /* [-]; the fmin only guards a last-bit rounding */
    const double s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
    const double u = tau * (1.0 - tau);
    const double s1 = 30.0 * u * u;                    /* ds/dtau */
    const double s2 = 60.0 * u * (1.0 - 2.0 * tau);    /* d2s/dtau2 */
    for (int i = 0; i < 6; ++i) {
        const double d = b[i] - a[i]; /* [m] or [rad] */
        const double rate = d / T;    /* [m/s] or [rad/s]: d / T, not d * (1 / T), stays finite for tiny T */
        put(x, i, a[i] + d * s);
        put(xd, i, rate * s1);
        put(xdd, i, (rate / T) * s2);
    }
}

double cspr_trajectory_duration(const cspr_trajectory *tr) { return usable(tr) ? tr->total : 0.0; }

int cspr_trajectory_segment(const cspr_trajectory *tr, double t)
{
    if (!usable(tr)) return -1;
    t = clamp_time(tr, t);
    if (t >= tr->total) return tr->n - 1; /* finished; always the case for a single waypoint */
    return find_segment(tr, t);
}
