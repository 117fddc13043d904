/* Trajectory generator: a smooth, time-scaled, rest-to-rest motion through waypoints, for the 2 kHz control loop.
 *
 * Method: segment k goes along the straight line in pose space from waypoint k to waypoint k + 1,
 *   x(t) = w_k + (w_{k+1} - w_k) s(tau),  tau = (t - t_k) / T_k in [0, 1],
 * with the quintic time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5. s has zero first and second derivatives at
 * tau = 0 and 1, so the platform stops at every waypoint (pick-and-place) and the reference is C^2 in time: the
 * acceleration, hence the feed-forward wrench and the cable tensions, never jumps. All 6 axes share the same s, so
 * the path between two waypoints is the straight line whatever the limits.
 *
 * Segment duration T_k: the smallest T that respects, with the quintic's peaks max s' = 1.875 (tau = 1/2) and
 * max |s''| = 10/sqrt(3) = 5.7735 (tau = (3 -+ sqrt(3))/6):
 *   |dp| 1.875 / T <= v_max_lin,  |dp| 5.7735 / T^2 <= a_max_lin        (dp: change of [x y z], Euclidean norm [m])
 *   |da| 1.875 / T <= v_max_ang,  |da| 5.7735 / T^2 <= a_max_ang        (da: change of each Euler angle [rad])
 * i.e. T = max(|d| 1.875 / v_max, sqrt(|d| 5.7735 / a_max)) over the four constraints; the binding one is met
 * with equality. A zero-length segment (duplicate waypoint) takes T = 0 and is skipped.
 *
 * Timeline: t_0 = 0; after segment k the pose is held at waypoint k + 1 for dwell_s (zero velocity and
 * acceleration) if that waypoint is intermediate, also when segment k had zero length; there is no dwell at the
 * first or the last waypoint. total = end of the last segment.
 *
 * Conventions: pose = [x, y, z, phi, theta, psi] in [m] and [rad] (XYZ Euler angles as in cspr/kinematics.h); xd and
 * xdd are [m/s], [m/s^2] and Euler-angle rates [rad/s], [rad/s^2] (not the body angular velocity). The angles are
 * interpolated as given, without wrapping: 3.1 -> -3.1 rad turns 6.2 rad the long way, unwrap the waypoints first.
 * The angular limits bound each Euler angle separately; the linear limits bound the reference point p.
 *
 * Planning is O(n), evaluation O(log n); neither allocates nor does I/O. Evaluation only reads the trajectory, so
 * several threads may evaluate one trajectory concurrently (planning into it must not run at the same time).
 */
#ifndef CSPR_TRAJECTORY_H
#define CSPR_TRAJECTORY_H

#include "cspr/status.h"

/* 64 waypoints of a job plus the pose the robot holds when the motion is loaded */
#define CSPR_MAX_WAYPOINTS 65

typedef struct {
    double v_max_lin; /* max linear speed of the platform reference point [m/s] (> 0) */
    double a_max_lin; /* max linear acceleration [m/s^2] (> 0) */
    double v_max_ang; /* max rate of each Euler angle [rad/s] (> 0) */
    double a_max_ang; /* max angular acceleration of each Euler angle [rad/s^2] (> 0) */
    double dwell_s;   /* pause at every intermediate waypoint [s] (>= 0) */
} cspr_traj_limits;

/* Filled by cspr_trajectory_plan (read-only for the caller). Unused entries are zero. */
typedef struct {
    int n;                                            /* number of waypoints, 0 (empty) or [1, CSPR_MAX_WAYPOINTS] */
    double waypoints[CSPR_MAX_WAYPOINTS][6];          /* poses [m, rad] */
    double seg_start[CSPR_MAX_WAYPOINTS - 1];         /* t_k: start of segment k (waypoint k -> k + 1) [s] */
    double seg_duration[CSPR_MAX_WAYPOINTS - 1];      /* T_k [s]; 0 for a zero-length segment */
    double total;                                     /* end of the last segment [s]; 0 for n <= 1 */
} cspr_trajectory;

/* Plan a rest-to-rest motion through n waypoints (poses [x y z phi theta psi], m and rad), n in [1, CSPR_MAX_WAYPOINTS].
 * CSPR_INVALID_INPUT for a NULL pointer, n out of range, non-finite values, limits <= 0 or non-finite, negative or
 * non-finite dwell, or a duration that overflows; on error *tr (if not NULL) is left as an empty (n = 0) trajectory.
 * waypoints may point into tr->waypoints (re-planning a stored path with other limits). */
cspr_status cspr_trajectory_plan(cspr_trajectory *tr, const double waypoints[][6], int n, const cspr_traj_limits *lim);

/* Desired pose x [m, rad], velocity xd [m/s, rad/s] and acceleration xdd [m/s^2, rad/s^2] at time t [s].
 * t is clamped to [0, total] (a NaN t is taken as 0). Any of x, xd, xdd may be NULL. An empty trajectory (or NULL tr)
 * gives zeros. Real-time safe: no allocation, no I/O, bounded loops. */
void cspr_trajectory_eval(const cspr_trajectory *tr, double t, double x[6], double xd[6], double xdd[6]);

/* Total duration [s]; 0 for an empty trajectory, a single waypoint or NULL. */
double cspr_trajectory_duration(const cspr_trajectory *tr);

/* Index of the segment (0-based) active at time t [s], or n - 1 when finished (t >= total): for job progress.
 * Segment k is active from its start until segment k + 1 starts, i.e. it includes the dwell at waypoint k + 1;
 * zero-length segments without dwell are never reported. t is clamped like in eval; -1 for an empty trajectory. */
int cspr_trajectory_segment(const cspr_trajectory *tr, double t);

#endif
