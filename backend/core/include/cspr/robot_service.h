/* One robot's control service loop: the real-time thread (cspr/rt_loop.h) that runs the control step (cspr/sim.h:
 * drives -> trajectory -> controller -> supervisor -> drives; the drives are the simulated plant unless external
 * ones are attached), runs the robot mode state machine, and talks to the non-real-time side only through lock-free
 * SPSC rings: commands in, replies, telemetry and events out. Nothing in the loop allocates, locks or does I/O.
 *
 * Modes and the commands valid in each (anything else is rejected with the current mode in the reason):
 *   idle      holding a pose, no motion loaded      load, home, estop
 *   ready     a motion loaded, holding its start    load, start, home, abort (unload), estop
 *   running   following the motion                  pause, abort, estop
 *   paused    stopped on the path (smooth)          resume, abort, estop
 *   stopping  slowing down to a stop on the path    estop
 *   faulted   stopped after a fault (TD, tracking)  reset, estop
 *   estopped  winch brakes on, controller off       reset
 * Automatic transitions: running -> idle when the motion completes (event "completed"); running/paused ->
 * stopping on abort, then idle (event "aborted"); running -> stopping on a supervisor fault, then faulted
 * (event "fault"); pause takes effect at once (the ramp-down runs in mode paused).
 */
#ifndef CSPR_ROBOT_SERVICE_H
#define CSPR_ROBOT_SERVICE_H

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

#include "cspr/rt_loop.h"
#include "cspr/sim.h"
#include "cspr/spsc_ring.h"

typedef enum {
    CSPR_MODE_IDLE = 0,
    CSPR_MODE_READY = 1,
    CSPR_MODE_RUNNING = 2,
    CSPR_MODE_PAUSED = 3,
    CSPR_MODE_STOPPING = 4,
    CSPR_MODE_FAULTED = 5,
    CSPR_MODE_ESTOPPED = 6
} cspr_mode;
#define CSPR_MODE_COUNT 7

typedef enum {
    CSPR_CMD_LOAD = 1,
    CSPR_CMD_START = 2,
    CSPR_CMD_PAUSE = 3,
    CSPR_CMD_RESUME = 4,
    CSPR_CMD_ABORT = 5,
    CSPR_CMD_ESTOP = 6,
    CSPR_CMD_RESET = 7,
    CSPR_CMD_HOME = 8 /* load + start of a motion to the home pose */
} cspr_command_verb;
#define CSPR_CMD_COUNT 9

typedef enum {
    CSPR_EVENT_MODE = 1,      /* mode changed */
    CSPR_EVENT_COMPLETED = 2, /* motion completed */
    CSPR_EVENT_ABORTED = 3,   /* motion aborted and stopped */
    CSPR_EVENT_FAULT = 4,     /* supervisor fault (detail: CSPR_STOP_* bits) */
    CSPR_EVENT_PROGRESS = 5   /* a waypoint reached (detail: segment index) */
} cspr_event_kind;
#define CSPR_EVENT_COUNT 6        /* kinds 1 .. 5 (0 unused) */

/* How the last motion ended (cspr_service_last_motion). */
typedef enum {
    CSPR_OUTCOME_NONE = 0,      /* no motion has finished yet */
    CSPR_OUTCOME_COMPLETED = 1, /* reached its last waypoint */
    CSPR_OUTCOME_ABORTED = 2,   /* aborted (stopped on the path, or unloaded before start) */
    CSPR_OUTCOME_FAULT = 3,     /* stopped by the supervisor */
    CSPR_OUTCOME_ESTOP = 4      /* emergency stop */
} cspr_motion_outcome;
#define CSPR_OUTCOME_COUNT 5

/* "mode", "completed", ... for kinds 1 .. CSPR_EVENT_COUNT - 1; "unknown" otherwise. */
const char *cspr_event_name(int kind);
/* "", "completed", "aborted", "fault", "estop"; "unknown" out of range. */
const char *cspr_outcome_name(int outcome);

const char *cspr_mode_name(int mode);
/* 1 if the command verb is valid in the mode (the table above), else 0. */
int cspr_service_command_valid(int mode, int verb);
const char *cspr_command_name(int verb);

typedef struct {
    int64_t id;                   /* caller's id, echoed in the reply */
    int verb;                     /* cspr_command_verb */
    double payload_kg;            /* load / home: payload carried during the motion [kg] */
    cspr_trajectory traj;         /* load / home: the planned motion (its first pose must be the held pose) */
} cspr_command;

typedef struct {
    int64_t id;
    int verb;
    int accepted;                 /* 1 accepted, 0 rejected */
    int mode_before, mode_after;
    double t;                     /* loop time of the decision [s] */
    char reason[120];
} cspr_reply;

typedef struct {
    double t;                     /* loop time [s] */
    int kind;                     /* cspr_event_kind */
    int mode;                     /* mode after the event */
    int detail;
    int64_t motion_id;            /* id of the load/home command that created the motion */
    double wall_time;             /* wall clock when the loop emitted it [s since the Unix epoch] */
} cspr_event;

typedef struct {
    double t;                     /* loop time [s] */
    int64_t tick;
    int mode;
    int64_t motion_id;            /* 0 if none */
    double progress;              /* path time / motion duration [0, 1] */
    int segment;                  /* active segment of the motion */
    double payload_kg;
    double x_d[6], xd_d[6], x[6], xd[6];  /* desired / actual pose [m, rad] and velocity [m/s, rad/s] */
    double lengths[CSPR_MAX_CABLES];      /* geometric cable lengths [m] */
    double t_cmd[CSPR_MAX_CABLES], t_sim[CSPR_MAX_CABLES]; /* commanded / simulated tensions [N] */
    double t_min[CSPR_MAX_CABLES], t_max[CSPR_MAX_CABLES];
    int td_status, faults, stop_reasons;
    int n_vertices;
    double vertices[CSPR_MAX_VERTICES * 2], centroid[2];
    double tp[CSPR_MAX_CABLES];           /* particular solution t_p of the same TD call [N] */
    double nullspace[CSPR_MAX_CABLES * 2];/* its nullspace basis N, m x 2 row-major (t = t_p + N lambda) */
    double margin_lambda, err_pos, err_ori;
    double tick_us_max;           /* largest tick compute time since the previous telemetry record [us] */
    double jitter_us_max;         /* largest |period - nominal| since the previous record [us] */
    int64_t overruns;             /* since start */
    double wall_time;             /* wall clock when the loop sampled it [s since the Unix epoch] */
} cspr_telemetry;

#define CSPR_SVC_CMD_CAP 16
#define CSPR_SVC_REPLY_CAP 16
#define CSPR_SVC_EVENT_CAP 64
#define CSPR_SVC_TELEMETRY_CAP 256

typedef struct {
    cspr_sim sim;
    cspr_rt_config rt;
    int telemetry_every;          /* ticks between telemetry records (10 at 2 kHz: 200 Hz) */
    double home[6];               /* home pose [m, rad] */
    /* state owned by the loop thread */
    int mode;
    int64_t motion_id;
    int stopping_to_fault;
    double payload_kg;
    double base_ctrl_mass, base_plant_mass;
    int last_segment;
    double tick_us_window, jitter_us_window; /* maxima since the last telemetry record [us] */
    /* rings (storage inline: no allocation) */
    cspr_spsc_ring cmd_ring, reply_ring, event_ring, tel_ring;
    cspr_command cmd_slots[CSPR_SVC_CMD_CAP];
    cspr_reply reply_slots[CSPR_SVC_REPLY_CAP];
    cspr_event event_slots[CSPR_SVC_EVENT_CAP];
    cspr_telemetry tel_slots[CSPR_SVC_TELEMETRY_CAP];
    /* the real-time loop thread (cspr/rt_loop.h) */
    cspr_rt_loop loop;
    _Atomic int64_t ticks;
    _Atomic int shared_mode;      /* mirror of mode for the non-RT side */
    _Atomic double held_pose[6];  /* the pose being held or followed, updated every tick, for the non-RT side */
    /* the last finished motion, for the non-RT side (seqlock: odd while the loop writes it) */
    _Atomic uint64_t last_seq;
    _Atomic int64_t last_motion_id;
    _Atomic int last_outcome;     /* cspr_motion_outcome */
    _Atomic double last_motion_t; /* loop time it ended [s] */
    /* wake-up of the non-RT side: the loop bumps wake_seq once at the end of a tick that pushed a reply, an event
     * or telemetry, and makes one FUTEX_WAKE only if a waiter sleeps (wake_waiters > 0); see cspr_service_wait */
    int wake_pending;             /* loop thread only: something was pushed during this tick */
    _Atomic uint32_t wake_seq;
    _Atomic uint32_t wake_waiters;
} cspr_robot_service;

/* Initialise (the caller owns the memory; large: allocate it once, e.g. with malloc, before real time). The plant
 * starts at rest at x0 in static equilibrium, mode idle holding x0. */
cspr_status cspr_service_init(cspr_robot_service *svc, const cspr_robot_model *ctrl_model,
                              const cspr_controller_config *ctrl_cfg, const cspr_robot_model *plant_model,
                              const cspr_sim_config *sim_cfg, const double x0[6], const double home[6],
                              const cspr_rt_config *rt, int telemetry_every);

/* Start / stop the loop thread: cspr_rt_loop_start with svc->rt, the report in svc->loop.report (stop joins it). */
cspr_status cspr_service_start(cspr_robot_service *svc);
void cspr_service_stop(cspr_robot_service *svc);

/* Non-RT side: queue a command (0 if the ring is full) and wake the loop if it waits between ticks: it decides the
 * command at once (reply, mode event) rather than at its next tick, and keeps its deadlines; drain replies,
 * events, telemetry (0 when empty). */
int cspr_service_send(cspr_robot_service *svc, const cspr_command *cmd);
int cspr_service_poll_reply(cspr_robot_service *svc, cspr_reply *out);
int cspr_service_poll_event(cspr_robot_service *svc, cspr_event *out);
int cspr_service_poll_telemetry(cspr_robot_service *svc, cspr_telemetry *out);

/* Wake-up of the non-RT side without polling. Read the sequence, drain the rings, then wait with that value:
 * cspr_service_wait returns at once if the loop pushed anything since (the sequence moved), else sleeps on a
 * futex until the loop's next push, cspr_service_stop, or timeout_ns [ns] (<= 0: no wait). Returns the sequence
 * now (== seen: timed out). One waiter thread is the intended use; several are safe (all are woken). */
uint32_t cspr_service_wake_seq(cspr_robot_service *svc);
uint32_t cspr_service_wait(cspr_robot_service *svc, uint32_t seen, int64_t timeout_ns);

/* The pose the loop holds (or follows) now, as of its last tick [m, rad]: what a new motion must start from. */
void cspr_service_held_pose(cspr_robot_service *svc, double x[6]);

/* The last finished motion: its id (0: none), outcome (cspr_motion_outcome) and loop time [s]. Consistent triple. */
void cspr_service_last_motion(cspr_robot_service *svc, int64_t *motion_id, int *outcome, double *t);

/* The loop body, one tick (exposed for deterministic tests without a thread). */
void cspr_service_tick(cspr_robot_service *svc, int64_t tick_ns_prev, int64_t period_ns);

#endif
