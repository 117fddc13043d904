/* Job path check with dynamics: every segment of a path is time-parametrised by the trajectory generator the robot
 * runs (cspr/trajectory.h, the same limits), sampled in time, and at every sample the pose, the cable lengths, the
 * static wrench and the wrench of the planned motion (inverse dynamics, eqs. (18)-(20), cspr/dynamics.h) are checked,
 * the tension distributions solved one after the other in this one call (warm-started along each segment).
 *
 * Segments are rest-to-rest (the quintic time scaling stops at every waypoint), so the time law of a segment depends
 * only on its two ends and the limits: planning each segment alone with cspr_trajectory_plan gives the durations of
 * the leg the control service plans through the same waypoints (dwells are at rest and add nothing to check).
 *
 * Sampling of a segment a -> b of duration T (n samples):
 *   spans = max(|dp| / step_m, max_k |da_k| / step_rad) (dp: change of x y z [m], da: of each Euler angle [rad]);
 *   N = max(ceil(1.875 spans) + 1, min_samples) instants tau_i = i / (N - 1) evenly in time, plus the two instants of
 *   peak acceleration tau = (3 -+ sqrt(3)) / 6, in time order: n = N + 2 samples at t = tau T. The quintic's peak
 *   ds/dtau = 1.875 keeps consecutive samples at most step_m and step_rad apart in pose. A zero-length segment is one
 *   sample (tau = 0) at rest.
 *
 * Verdict of a sample, the first failing test (cspr_path_kind): the pose within [pose_min, pose_max] (index = the
 * axis, value = the coordinate); the wrench matrix (kinematics: value = the core status); every cable length within
 * [length_min, length_max] (index = the cable, value = the length [m]); admissible tensions within the model's
 * [t_min, t_max] for the static wrench of the platform plus the segment's payload (at the platform's centre of mass);
 * admissible tensions for the inverse-dynamics wrench at the planned velocity and acceleration. The tension
 * distribution is the centroid method (m = 8) as in the pre-motion check.
 *
 * Real-time properties: no allocation (the caller owns every output), no I/O, no locks, bounded loops.
 */
#ifndef CSPR_PATH_CHECK_H
#define CSPR_PATH_CHECK_H

#include <stdint.h>

#include "cspr/robot_model.h"
#include "cspr/status.h"
#include "cspr/trajectory.h"

#define CSPR_PATH_MAX_SEGMENTS 64
/* Bounds on the samples (a 17 m diagonal at the smallest step the job service allows, 1 mm, is 32 000 samples) */
#define CSPR_PATH_MAX_SAMPLES (1 << 21)         /* per call */
#define CSPR_PATH_MAX_SEGMENT_SAMPLES (1 << 20) /* per segment */

typedef enum {
    CSPR_PATH_OK = 0,
    CSPR_PATH_POSE_LIMIT = 1,
    CSPR_PATH_KINEMATICS = 2,
    CSPR_PATH_CABLE_LENGTH = 3,
    CSPR_PATH_STATIC_TENSIONS = 4,  /* no admissible tensions at rest with the payload */
    CSPR_PATH_DYNAMIC_TENSIONS = 5  /* feasible at rest, not at the planned velocity and acceleration */
} cspr_path_kind;

typedef struct {
    double pose_min[6], pose_max[6]; /* pose limits [m, rad] */
    double length_min, length_max;   /* winch limits on every cable length [m] */
    double step_m, step_rad;         /* largest pose change between samples [m], [rad] (> 0) */
    int min_samples;                 /* evenly spaced instants per segment, >= 2 (more for short, fast segments) */
} cspr_path_check_config;

/* Per-sample outputs, caller-owned arrays of cap entries (row-major cap x 6 for the poses and wrenches, cap x m for
 * the tensions). Fields are written for every sample; statuses are -1 and margins/tensions 0 where the tension
 * distribution did not run. */
typedef struct {
    int *segment;        /* index of the segment */
    int *kind;           /* cspr_path_kind */
    int *index;          /* axis (pose limit) or cable (length) of the failure, else -1 */
    int *static_status;  /* cspr_status of the static tension distribution */
    int *static_weakest; /* cable with the smallest static margin (-1 if none) */
    int *dyn_status;     /* cspr_status of the dynamic tension distribution */
    int *dyn_weakest;    /* cable with the smallest dynamic margin (-1 if none) */
    double *t;           /* time since the segment's start [s] */
    double *s;           /* position along the segment, s(tau) in [0, 1] */
    double *value;       /* the offending coordinate [m or rad], length [m] or core status; 0 when ok */
    double *static_margin; /* min_k min(t_k - t_min_k, t_max_k - t_k) of the static tensions [N] */
    double *dyn_margin;  /* the same for the dynamic tensions [N] */
    double *x, *xd, *xdd; /* planned pose [m, rad], velocity [m/s, rad/s], acceleration [m/s^2, rad/s^2] (Euler rates) */
    double *wrench;      /* inverse-dynamics wrench the cables must apply [N, N m] (moments about P, base frame) */
    double *t_static;    /* static tensions [N] (cap x m) */
    double *t_dyn;       /* dynamic tensions [N] (cap x m) */
} cspr_path_samples;

/* Number of samples of one segment start -> end (6 each) under cfg (the rule above); 0 for invalid input. */
int cspr_path_segment_samples(const double start[6], const double end[6], const cspr_path_check_config *cfg);

/* Check n_seg segments starts[k] -> ends[k] carrying payload_kg[k] (added to model->mass at its COM), every one timed
 * with lim. out == NULL only counts: *n_samples = the number of samples the call writes. Otherwise at most cap
 * samples are written, in segment then time order.
 * Returns CSPR_OK when every sample got a verdict (whatever it is); CSPR_INVALID_INPUT for a NULL pointer (other than
 * out), n_seg outside [1, CSPR_PATH_MAX_SEGMENTS], a non-finite pose or payload < 0, a model the core refuses,
 * limits trajectory planning refuses, a bad cfg, more samples than cap or CSPR_PATH_MAX_SAMPLES;
 * CSPR_UNSUPPORTED when m != 8. compute_ns (may be NULL): wall time of the call [ns]. */
cspr_status cspr_path_check(const cspr_robot_model *model, const cspr_path_check_config *cfg, const double starts[][6],
                            const double ends[][6], const double *payload_kg, int n_seg, const cspr_traj_limits *lim,
                            int cap, cspr_path_samples *out, int *n_samples, int64_t *compute_ns);

#endif
