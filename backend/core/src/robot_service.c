/* The robot control service loop: mode state machine, commands, telemetry, events. See cspr/robot_service.h. */
#define _GNU_SOURCE /* syscall(2) for the futex */
#include "cspr/robot_service.h"

#include <limits.h>
#include <linux/futex.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include "cspr/kinematics.h"
#include "cspr/transmission.h"

static const char *const MODE_NAMES[CSPR_MODE_COUNT] = {"idle",    "ready",   "running", "paused",
                                                        "stopping", "faulted", "estopped"};
static const char *const CMD_NAMES[CSPR_CMD_COUNT] = {"none",  "load",  "start", "pause", "resume",
                                                      "abort", "estop", "reset", "home"};

static const char *const EVENT_NAMES[CSPR_EVENT_COUNT] = {"none",    "mode",  "completed",
                                                          "aborted", "fault", "progress"};
static const char *const OUTCOME_NAMES[CSPR_OUTCOME_COUNT] = {"", "completed", "aborted", "fault", "estop"};

const char *cspr_event_name(int kind) { return (kind > 0 && kind < CSPR_EVENT_COUNT) ? EVENT_NAMES[kind] : "unknown"; }
const char *cspr_outcome_name(int outcome)
{
    return (outcome >= 0 && outcome < CSPR_OUTCOME_COUNT) ? OUTCOME_NAMES[outcome] : "unknown";
}
const char *cspr_mode_name(int mode) { return (mode >= 0 && mode < CSPR_MODE_COUNT) ? MODE_NAMES[mode] : "unknown"; }
const char *cspr_command_name(int verb) { return (verb > 0 && verb < CSPR_CMD_COUNT) ? CMD_NAMES[verb] : "unknown"; }

/* Which commands each mode accepts (bit v set: verb v valid). */
#define B(v) (1u << (v))
static const unsigned VALID[CSPR_MODE_COUNT] = {
    [CSPR_MODE_IDLE] = B(CSPR_CMD_LOAD) | B(CSPR_CMD_HOME) | B(CSPR_CMD_ESTOP),
    [CSPR_MODE_READY] = B(CSPR_CMD_LOAD) | B(CSPR_CMD_START) | B(CSPR_CMD_HOME) | B(CSPR_CMD_ABORT) | B(CSPR_CMD_ESTOP),
    [CSPR_MODE_RUNNING] = B(CSPR_CMD_PAUSE) | B(CSPR_CMD_ABORT) | B(CSPR_CMD_ESTOP),
    [CSPR_MODE_PAUSED] = B(CSPR_CMD_RESUME) | B(CSPR_CMD_ABORT) | B(CSPR_CMD_ESTOP),
    [CSPR_MODE_STOPPING] = B(CSPR_CMD_ESTOP),
    [CSPR_MODE_FAULTED] = B(CSPR_CMD_RESET) | B(CSPR_CMD_ESTOP),
    [CSPR_MODE_ESTOPPED] = B(CSPR_CMD_RESET),
};

int cspr_service_command_valid(int mode, int verb)
{
    if (mode < 0 || mode >= CSPR_MODE_COUNT || verb <= 0 || verb >= CSPR_CMD_COUNT) return 0;
    return (VALID[mode] & B(verb)) != 0;
}

cspr_status cspr_service_init(cspr_robot_service *svc, const cspr_robot_model *ctrl_model,
                              const cspr_controller_config *ctrl_cfg, const cspr_robot_model *plant_model,
                              const cspr_sim_config *sim_cfg, const double x0[6], const double home[6],
                              const cspr_rt_config *rt, int telemetry_every)
{
    if (!svc || !ctrl_model || !ctrl_cfg || !plant_model || !sim_cfg || !x0 || !home || !rt) return CSPR_INVALID_INPUT;
    if (telemetry_every < 1 || !(rt->rate_hz > 0.0) || rt->rate_hz > 100000.0) return CSPR_INVALID_INPUT;
    memset(svc, 0, sizeof *svc);
    const cspr_traj_limits lim = {1.0, 1.0, 1.0, 1.0, 0.0};
    const double wp[1][6] = {{x0[0], x0[1], x0[2], x0[3], x0[4], x0[5]}};
    cspr_trajectory hold;
    cspr_status st = cspr_trajectory_plan(&hold, wp, 1, &lim);
    if (st != CSPR_OK) return st;
    cspr_sim_config sc = *sim_cfg;
    sc.dt = 1.0 / rt->rate_hz;
    st = cspr_sim_init(&svc->sim, ctrl_model, ctrl_cfg, plant_model, &sc, &hold);
    if (st != CSPR_OK) return st;
    for (int j = 0; j < 6; ++j) {
        if (!isfinite(home[j])) return CSPR_INVALID_INPUT;
        svc->home[j] = home[j];
    }
    svc->rt = *rt;
    svc->telemetry_every = telemetry_every;
    svc->mode = CSPR_MODE_IDLE;
    svc->base_ctrl_mass = ctrl_model->mass;
    svc->base_plant_mass = plant_model->mass;
    cspr_spsc_init(&svc->cmd_ring, svc->cmd_slots, CSPR_SVC_CMD_CAP, sizeof(cspr_command));
    cspr_spsc_init(&svc->reply_ring, svc->reply_slots, CSPR_SVC_REPLY_CAP, sizeof(cspr_reply));
    cspr_spsc_init(&svc->event_ring, svc->event_slots, CSPR_SVC_EVENT_CAP, sizeof(cspr_event));
    cspr_spsc_init(&svc->tel_ring, svc->tel_slots, CSPR_SVC_TELEMETRY_CAP, sizeof(cspr_telemetry));
    atomic_store(&svc->shared_mode, CSPR_MODE_IDLE);
    for (int j = 0; j < 6; ++j) atomic_store(&svc->held_pose[j], x0[j]);
    return CSPR_OK;
}

/* Wall clock [s since the Unix epoch]: clock_gettime(CLOCK_REALTIME) is served by the vDSO on Linux x86-64 and
 * arm64 (no kernel entry), read only when a record is emitted. */
static double wall_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void emit(cspr_robot_service *svc, int kind, int detail)
{
    const cspr_event ev = {svc->sim.t, kind, svc->mode, detail, svc->motion_id, wall_now()};
    cspr_spsc_push(&svc->event_ring, &ev);
    svc->wake_pending = 1;
}

static long futex(_Atomic uint32_t *addr, int op, uint32_t val, const struct timespec *timeout)
{
    /* _Atomic uint32_t has the representation of uint32_t (C11 7.17.6 note, GCC/Clang on Linux) */
    return syscall(SYS_futex, (uint32_t *)addr, op, val, timeout, NULL, 0);
}

/* Publish this tick's pushes to the non-RT side: one atomic increment, and one non-blocking FUTEX_WAKE only when
 * the pump sleeps in cspr_service_wait. The sequence increment and the waiter check are both seq_cst, mirroring
 * the waiter's (register, re-check) pair: either the loop sees the waiter, or the waiter sees the new sequence. */
static void wake_non_rt(cspr_robot_service *svc)
{
    atomic_fetch_add(&svc->wake_seq, 1u);
    if (atomic_load(&svc->wake_waiters) > 0) futex(&svc->wake_seq, FUTEX_WAKE_PRIVATE, INT_MAX, NULL);
}

uint32_t cspr_service_wake_seq(cspr_robot_service *svc) { return atomic_load(&svc->wake_seq); }

uint32_t cspr_service_wait(cspr_robot_service *svc, uint32_t seen, int64_t timeout_ns)
{
    uint32_t now = atomic_load(&svc->wake_seq);
    if (now != seen || timeout_ns <= 0) return now;
    struct timespec deadline, t;
    clock_gettime(CLOCK_MONOTONIC, &deadline);
    const int64_t end_ns = (int64_t)deadline.tv_sec * 1000000000LL + deadline.tv_nsec + timeout_ns;
    atomic_fetch_add(&svc->wake_waiters, 1u);
    for (;;) {
        now = atomic_load(&svc->wake_seq);
        if (now != seen) break;
        clock_gettime(CLOCK_MONOTONIC, &t);
        const int64_t left = end_ns - ((int64_t)t.tv_sec * 1000000000LL + t.tv_nsec);
        if (left <= 0) break;
        const struct timespec rel = {(time_t)(left / 1000000000LL), (long)(left % 1000000000LL)};
        /* returns at once (EAGAIN) if the sequence already moved; EINTR and spurious wake-ups loop */
        futex(&svc->wake_seq, FUTEX_WAIT_PRIVATE, seen, &rel);
    }
    atomic_fetch_sub(&svc->wake_waiters, 1u);
    return now;
}

static void set_mode(cspr_robot_service *svc, int mode)
{
    if (svc->mode == mode) return;
    svc->mode = mode;
    atomic_store_explicit(&svc->shared_mode, mode, memory_order_release);
    emit(svc, CSPR_EVENT_MODE, mode);
}

/* Remember how the current motion ended (loop thread only: the single writer of the seqlock). */
static void finish_motion(cspr_robot_service *svc, int outcome)
{
    if (svc->motion_id == 0) return;
    const uint64_t seq = atomic_load_explicit(&svc->last_seq, memory_order_relaxed);
    atomic_store_explicit(&svc->last_seq, seq + 1, memory_order_relaxed);
    atomic_thread_fence(memory_order_release);
    atomic_store_explicit(&svc->last_motion_id, svc->motion_id, memory_order_relaxed);
    atomic_store_explicit(&svc->last_outcome, outcome, memory_order_relaxed);
    atomic_store_explicit(&svc->last_motion_t, svc->sim.t, memory_order_relaxed);
    atomic_store_explicit(&svc->last_seq, seq + 2, memory_order_release);
}

void cspr_service_last_motion(cspr_robot_service *svc, int64_t *motion_id, int *outcome, double *t)
{
    uint64_t s0, s1;
    do {
        s0 = atomic_load_explicit(&svc->last_seq, memory_order_acquire);
        *motion_id = atomic_load_explicit(&svc->last_motion_id, memory_order_relaxed);
        *outcome = atomic_load_explicit(&svc->last_outcome, memory_order_relaxed);
        *t = atomic_load_explicit(&svc->last_motion_t, memory_order_relaxed);
        atomic_thread_fence(memory_order_acquire);
        s1 = atomic_load_explicit(&svc->last_seq, memory_order_relaxed);
    } while ((s0 & 1u) || s0 != s1);
}

static int load_motion(cspr_robot_service *svc, const cspr_command *c, char *reason, size_t n)
{
    if (!(c->payload_kg >= 0.0) || !isfinite(c->payload_kg)) {
        snprintf(reason, n, "payload %g kg is not a finite mass >= 0", c->payload_kg);
        return 0;
    }
    if (cspr_sim_load(&svc->sim, &c->traj) != CSPR_OK) {
        double here[6];
        cspr_sim_desired_pose(&svc->sim, here);
        snprintf(reason, n, "the motion must start at the held pose (%.4f, %.4f, %.4f) m", here[0], here[1], here[2]);
        return 0;
    }
    const double ratio = svc->base_plant_mass / svc->base_ctrl_mass;
    cspr_sim_set_masses(&svc->sim, svc->base_ctrl_mass + c->payload_kg, svc->base_plant_mass + c->payload_kg * ratio);
    svc->payload_kg = c->payload_kg;
    svc->motion_id = c->id;
    svc->last_segment = 0;
    return 1;
}

static void handle_command(cspr_robot_service *svc, const cspr_command *c)
{
    cspr_reply r;
    memset(&r, 0, sizeof r);
    r.id = c->id;
    r.verb = c->verb;
    r.mode_before = svc->mode;
    r.t = svc->sim.t;
    if (c->verb <= 0 || c->verb >= CSPR_CMD_COUNT) {
        snprintf(r.reason, sizeof r.reason, "unknown command %d", c->verb);
    } else if (!(VALID[svc->mode] & B(c->verb))) {
        snprintf(r.reason, sizeof r.reason, "'%s' is not valid in mode '%s'", cspr_command_name(c->verb),
                 cspr_mode_name(svc->mode));
    } else {
        r.accepted = 1;
        switch (c->verb) {
        case CSPR_CMD_LOAD:
            r.accepted = load_motion(svc, c, r.reason, sizeof r.reason);
            if (r.accepted) set_mode(svc, CSPR_MODE_READY);
            break;
        case CSPR_CMD_HOME:
            r.accepted = load_motion(svc, c, r.reason, sizeof r.reason);
            if (r.accepted) {
                cspr_sim_start(&svc->sim);
                set_mode(svc, CSPR_MODE_RUNNING);
            }
            break;
        case CSPR_CMD_START:
            cspr_sim_start(&svc->sim);
            set_mode(svc, CSPR_MODE_RUNNING);
            break;
        case CSPR_CMD_PAUSE:
            cspr_sim_pause(&svc->sim);
            set_mode(svc, CSPR_MODE_PAUSED);
            break;
        case CSPR_CMD_RESUME:
            cspr_sim_resume(&svc->sim);
            set_mode(svc, CSPR_MODE_RUNNING);
            break;
        case CSPR_CMD_ABORT:
            if (svc->mode == CSPR_MODE_READY) {
                cspr_sim_hold_here(&svc->sim);
                finish_motion(svc, CSPR_OUTCOME_ABORTED);
                svc->motion_id = 0;
                set_mode(svc, CSPR_MODE_IDLE);
            } else {
                cspr_sim_pause(&svc->sim);
                svc->stopping_to_fault = 0;
                set_mode(svc, CSPR_MODE_STOPPING);
            }
            break;
        case CSPR_CMD_ESTOP:
            if (svc->mode != CSPR_MODE_FAULTED && svc->mode != CSPR_MODE_IDLE) finish_motion(svc, CSPR_OUTCOME_ESTOP);
            cspr_sim_brake(&svc->sim, 1);
            set_mode(svc, CSPR_MODE_ESTOPPED);
            break;
        case CSPR_CMD_RESET:
            cspr_sim_brake(&svc->sim, 0);
            cspr_sim_hold_here(&svc->sim);
            cspr_sim_clear_faults(&svc->sim);
            svc->motion_id = 0;
            set_mode(svc, CSPR_MODE_IDLE);
            break;
        default:
            break;
        }
    }
    r.mode_after = svc->mode;
    cspr_spsc_push(&svc->reply_ring, &r);
    svc->wake_pending = 1;
}

/* Transitions driven by the motion itself. */
static void supervise(cspr_robot_service *svc)
{
    cspr_sim *s = &svc->sim;
    const int faults = cspr_supervisor_faults(&s->sup);
    const int moving = svc->mode == CSPR_MODE_RUNNING || svc->mode == CSPR_MODE_PAUSED;
    /* a drive fault brakes the winches in any mode (cspr_sim_step): the service must say faulted, also at rest */
    const int drive = (faults & CSPR_STOP_DRIVE_FAULT) &&
                      (svc->mode == CSPR_MODE_IDLE || svc->mode == CSPR_MODE_READY ||
                       (svc->mode == CSPR_MODE_STOPPING && !svc->stopping_to_fault));
    if ((moving && faults) || drive) {
        svc->stopping_to_fault = 1;
        set_mode(svc, CSPR_MODE_STOPPING);
        emit(svc, CSPR_EVENT_FAULT, s->sup.stop_reasons);
    }
    if (svc->mode == CSPR_MODE_RUNNING) {
        const int seg = cspr_trajectory_segment(&s->traj, s->sigma);
        if (seg > svc->last_segment) {
            svc->last_segment = seg;
            emit(svc, CSPR_EVENT_PROGRESS, seg);
        }
        if (cspr_sim_finished(s)) {
            emit(svc, CSPR_EVENT_COMPLETED, 0);
            finish_motion(svc, CSPR_OUTCOME_COMPLETED);
            cspr_sim_hold_here(s);
            svc->motion_id = 0;
            set_mode(svc, CSPR_MODE_IDLE);
        }
    } else if (svc->mode == CSPR_MODE_STOPPING && s->phase == CSPR_MOTION_HOLD) {
        cspr_sim_hold_here(s);
        if (svc->stopping_to_fault) {
            finish_motion(svc, CSPR_OUTCOME_FAULT);
            set_mode(svc, CSPR_MODE_FAULTED);
        } else {
            emit(svc, CSPR_EVENT_ABORTED, 0);
            finish_motion(svc, CSPR_OUTCOME_ABORTED);
            svc->motion_id = 0;
            set_mode(svc, CSPR_MODE_IDLE);
        }
    }
}

/* The commands waiting in the ring, at most 4 at a time (a flood cannot hold the loop). */
static void take_commands(cspr_robot_service *svc)
{
    cspr_command c;
    for (int k = 0; k < 4 && cspr_spsc_pop(&svc->cmd_ring, &c); ++k) handle_command(svc, &c);
}

/* Woken between two ticks by cspr_service_send: the command is decided now (an e-stop puts the loop in e-stop and
 * no torque is computed from then on) and its reply and events go out at once, instead of at the next tick, up to
 * one period later. The next tick starts at its own deadline. */
static void service_wake(void *ctx)
{
    cspr_robot_service *svc = ctx;
    take_commands(svc);
    if (svc->wake_pending) {
        svc->wake_pending = 0;
        wake_non_rt(svc);
    }
}

void cspr_service_tick(cspr_robot_service *svc, int64_t tick_ns_prev, int64_t period_ns)
{
    take_commands(svc);
    cspr_sim_sample smp;
    cspr_sim_step(&svc->sim, &smp);
    supervise(svc);
    double held[6];
    cspr_sim_desired_pose(&svc->sim, held);
    for (int j = 0; j < 6; ++j) atomic_store_explicit(&svc->held_pose[j], held[j], memory_order_relaxed);
    const double nominal_ns = 1e9 / svc->rt.rate_hz;
    svc->tick_us_window = fmax(svc->tick_us_window, (double)tick_ns_prev / 1e3);
    if (period_ns > 0) svc->jitter_us_window = fmax(svc->jitter_us_window, fabs((double)period_ns - nominal_ns) / 1e3);
    const int64_t tick = atomic_fetch_add(&svc->ticks, 1);
    if (tick % svc->telemetry_every == 0) {
        cspr_telemetry tl;
        const cspr_sim *s = &svc->sim;
        const int m = s->ctrl.model.m;
        memset(&tl, 0, sizeof tl);
        tl.t = s->t;
        tl.tick = tick;
        tl.mode = svc->mode;
        tl.motion_id = svc->motion_id;
        const double dur = cspr_trajectory_duration(&s->traj);
        tl.progress = dur > 0.0 ? s->sigma / dur : (svc->mode == CSPR_MODE_IDLE ? 0.0 : 1.0);
        tl.segment = cspr_trajectory_segment(&s->traj, s->sigma);
        tl.payload_kg = svc->payload_kg;
        memcpy(tl.x_d, smp.x_d, sizeof tl.x_d);
        memcpy(tl.xd_d, smp.xd_d, sizeof tl.xd_d);
        memcpy(tl.x, smp.x, sizeof tl.x);
        memcpy(tl.xd, smp.xd, sizeof tl.xd);
        for (int i = 0; i < m; ++i) {
            /* geometric lengths where known (simulation), else the transmission's (16) from the motor angle */
            tl.lengths[i] = s->meas.length_valid ? s->meas.length[i]
                                                 : cspr_tx_length(&s->ctrl.model, i, s->meas.q[i]);
            tl.t_cmd[i] = smp.t_cmd[i];
            tl.t_sim[i] = smp.t_sim[i];
            tl.t_min[i] = s->ctrl.model.t_min[i];
            tl.t_max[i] = s->ctrl.model.t_max[i];
        }
        tl.td_status = (int)smp.td_status;
        tl.faults = (int)smp.faults;
        tl.stop_reasons = s->sup.stop_reasons;
        tl.n_vertices = (int)smp.n_vertices;
        memcpy(tl.vertices, smp.vertices, sizeof tl.vertices);
        tl.centroid[0] = smp.centroid[0];
        tl.centroid[1] = smp.centroid[1];
        memcpy(tl.tp, s->last_tp, sizeof tl.tp);
        memcpy(tl.nullspace, s->last_nullspace, sizeof tl.nullspace);
        tl.margin_lambda = smp.margin_lambda;
        tl.err_pos = smp.err_pos;
        tl.err_ori = smp.err_ori;
        tl.tick_us_max = svc->tick_us_window;
        tl.jitter_us_max = svc->jitter_us_window;
        tl.overruns = atomic_load_explicit(&svc->loop.overruns, memory_order_relaxed);
        tl.wall_time = wall_now();
        cspr_spsc_push(&svc->tel_ring, &tl);
        svc->tick_us_window = svc->jitter_us_window = 0.0;
        svc->wake_pending = 1;
    }
    /* at most one wake-up per tick, after everything the tick pushed (replies, events, telemetry) */
    if (svc->wake_pending) {
        svc->wake_pending = 0;
        wake_non_rt(svc);
    }
}

static int service_tick(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns)
{
    (void)k;
    cspr_service_tick(ctx, prev_compute_ns, period_ns);
    return 0; /* runs until cspr_service_stop */
}

cspr_status cspr_service_start(cspr_robot_service *svc)
{
    cspr_rt_loop_on_wake(&svc->loop, service_wake);
    return cspr_rt_loop_start(&svc->loop, &svc->rt, service_tick, svc);
}

void cspr_service_stop(cspr_robot_service *svc)
{
    cspr_rt_loop_stop(&svc->loop);
    wake_non_rt(svc); /* a waiter returns now rather than at its timeout */
}

void cspr_service_held_pose(cspr_robot_service *svc, double x[6])
{
    for (int j = 0; j < 6; ++j) x[j] = atomic_load_explicit(&svc->held_pose[j], memory_order_relaxed);
}

int cspr_service_send(cspr_robot_service *svc, const cspr_command *cmd)
{
    const int ok = cspr_spsc_push(&svc->cmd_ring, cmd);
    if (ok) cspr_rt_loop_wake(&svc->loop); /* the loop takes it now if it waits for its next tick */
    return ok;
}
int cspr_service_poll_reply(cspr_robot_service *svc, cspr_reply *out) { return cspr_spsc_pop(&svc->reply_ring, out); }
int cspr_service_poll_event(cspr_robot_service *svc, cspr_event *out) { return cspr_spsc_pop(&svc->event_ring, out); }
int cspr_service_poll_telemetry(cspr_robot_service *svc, cspr_telemetry *out)
{
    return cspr_spsc_pop(&svc->tel_ring, out);
}
