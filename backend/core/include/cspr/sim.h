/* One robot's control step: read the drives -> trajectory (with path-time scaling for smooth stops) -> controller
 * -> supervisor -> write the drives, through the drive I/O interface (cspr/drive_io.h) only. By default the drives
 * are the simulated plant (cspr/drive_io_sim.h, built by cspr_sim_init); cspr_sim_attach_drives puts external ones
 * (cspr/drive_io_ring.h) in its place. The real-time loop (cspr/rt_loop.h), the robot service and the offline runner
 * all call cspr_sim_step; none allocates after cspr_sim_init. */
#ifndef CSPR_SIM_H
#define CSPR_SIM_H

#include <stdint.h>

#include "cspr/controller.h"
#include "cspr/drive_io.h"
#include "cspr/drive_io_sim.h"
#include "cspr/supervisor.h"
#include "cspr/trajectory.h"

typedef enum {
    CSPR_MOTION_HOLD = 0,     /* holding the current desired pose (idle, paused or finished) */
    CSPR_MOTION_RUN = 1,      /* following the trajectory at nominal speed */
    CSPR_MOTION_RAMP_DOWN = 2,/* slowing down along the path to a stop (pause, abort, fault) */
    CSPR_MOTION_RAMP_UP = 3   /* resuming along the path */
} cspr_motion_phase;

typedef struct {
    double dt;                    /* control period [s] */
    int n_substeps;               /* plant integration steps per tick */
    double stop_time_s;           /* duration of a controlled stop / resume ramp [s] */
    double max_position_error_m;  /* supervisor: tracking error that triggers a controlled stop [m] (copied into
                                   * s->sup.cfg at init; the supervisor's copy is the one in use) */
    int estimate_bias;            /* 1: at each start from rest, cspr_controller_estimate_bias from measured tensions */
    double governor_start_m;      /* tracking governor: the path slows when |J+ dq| (position part) exceeds this [m]; 0 off */
    double governor_full_m;       /* ... down to governor_min_rate of its nominal speed at this error [m] */
    double governor_min_rate;     /* slowest path rate under the governor [-] */
} cspr_sim_config;

/* Figures over every tick (the Python summary's source; logged rows are a decimated view). The tracking error is
 * |p_d(sigma_k) - p(t_k)|: the desired pose of the same tick as the measurement the controller used. */
typedef struct {
    int64_t ticks;                /* ticks stepped */
    int64_t err_ticks;            /* ticks with a measured pose (the error statistics' count) */
    double err_pos_max;           /* max |p_d - p| [m] */
    double err_pos_sq_sum;        /* sum of |p_d - p|^2 [m^2] (rms = sqrt(sum / err_ticks)) */
    double err_ori_max;           /* max rotation angle between R_d and R [rad] */
    double max_tension_step;      /* max over ticks and cables of |t_cmd(k) - t_cmd(k-1)| [N] (controller ticks) */
    double min_margin_tmin;       /* min over ticks and cables of t_cmd - t_min [N] */
    double min_margin_tmax;       /* min over ticks and cables of t_max - t_cmd [N] */
    double min_sim_tension;       /* min over ticks and cables of the measured tension [N] (0: a slack cable) */
    int64_t slack_ticks;          /* ticks with at least one slack cable */
    int64_t pid_scaled_ticks;     /* ticks whose PID wrench was scaled down to stay feasible */
    int64_t governor_ticks;       /* ticks on which the tracking governor slowed the path */
    int64_t motor_side_ticks;     /* ticks with part of the PID remainder applied at the motors (motor_side_scale > 0) */
} cspr_sim_stats;

typedef struct {
    cspr_controller ctrl;
    cspr_supervisor sup;          /* stop reasons (latched) and fault counters */
    cspr_drive_io_sim sim_drive;  /* the simulated plant: the default drives */
    cspr_drive_io io;             /* the drives the step talks to (sim_drive's interface, or attached ones) */
    cspr_drive_measurement meas;  /* the measurement after the last write (the state the command produced) */
    int brake;                    /* 1: winch brakes commanded (e-stop or drive fault) */
    cspr_trajectory traj;
    cspr_sim_config cfg;
    double t;                     /* simulated time [s] */
    int64_t tick;
    double sigma, sigma_dot, sigma_ddot; /* path time [s], its rate [-] and rate of change [1/s] */
    int phase;                    /* cspr_motion_phase */
    double ramp_elapsed, ramp_from, ramp_to;
    int64_t finished_ticks;       /* consecutive ticks at rest after the end of the motion (for cspr_sim_run) */
    int64_t last_ctrl_ns;         /* controller compute time of the last tick [ns] */
    double ctrl_mass_target;      /* the controller model's mass being ramped to [kg] */
    double ctrl_mass_rate;        /* its ramp rate [kg/s] */
    cspr_sim_stats stats;         /* every-tick figures since init (not from logged rows) */
    double t_prev[CSPR_MAX_CABLES];       /* the previous tick's commanded tensions [N] (for the per-tick step) */
    int have_t_prev;              /* 0 until a tick ran the controller (and after the brakes) */
    double last_err_est;          /* the controller's position error estimate |J+ dq| of the last tick [m] */
    double last_tp[CSPR_MAX_CABLES];      /* the last tick's TD particular solution t_p [N] (zeros: no polygon) */
    double last_nullspace[CSPR_MAX_CABLES * 2]; /* and its nullspace basis N, m x 2 row-major */
    /* the desired state at the path time the last step ended on (it evaluates it for the supervisor): the next step
     * starts from the same sigma and reuses it; cleared whenever the trajectory or sigma is replaced */
    int next_valid;
    double next_sigma, next_x[6], next_v[6], next_a[6];
    /* the smallest cosine of the orientation error so far (acos is decreasing: err_ori_max = acos of it, so acos
     * runs only on a new minimum or a logged row); above 1 until the first tick */
    double ori_cos_min;
} cspr_sim;

/* Every field a double, so that a sample is a flat row of a log (names: cspr_sim_sample_field). */
typedef struct {
    double t, sigma, phase;
    double x_d[6], xd_d[6], xdd_d[6], x[6], xd[6], x_eval[6]; /* desired pose, rate and acceleration, measured */
    double f[6], f_ff[6], dx[6];
    double t_cmd[CSPR_MAX_CABLES], t_sim[CSPR_MAX_CABLES], torque[CSPR_MAX_CABLES];
    double q_d[CSPR_MAX_CABLES], q_meas[CSPR_MAX_CABLES];
    double td_status, faults, margin_lambda, margin_tension, n_vertices;
    double vertices[CSPR_MAX_VERTICES * 2], centroid[2];
    double err_pos, err_ori;      /* |p_d - p| [m], rotation angle between R_d and R [rad] */
    double ctrl_ns;               /* controller compute time of this tick [ns] */
    double slack_mask;
} cspr_sim_sample;

#define CSPR_SIM_SAMPLE_DOUBLES ((int)(sizeof(cspr_sim_sample) / sizeof(double)))

/* Field table for logs: name, offset (in doubles) and length; returns 0 past the last field. */
int cspr_sim_sample_field(int index, const char **name, int *offset, int *length);

void cspr_sim_default_config(cspr_sim_config *cfg);

/* Controller model and true (plant) model may differ. The plant starts at rest at the trajectory's first pose in
 * static equilibrium; the controller starts holding it. CSPR_INFEASIBLE if that pose is statically infeasible. */
cspr_status cspr_sim_init(cspr_sim *s, const cspr_robot_model *ctrl_model, const cspr_controller_config *ctrl_cfg,
                          const cspr_robot_model *plant_model, const cspr_sim_config *cfg, const cspr_trajectory *traj);

/* Talk to other drives than the simulated plant from now on (e.g. cspr_drive_io_ring_io); io's context must
 * outlive the sim. The controller keeps its state; call before the motion starts. */
void cspr_sim_attach_drives(cspr_sim *s, const cspr_drive_io *io);

/* Start (or restart from its current path time) the trajectory at nominal speed. At rest, with measured tensions and
 * cfg.estimate_bias, first estimates the static wrench the controller's model misses (cspr_controller_estimate_bias). */
void cspr_sim_start(cspr_sim *s);
/* Smooth stop on the path over cfg.stop_time_s (pause); resume ramps back up. */
void cspr_sim_pause(cspr_sim *s);
void cspr_sim_resume(cspr_sim *s);

/* One control tick k: read the drives (measurement of t_k), the desired state at the path time of the same tick
 * (sigma_k), controller, supervisor, write the drives (the simulated plant advances by dt), advance the path time
 * (the tracking governor may slow it), then read the state the command produced for the tracking check against the
 * desired pose of sigma_k+1. Fills *sample if not NULL: row k pairs the measurement of t_k with the desired state of
 * sigma_k (err_pos = |p_d - p| of the same tick). Updates s->stats (every-tick figures).
 * Returns the write's status if it failed, else the controller's. */
cspr_status cspr_sim_step(cspr_sim *s, cspr_sim_sample *sample);

/* The pose the controller is holding or following now (the trajectory at the current path time) [m, rad]. */
void cspr_sim_desired_pose(const cspr_sim *s, double x[6]);

/* Replace the motion by traj (held at its start, not started). CSPR_INVALID_INPUT unless traj starts at the
 * current desired pose (within 1 um and 1 urad) and the motion is at rest. */
cspr_status cspr_sim_load(cspr_sim *s, const cspr_trajectory *traj);

/* Forget the motion and hold the current desired pose. */
void cspr_sim_hold_here(cspr_sim *s);

/* Masses of the controller's model and of the simulated plant [kg] (payload picked or placed), reached by a linear
 * ramp over CSPR_SIM_MASS_RAMP_S (a gripper takes or releases a load progressively; a step would jolt the loop).
 * The plant's is the simulated world's (cspr_drive_io_sim_set_mass); it does nothing to attached drives. */
#define CSPR_SIM_MASS_RAMP_S 0.5
cspr_status cspr_sim_set_masses(cspr_sim *s, double ctrl_mass, double plant_mass);

/* Clear the supervisor's latched stop reasons and the controller's integrator/filters (after a fault or an
 * e-stop). */
void cspr_sim_clear_faults(cspr_sim *s);

/* Engage (1) or release (0) the winch brakes; while engaged the controller is not run and the path is frozen. */
void cspr_sim_brake(cspr_sim *s, int on);

/* 1 when the trajectory is complete and the motion has come to rest. */
int cspr_sim_finished(const cspr_sim *s);

/* Run up to n ticks (stopping early once finished + hold_ticks), copying every log_every-th sample into
 * log (capacity log_capacity rows) and each tick's controller time [ns] into tick_ns (capacity n, may be NULL).
 * Returns the number of ticks run; *n_logged receives the rows written. */
int64_t cspr_sim_run(cspr_sim *s, int64_t n, int64_t hold_ticks, int log_every, double *log, int64_t log_capacity,
                     int64_t *n_logged, int64_t *tick_ns);

#endif
