/* The safety supervisor of one robot: the one place that decides that a motion must stop, and why.
 *
 * Checks, every control tick (cspr_sim_step calls them in this order):
 *   1. drives   (before the controller): the drive I/O read failed or reports fault bits (stale samples, a drive
 *               fault, lost communication) -> CSPR_STOP_DRIVE_FAULT; the step then engages the brakes (no
 *               measurement to close the loop on, so no controlled stop along the path is possible);
 *   2. controller (after it): the tension distribution found no admissible tensions (CSPR_CTRL_FAULT_TD_FAILED)
 *               -> CSPR_STOP_TD_FAILURE, a controlled stop along the path;
 *   3. motion   (after the command was written, on the state it produced): |p_d - p| above
 *               max_position_error_m -> CSPR_STOP_TRACKING_ERROR, a controlled stop along the path. Needs a pose
 *               measurement (the simulation's truth, or an external sensor); skipped without one.
 * Stop reasons are latched until cspr_supervisor_clear (a reset); the fault ones (CSPR_STOP_FAULTS) also forbid a
 * resume. The robot service turns them into its modes (stopping -> faulted, event "fault" with the bits).
 * Real-time safe: no allocation, no I/O. */
#ifndef CSPR_SUPERVISOR_H
#define CSPR_SUPERVISOR_H

#include <stdint.h>

#include "cspr/drive_io.h"

/* Why the supervisor stopped the motion (bits; 0: it did not). Names: cspr_stop_reason_name(bit index). */
#define CSPR_STOP_TD_FAILURE 1
#define CSPR_STOP_TRACKING_ERROR 2
#define CSPR_STOP_REQUESTED 4
#define CSPR_STOP_DRIVE_FAULT 8
#define CSPR_STOP_COUNT 4
/* The stop reasons that are faults: a reset is needed before the robot moves again. */
#define CSPR_STOP_FAULTS (CSPR_STOP_TD_FAILURE | CSPR_STOP_TRACKING_ERROR | CSPR_STOP_DRIVE_FAULT)

/* "td_failure", "tracking_error", "requested", "drive_fault" for bit index k; "unknown" past the end. */
const char *cspr_stop_reason_name(int k);

typedef struct {
    double max_position_error_m;  /* tracking error that triggers a controlled stop [m] (> 0) */
} cspr_supervisor_config;

typedef struct {
    cspr_supervisor_config cfg;
    int stop_reasons;             /* CSPR_STOP_* bits, latched */
    int drive_faults;             /* CSPR_DRIVE_FAULT_* bits of the last read (not latched) */
    int64_t td_failures;          /* ticks whose first TD call failed */
    int64_t torque_limit_ticks;   /* ticks with a clamped motor torque */
    int64_t drive_fault_ticks;    /* ticks with a failed read or drive fault bits */
    double last_err_pos;          /* position tracking error after the last tick [m] (0 without a pose) */
} cspr_supervisor;

/* CSPR_INVALID_INPUT unless max_position_error_m > 0. */
cspr_status cspr_supervisor_init(cspr_supervisor *sv, const cspr_supervisor_config *cfg);

/* Each returns the stop reasons it newly raised (0: none), for the caller to start the stop. */
int cspr_supervisor_check_drives(cspr_supervisor *sv, cspr_status read_status, const cspr_drive_measurement *m);
int cspr_supervisor_check_controller(cspr_supervisor *sv, int ctrl_faults);
/* x_d: the desired pose of this tick [m, rad]; m: the measurement after the command was written. */
int cspr_supervisor_check_motion(cspr_supervisor *sv, const double x_d[6], const cspr_drive_measurement *m);

/* An operator's or a caller's stop (not a fault: resume is allowed): CSPR_STOP_REQUESTED if new. */
int cspr_supervisor_request_stop(cspr_supervisor *sv);

/* The latched fault bits (CSPR_STOP_FAULTS part of stop_reasons). */
int cspr_supervisor_faults(const cspr_supervisor *sv);

/* Forget the latched stop reasons (after a reset). Counters are kept. */
void cspr_supervisor_clear(cspr_supervisor *sv);

/* Rotation angle between two XYZ Euler orientations [rad] (the orientation tracking error). */
double cspr_orientation_error(const double a[3], const double b[3]);

/* Its cosine, clamped to [-1, 1]: cspr_orientation_error(a, b) == acos(cspr_orientation_cos(a, b)) exactly. */
double cspr_orientation_cos(const double a[3], const double b[3]);

/* The same cosine from the two rotation matrices (row-major): (trace(Ra^T Rb) - 1) / 2, clamped to [-1, 1]. */
double cspr_rotation_cos(const double Ra[9], const double Rb[9]);

#endif
