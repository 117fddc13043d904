/* Drive I/O: the one interface through which a control step reaches the winch drives, simulated or real.
 *
 * A control step reads one measurement (motor angles [rad] and speeds [rad/s], measured tensions [N] when the
 * drives have load cells, drive fault bits), computes, and writes one command (motor torques [N m], brakes).
 * Two implementations:
 *   - the simulated plant (cspr/drive_io_sim.h): write advances the plant by one control period;
 *   - external drives through lock-free SPSC rings (cspr/drive_io_ring.h): a bridge thread (CAN) pushes
 *     measurements and pops commands, latest-sample semantics, with a staleness counter.
 * read and write are called from the real-time thread only: they must not allocate, lock, block or do I/O.
 * read is idempotent (latest sample); the step may call it again after write to see the state that command
 * produced (in simulation: the plant after the step). */
#ifndef CSPR_DRIVE_IO_H
#define CSPR_DRIVE_IO_H

#include <stdint.h>

#include "cspr/limits.h"
#include "cspr/status.h"

/* Drive fault bits (bit k: name cspr_drive_fault_name(k)). */
#define CSPR_DRIVE_FAULT_STALE 1     /* no fresh measurement for more than the allowed number of ticks */
#define CSPR_DRIVE_FAULT_DRIVE 2     /* a drive reports a fault (over-current, following error, ...) */
#define CSPR_DRIVE_FAULT_COMM 4      /* communication lost (bus off, missed heartbeats) */
#define CSPR_DRIVE_FAULT_COUNT 3
/* "stale", "drive", "comm" for bit index k (bit 1 << k); "unknown" past the end. */
const char *cspr_drive_fault_name(int k);

typedef struct {
    int m;                              /* cables / drives */
    double q[CSPR_MAX_CABLES];          /* motor angles [rad] (encoders) */
    double qd[CSPR_MAX_CABLES];         /* motor speeds [rad/s] */
    double tension[CSPR_MAX_CABLES];    /* measured cable tensions [N], if tension_valid */
    int tension_valid;                  /* 1: tension[] holds load-cell (or simulated) tensions */
    int faults;                         /* CSPR_DRIVE_FAULT_* bits */
    int stale;                          /* 1: no new sample since the previous command was written */
    int64_t seq;                        /* sample number from the producer (0: none yet) */
    /* what only a simulation (or an external pose sensor) knows; for supervision and logs, never for control */
    int pose_valid;                     /* 1: pose / pose_rate hold the platform's actual state */
    double pose[6], pose_rate[6];       /* [m, rad], [m/s, rad/s] (Euler rates) */
    int rotation_valid;                 /* 1: rotation holds the platform's rotation matrix (the pose's, unrounded) */
    double rotation[9];                 /* R, row-major, as the simulation integrates it (no Euler round trip) */
    int angles_deferred;                /* 1: pose[3..5] not filled yet; cspr_drive_measurement_angles derives them
                                         * from rotation (the simulation defers them: only the logged ticks read
                                         * them, and asin + two atan2 were ~2.5 % of a simulated tick) */
    int length_valid;                   /* 1: length[] holds the geometric cable lengths */
    double length[CSPR_MAX_CABLES];     /* [m] */
    int slack_mask;                     /* bit i: cable i slack (simulation) */
} cspr_drive_measurement;

/* Fill pose[3..5] (XYZ Euler angles [rad]) from rotation if they were deferred; nothing otherwise. */
void cspr_drive_measurement_angles(cspr_drive_measurement *m);

typedef struct {
    int m;
    double torque[CSPR_MAX_CABLES];     /* motor torques [N m] */
    int brake;                          /* 1: engage the winch brakes (e-stop); torques are then ignored */
    int64_t tick;                       /* control tick that computed it */
} cspr_drive_command;

typedef struct {
    int64_t reads, writes;              /* calls */
    int64_t samples;                    /* fresh samples received */
    int64_t stale_ticks;                /* commands written without a fresh sample since the previous one */
    int64_t max_stale_run;              /* longest run of consecutive stale ticks */
    int64_t commands_dropped;           /* commands the consumer had not taken (ring full) */
    int64_t slack_events;               /* simulation: integration substeps with a slack cable */
} cspr_drive_report;

typedef struct {
    void *ctx;
    /* latest measurement; CSPR_INVALID_INPUT if none has ever arrived */
    cspr_status (*read)(void *ctx, cspr_drive_measurement *out);
    /* apply a command (simulation: advance the plant by one period); CSPR_INVALID_INPUT on a non-finite torque */
    cspr_status (*write)(void *ctx, const cspr_drive_command *cmd);
    void (*report)(void *ctx, cspr_drive_report *out);
} cspr_drive_io;

#endif
