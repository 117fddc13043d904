/* Drive I/O to external drives through lock-free single-producer single-consumer rings (cspr/spsc_ring.h), for a
 * bridge thread (CAN, EtherCAT) that talks to the real drives outside the real-time loop:
 *
 *   bridge  --cspr_drive_ring_push_measurement-->  [measurement ring]  --read-->   control step
 *   bridge  <--cspr_drive_ring_pop_command-------  [command ring]      <--write--  control step
 *
 * Latest-sample semantics both ways: read drains the measurement ring and keeps the newest sample (an older one
 * is worthless to a controller); pop_command drains the command ring and returns the newest command. A tick whose
 * command is written without a fresh sample since the previous write is stale: counted, and after more than
 * max_stale_ticks stale ticks in a row the measurement carries CSPR_DRIVE_FAULT_STALE (the supervisor stops).
 * One producer and one consumer per ring: the bridge thread on one side, the real-time loop on the other. */
#ifndef CSPR_DRIVE_IO_RING_H
#define CSPR_DRIVE_IO_RING_H

#include <stdatomic.h>

#include "cspr/drive_io.h"
#include "cspr/spsc_ring.h"

#define CSPR_DRIVE_RING_CAP 64 /* records per ring (power of two); 32 ms of samples at 2 kHz */

/* One measurement sample from the drives (the bridge fills it). */
typedef struct {
    int64_t seq;                        /* producer's sample number (> 0, increasing) */
    int64_t stamp_ns;                   /* when it was taken, CLOCK_MONOTONIC [ns] */
    double q[CSPR_MAX_CABLES];          /* motor angles [rad] */
    double qd[CSPR_MAX_CABLES];         /* motor speeds [rad/s] */
    double tension[CSPR_MAX_CABLES];    /* load-cell tensions [N] if tension_valid */
    int tension_valid;
    int faults;                         /* CSPR_DRIVE_FAULT_DRIVE / _COMM as the bridge sees them */
    /* a simulation's truth (or an external pose sensor) at the sample's instant: supervision and logs only */
    int pose_valid;
    double pose[6], pose_rate[6];       /* [m, rad], [m/s, rad/s] */
} cspr_drive_sample;

typedef struct {
    int m;
    int max_stale_ticks;                /* consecutive stale ticks tolerated before CSPR_DRIVE_FAULT_STALE */
    cspr_spsc_ring meas_ring, cmd_ring;
    cspr_drive_sample meas_slots[CSPR_DRIVE_RING_CAP];
    cspr_drive_command cmd_slots[CSPR_DRIVE_RING_CAP];
    /* consumer (real-time) side */
    cspr_drive_sample latest;
    int have_sample, fresh;             /* a sample ever; a new one since the last write */
    double extrapolate_dt;              /* > 0: read extrapolates q by qd x (ticks since the sample) x this [s] */
    int extrapolate_max_ticks;          /* ... over at most this many ticks */
    int64_t stale_run;
    cspr_drive_report rep;
    _Atomic int64_t stale_ticks_shared; /* mirror of rep.stale_ticks for the bridge / Python side */
    _Atomic int64_t writes_shared;      /* mirror of rep.writes: the control ticks run (the loop's clock) */
} cspr_drive_io_ring;

/* m drives (1..16); max_stale_ticks >= 0. */
cspr_status cspr_drive_io_ring_init(cspr_drive_io_ring *d, int m, int max_stale_ticks);
cspr_drive_io cspr_drive_io_ring_io(cspr_drive_io_ring *d);

/* Between samples (a bus slower than the control loop), read gives by default the newest sample as it is (zero-order
 * hold). With dt > 0 [s, the control period] it gives q + qd * k * dt instead, k the control ticks since the sample
 * arrived, at most max_ticks (a late sample is not extrapolated further: a loop catching up after a stall runs its
 * ticks closer than dt): the first-order hold that keeps the tracking of a 2 kHz loop on a 500 Hz bus
 * (docs/drives.md). A sample with a pose is extrapolated the same way by its pose rate. CSPR_INVALID_INPUT unless
 * dt >= 0 and finite and max_ticks >= 0. Before the loop runs. */
cspr_status cspr_drive_io_ring_set_extrapolation(cspr_drive_io_ring *d, double dt, int max_ticks);

/* Bridge side. push: 1 queued, 0 ring full (dropped, counted by the ring). pop: 1 and the newest command (older
 * ones skipped), 0 if none since the last pop. */
int cspr_drive_ring_push_measurement(cspr_drive_io_ring *d, const cspr_drive_sample *s);
int cspr_drive_ring_pop_command(cspr_drive_io_ring *d, cspr_drive_command *out);

/* Any thread: the commands the control loop has written so far, i.e. its control ticks. A simulated plant behind
 * the ring runs on this clock (ticks x control period), so that it pauses when the loop is held up, as the
 * in-C plant does (docs/drives.md). */
int64_t cspr_drive_ring_ticks(const cspr_drive_io_ring *d);

#endif
