/* C tests of the robot control service: the SPSC ring (including a two-thread stress run) and the mode state
 * machine driven tick by tick (no thread, deterministic): every valid and invalid command in every mode,
 * completion, abort, pause/resume, fault, e-stop brakes, reset. Plain and ASan + UBSan builds. */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "test_support.h"
#include "cspr/kinematics.h"
#include "cspr/robot_service.h"


/* --- SPSC ring ------------------------------------------------------------------------------------------------ */
typedef struct {
    cspr_spsc_ring *r;
    int n;
} stress_args;

static int64_t cspr_rt_test_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void *producer(void *p)
{
    stress_args *a = p;
    for (int i = 0; i < a->n;) {
        int64_t v = i;
        if (cspr_spsc_push(a->r, &v)) ++i; /* retry when full: no loss in this test */
    }
    return NULL;
}

static void test_ring(void)
{
    cspr_spsc_ring r;
    int64_t storage[8], v;
    cspr_spsc_init(&r, storage, 8, sizeof(int64_t));
    CHECK(!cspr_spsc_pop(&r, &v), "empty pop");
    for (int64_t i = 0; i < 8; ++i) CHECK(cspr_spsc_push(&r, &i), "push %lld", (long long)i);
    int64_t extra = 99;
    CHECK(!cspr_spsc_push(&r, &extra), "full ring refuses");
    CHECK(atomic_load(&r.dropped) == 1, "drop counted");
    for (int64_t i = 0; i < 8; ++i) CHECK(cspr_spsc_pop(&r, &v) && v == i, "fifo order %lld", (long long)i);
    /* two threads, 200k records through an 8-slot ring: order and completeness */
    cspr_spsc_init(&r, storage, 8, sizeof(int64_t));
    stress_args a = {&r, 200000};
    pthread_t th;
    pthread_create(&th, NULL, producer, &a);
    int64_t expect = 0;
    int ok = 1;
    while (expect < a.n) {
        if (cspr_spsc_pop(&r, &v)) {
            if (v != expect) ok = 0;
            ++expect;
        }
    }
    pthread_join(th, NULL);
    CHECK(ok, "two-thread order preserved over %d records", a.n);
}

/* the loop tests' CoGiRo model (test_support.h) */
static void cogiro(cspr_robot_model *md) { test_cogiro_model(md); }

static cspr_robot_service *make_service(void)
{
    cspr_robot_model md;
    cogiro(&md);
    cspr_controller_config cc;
    cspr_controller_default_config(&cc);
    cspr_sim_config sc;
    cspr_sim_default_config(&sc);
    const cspr_rt_config rt = {2000.0, 0, -1, 0};
    const double x0[6] = {0, 0, 2, 0, 0, 0};
    cspr_robot_service *svc = malloc(sizeof *svc);
    CHECK(cspr_service_init(svc, &md, &cc, &md, &sc, x0, x0, &rt, 10) == CSPR_OK, "init");
    return svc;
}

static void motion(cspr_trajectory *tr, double dx)
{
    const double wp[2][6] = {{0, 0, 2, 0, 0, 0}, {dx, 0, 2, 0, 0, 0}};
    const cspr_traj_limits lim = {0.5, 0.5, 0.3, 0.3, 0.0};
    cspr_trajectory_plan(tr, wp, 2, &lim);
}

/* send one command and run one tick; return the reply */
static cspr_reply command(cspr_robot_service *svc, int verb, double dx)
{
    static int64_t next_id = 1;
    cspr_command *c = calloc(1, sizeof *c);
    c->id = next_id++;
    c->verb = verb;
    if (verb == CSPR_CMD_LOAD || verb == CSPR_CMD_HOME) motion(&c->traj, dx);
    CHECK(cspr_service_send(svc, c), "send");
    free(c);
    cspr_service_tick(svc, 0, 0);
    cspr_reply r;
    memset(&r, 0, sizeof r);
    CHECK(cspr_service_poll_reply(svc, &r), "a reply for every command");
    return r;
}

static void ticks(cspr_robot_service *svc, int n)
{
    for (int k = 0; k < n; ++k) cspr_service_tick(svc, 0, 0);
}

static int drain_events(cspr_robot_service *svc, int kind)
{
    cspr_event e;
    int found = 0;
    while (cspr_service_poll_event(svc, &e)) found += (e.kind == kind);
    return found;
}

static void drain_telemetry(cspr_robot_service *svc)
{
    cspr_telemetry t;
    while (cspr_service_poll_telemetry(svc, &t)) {
    }
}

/* drive a fresh service into each mode */
static cspr_robot_service *in_mode(int mode)
{
    cspr_robot_service *svc = make_service();
    switch (mode) {
    case CSPR_MODE_IDLE: break;
    case CSPR_MODE_READY: command(svc, CSPR_CMD_LOAD, 0.5); break;
    case CSPR_MODE_RUNNING:
        command(svc, CSPR_CMD_LOAD, 0.5);
        command(svc, CSPR_CMD_START, 0);
        ticks(svc, 200);
        break;
    case CSPR_MODE_PAUSED:
        command(svc, CSPR_CMD_LOAD, 0.5);
        command(svc, CSPR_CMD_START, 0);
        ticks(svc, 200);
        command(svc, CSPR_CMD_PAUSE, 0);
        break;
    case CSPR_MODE_STOPPING:
        command(svc, CSPR_CMD_LOAD, 0.5);
        command(svc, CSPR_CMD_START, 0);
        ticks(svc, 1000);
        command(svc, CSPR_CMD_ABORT, 0);
        break;
    case CSPR_MODE_FAULTED:
        /* a fault: the supervisor's tracking-error threshold made tiny */
        svc->sim.sup.cfg.max_position_error_m = 1e-9;
        command(svc, CSPR_CMD_LOAD, 0.5);
        command(svc, CSPR_CMD_START, 0);
        ticks(svc, 4000);
        svc->sim.sup.cfg.max_position_error_m = 0.05;
        break;
    case CSPR_MODE_ESTOPPED: command(svc, CSPR_CMD_ESTOP, 0); break;
    default: break;
    }
    drain_events(svc, 0);
    drain_telemetry(svc);
    CHECK(svc->mode == mode, "reached mode %s (at %s)", cspr_mode_name(mode), cspr_mode_name(svc->mode));
    return svc;
}

static void test_transition_table(void)
{
    /* expected mode after each accepted command (-1: rejected) */
    static const int expect[CSPR_MODE_COUNT][CSPR_CMD_COUNT] = {
        /*               none load ready? start pause resume abort estop reset home */
        [CSPR_MODE_IDLE] = {-1, CSPR_MODE_READY, -1, -1, -1, -1, CSPR_MODE_ESTOPPED, -1, CSPR_MODE_RUNNING},
        [CSPR_MODE_READY] = {-1, CSPR_MODE_READY, CSPR_MODE_RUNNING, -1, -1, CSPR_MODE_IDLE, CSPR_MODE_ESTOPPED, -1,
                             CSPR_MODE_RUNNING},
        [CSPR_MODE_RUNNING] = {-1, -1, -1, CSPR_MODE_PAUSED, -1, CSPR_MODE_STOPPING, CSPR_MODE_ESTOPPED, -1, -1},
        [CSPR_MODE_PAUSED] = {-1, -1, -1, -1, CSPR_MODE_RUNNING, CSPR_MODE_STOPPING, CSPR_MODE_ESTOPPED, -1, -1},
        [CSPR_MODE_STOPPING] = {-1, -1, -1, -1, -1, -1, CSPR_MODE_ESTOPPED, -1, -1},
        [CSPR_MODE_FAULTED] = {-1, -1, -1, -1, -1, -1, CSPR_MODE_ESTOPPED, CSPR_MODE_IDLE, -1},
        [CSPR_MODE_ESTOPPED] = {-1, -1, -1, -1, -1, -1, -1, CSPR_MODE_IDLE, -1},
    };
    for (int mode = 0; mode < CSPR_MODE_COUNT; ++mode)
        for (int verb = 1; verb < CSPR_CMD_COUNT; ++verb) {
            cspr_robot_service *svc = in_mode(mode);
            /* in paused, the path must still be loaded at the held pose for 'load' etc.; home moves dx = 0 */
            const cspr_reply r = command(svc, verb, verb == CSPR_CMD_HOME ? 0.3 : 0.5);
            const int want = expect[mode][verb];
            CHECK(r.mode_before == mode, "mode before");
            if (want < 0) {
                CHECK(!r.accepted, "%s in %s must be rejected", cspr_command_name(verb), cspr_mode_name(mode));
                CHECK(strstr(r.reason, cspr_mode_name(mode)) != NULL, "the reason names the mode: '%s'", r.reason);
                CHECK(r.mode_after == mode, "a rejected command changes nothing");
            } else {
                CHECK(r.accepted, "%s in %s must be accepted (%s)", cspr_command_name(verb), cspr_mode_name(mode),
                      r.reason);
                CHECK(r.mode_after == want, "%s in %s -> %s, got %s", cspr_command_name(verb), cspr_mode_name(mode),
                      cspr_mode_name(want), cspr_mode_name(r.mode_after));
            }
            free(svc);
        }
}

static void test_lifecycle(void)
{
    cspr_robot_service *svc = make_service();
    cspr_reply r = command(svc, CSPR_CMD_LOAD, 0.5);
    CHECK(r.accepted && svc->mode == CSPR_MODE_READY, "load");
    r = command(svc, CSPR_CMD_START, 0);
    CHECK(r.accepted && svc->mode == CSPR_MODE_RUNNING, "start");
    int completed = 0;
    for (int k = 0; k < 20000 && svc->mode == CSPR_MODE_RUNNING; ++k) cspr_service_tick(svc, 0, 0);
    completed = drain_events(svc, CSPR_EVENT_COMPLETED);
    CHECK(svc->mode == CSPR_MODE_IDLE && completed == 1, "completes into idle (mode %s, %d events)",
          cspr_mode_name(svc->mode), completed);
    int64_t last_id;
    int outcome;
    double t_end;
    cspr_service_last_motion(svc, &last_id, &outcome, &t_end);
    CHECK(last_id == r.id - 1 && outcome == CSPR_OUTCOME_COMPLETED && t_end > 1.0 && t_end <= svc->sim.t,
          "last motion: id %lld (load was %lld), %s at %g s", (long long)last_id, (long long)(r.id - 1),
          cspr_outcome_name(outcome), t_end);
    double x[6];
    cspr_sim_desired_pose(&svc->sim, x);
    CHECK(fabs(x[0] - 0.5) < 1e-9, "holds the end pose (x = %g)", x[0]);
    /* telemetry flows at 1 record per 10 ticks */
    drain_telemetry(svc);
    ticks(svc, 100);
    int n = 0;
    cspr_telemetry t;
    double worst = 0.0;
    while (cspr_service_poll_telemetry(svc, &t)) {
        ++n;
        /* the particular solution and nullspace of the TD give back the commanded tensions: t = t_p + N lambda_c */
        for (int i = 0; i < 8; ++i) {
            const double ti = t.tp[i] + t.nullspace[2 * i] * t.centroid[0] + t.nullspace[2 * i + 1] * t.centroid[1];
            worst = fmax(worst, fabs(ti - t.t_cmd[i]));
        }
    }
    CHECK(n == 10, "10 telemetry records per 100 ticks, got %d", n);
    CHECK(worst < 1e-6 && t.tp[0] > 0.0, "t_cmd = t_p + N lambda_c to %g N", worst);
    /* a motion that does not start at the held pose is refused with a reason */
    r = command(svc, CSPR_CMD_LOAD, 0.2); /* starts at x = 0, the robot holds x = 0.5 */
    CHECK(!r.accepted && strstr(r.reason, "held pose"), "load from elsewhere: '%s'", r.reason);
    /* e-stop: brakes on, motors held, the platform stays (cables hold it) */
    r = command(svc, CSPR_CMD_ESTOP, 0);
    CHECK(r.accepted && svc->sim.sim_drive.plant.brake, "estop engages the brakes");
    cspr_service_last_motion(svc, &last_id, &outcome, &t_end);
    CHECK(outcome == CSPR_OUTCOME_COMPLETED, "an e-stop at rest ends no motion (%s)", cspr_outcome_name(outcome));
    double q0[8];
    memcpy(q0, svc->sim.sim_drive.plant.q, sizeof q0);
    ticks(svc, 2000);
    double dq = 0.0;
    for (int i = 0; i < 8; ++i) dq = fmax(dq, fabs(svc->sim.sim_drive.plant.q[i] - q0[i]));
    double xa[6], va[6];
    cspr_plant_pose(&svc->sim.sim_drive.plant, xa, va);
    CHECK(dq == 0.0, "winches held under the brakes (moved %g rad)", dq);
    CHECK(fabs(xa[0] - 0.5) < 2e-3 && fabs(xa[2] - 2.0) < 2e-3, "platform held (%g, %g)", xa[0], xa[2]);
    r = command(svc, CSPR_CMD_RESET, 0);
    CHECK(r.accepted && !svc->sim.sim_drive.plant.brake && svc->mode == CSPR_MODE_IDLE, "reset releases");
    /* unknown verb */
    cspr_command c;
    memset(&c, 0, sizeof c);
    c.verb = 42;
    cspr_service_send(svc, &c);
    cspr_service_tick(svc, 0, 0);
    CHECK(cspr_service_poll_reply(svc, &r) && !r.accepted && strstr(r.reason, "unknown"), "unknown verb");
    free(svc);
}

/* The name tables are complete, in enum order, and say "unknown" past their end. */
static void test_names(void)
{
    CHECK(strcmp(cspr_command_name(CSPR_CMD_LOAD), "load") == 0 && strcmp(cspr_command_name(CSPR_CMD_HOME), "home") == 0,
          "verbs");
    CHECK(strcmp(cspr_command_name(CSPR_CMD_COUNT), "unknown") == 0, "past the verbs");
    CHECK(strcmp(cspr_mode_name(CSPR_MODE_ESTOPPED), "estopped") == 0 && strcmp(cspr_mode_name(-1), "unknown") == 0,
          "modes");
    CHECK(strcmp(cspr_event_name(CSPR_EVENT_PROGRESS), "progress") == 0 && strcmp(cspr_event_name(0), "unknown") == 0,
          "events");
    CHECK(strcmp(cspr_ctrl_fault_name(4), "kinematics") == 0 && (1 << 4) == CSPR_CTRL_FAULT_KINEMATICS &&
              strcmp(cspr_ctrl_fault_name(CSPR_CTRL_FAULT_COUNT), "unknown") == 0,
          "fault bits");
    CHECK(strcmp(cspr_stop_reason_name(1), "tracking_error") == 0 && (1 << 1) == CSPR_STOP_TRACKING_ERROR &&
              strcmp(cspr_stop_reason_name(CSPR_STOP_COUNT), "unknown") == 0,
          "stop reasons");
    CHECK(strcmp(cspr_td_method_name(CSPR_TD_CLOSED_FORM), "closed_form") == 0, "td methods");
    CHECK(strcmp(cspr_status_name(CSPR_DEGENERATE_GEOMETRY), "degenerate_geometry") == 0, "statuses");
    CHECK(strcmp(cspr_outcome_name(CSPR_OUTCOME_ESTOP), "estop") == 0 && cspr_outcome_name(0)[0] == '\0', "outcomes");
    for (int k = 0; k < CSPR_STATUS_COUNT; ++k) CHECK(strcmp(cspr_status_name(k), "unknown") != 0, "status %d named", k);
}

/* How a motion ended is remembered: aborted before start, e-stopped while running. */
static void test_last_motion(void)
{
    int64_t id;
    int outcome;
    double t;
    cspr_robot_service *svc = make_service();
    cspr_service_last_motion(svc, &id, &outcome, &t);
    CHECK(id == 0 && outcome == CSPR_OUTCOME_NONE, "nothing finished yet");
    cspr_reply r = command(svc, CSPR_CMD_LOAD, 0.5);
    command(svc, CSPR_CMD_ABORT, 0);
    cspr_service_last_motion(svc, &id, &outcome, &t);
    CHECK(id == r.id && outcome == CSPR_OUTCOME_ABORTED, "unloaded: %s", cspr_outcome_name(outcome));
    r = command(svc, CSPR_CMD_LOAD, 0.5);
    command(svc, CSPR_CMD_START, 0);
    ticks(svc, 100);
    command(svc, CSPR_CMD_ESTOP, 0);
    cspr_service_last_motion(svc, &id, &outcome, &t);
    CHECK(id == r.id && outcome == CSPR_OUTCOME_ESTOP && fabs(t - svc->sim.t) < 1e-3, "e-stopped: %s at %g s",
          cspr_outcome_name(outcome), t);
    free(svc);
}

typedef struct {
    int64_t n, seen;
    int64_t first_ns, last_ns;
    int order_ok;
} count_ctx;

static int count_tick(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns)
{
    count_ctx *c = ctx;
    c->order_ok &= (k == c->seen) && (k == 0 ? period_ns == 0 && prev_compute_ns == 0 : period_ns > 0);
    const int64_t now = cspr_rt_test_now_ns();
    if (k == 0) c->first_ns = now;
    c->last_ns = now;
    ++c->seen;
    return c->seen >= c->n;
}

/* The one real-time loop: absolute deadlines at the asked rate, the tick function ends it, SCHED_FIFO refused
 * (tests run unprivileged) falls back with a message; the service thread runs on it. */
static void test_rt_loop(void)
{
    cspr_rt_loop loop;
    memset(&loop, 0, sizeof loop);
    count_ctx c = {200, 0, 0, 0, 1};
    const cspr_rt_config bad = {0.0, 0, -1, 0};
    CHECK(cspr_rt_loop_start(&loop, &bad, count_tick, &c) == CSPR_INVALID_INPUT, "rate 0 refused");
    const cspr_rt_config cfg = {1000.0, 10, -1, 0};
    CHECK(cspr_rt_loop_start(&loop, &cfg, count_tick, &c) == CSPR_OK, "start");
    CHECK(cspr_rt_loop_start(&loop, &cfg, count_tick, &c) == CSPR_INVALID_INPUT, "already running");
    cspr_rt_loop_join(&loop);
    const double span_ms = (double)(c.last_ns - c.first_ns) / 1e6;
    CHECK(c.seen == 200 && loop.report.ticks == 200 && c.order_ok, "200 ticks in order (%lld)", (long long)c.seen);
    /* 199 periods of 1 ms on absolute deadlines: never shorter; late ticks are caught up, not accumulated */
    CHECK(span_ms > 198.0 && span_ms < 400.0, "199 periods took %.1f ms", span_ms);
    CHECK(loop.report.fifo_message[0] != '\0' && loop.report.mlock_message[0] != '\0', "report: %s; %s",
          loop.report.fifo_message, loop.report.mlock_message);
    printf("rt loop: 199 periods of 1 ms in %.1f ms, %lld overruns; %s\n", span_ms, (long long)loop.report.overruns,
           loop.report.fifo_message);
    /* the service on the same loop: start, tick, stop */
    cspr_robot_service *svc = make_service();
    CHECK(cspr_service_start(svc) == CSPR_OK, "service start");
    const int64_t t0 = cspr_rt_test_now_ns();
    while (atomic_load(&svc->ticks) < 100 && cspr_rt_test_now_ns() - t0 < 5000000000LL) {
        struct timespec ts = {0, 1000000};
        nanosleep(&ts, NULL);
    }
    cspr_service_stop(svc);
    CHECK(atomic_load(&svc->ticks) >= 100 && !atomic_load(&svc->loop.running), "service ticked %lld times, stopped",
          (long long)atomic_load(&svc->ticks));
    free(svc);
}

/* A wake between ticks: on a 20 Hz loop (50 ms periods), a wake-up from another thread runs the wake function
 * before the next tick (not at it), only when woken, and the deadlines stay where they were. */
typedef struct {
    _Atomic int64_t ticks;
    int64_t tick_ns[16];
    _Atomic int wakes;
    int64_t wake_ns;
} wake_ctx;

static int wake_tick(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns)
{
    (void)period_ns, (void)prev_compute_ns;
    wake_ctx *c = ctx;
    if (k < 16) c->tick_ns[k] = cspr_rt_test_now_ns();
    return atomic_fetch_add(&c->ticks, 1) + 1 >= 12;
}

static void wake_fn(void *ctx)
{
    wake_ctx *c = ctx;
    c->wake_ns = cspr_rt_test_now_ns();
    atomic_fetch_add(&c->wakes, 1);
}

static void test_rt_wake_between_ticks(void)
{
    cspr_rt_loop loop;
    memset(&loop, 0, sizeof loop);
    static wake_ctx c;
    memset(&c, 0, sizeof c);
    cspr_rt_loop_on_wake(&loop, wake_fn);
    const cspr_rt_config cfg = {20.0, 0, -1, 0};
    CHECK(cspr_rt_loop_start(&loop, &cfg, wake_tick, &c) == CSPR_OK, "start");
    while (atomic_load(&c.ticks) < 3) {
        struct timespec ts = {0, 1000000};
        nanosleep(&ts, NULL);
    }
    CHECK(atomic_load(&c.wakes) == 0, "no wake-up, no wake function (%d)", atomic_load(&c.wakes));
    const int64_t sent = cspr_rt_test_now_ns();
    cspr_rt_loop_wake(&loop);
    cspr_rt_loop_join(&loop);
    CHECK(atomic_load(&c.wakes) == 1, "one wake-up, one call (%d)", atomic_load(&c.wakes));
    int64_t next_tick = INT64_MAX;
    for (int k = 0; k < 12; ++k)
        if (c.tick_ns[k] > sent && c.tick_ns[k] < next_tick) next_tick = c.tick_ns[k];
    CHECK(c.wake_ns >= sent && c.wake_ns < next_tick, "the wake function ran %.2f ms after the wake-up, %.2f ms before "
          "the next tick", (double)(c.wake_ns - sent) / 1e6, (double)(next_tick - c.wake_ns) / 1e6);
    /* the wake did not move the schedule: 11 periods of 50 ms from the first tick */
    const double span_ms = (double)(c.tick_ns[11] - c.tick_ns[0]) / 1e6;
    CHECK(span_ms > 549.0 && loop.report.ticks == 12, "12 ticks over %.1f ms", span_ms);
    printf("rt loop wake: handled %.3f ms after the wake-up, %.1f ms before the next tick\n",
           (double)(c.wake_ns - sent) / 1e6, (double)(next_tick - c.wake_ns) / 1e6);
}

/* The non-RT side's wake-up: the sequence moves once per tick that pushed something (telemetry every 10th tick,
 * a reply, an event), not on a quiet tick; a wait on a moved sequence returns at once, a wait on the current one
 * times out; on the running loop a waiter is woken by every telemetry record and sees each one (no poll). */
static void test_wake(void)
{
    cspr_robot_service *svc = make_service();
    uint32_t s0 = cspr_service_wake_seq(svc);
    cspr_service_tick(svc, 0, 0); /* tick 0: a telemetry record */
    uint32_t s1 = cspr_service_wake_seq(svc);
    CHECK(s1 == s0 + 1, "telemetry tick wakes once (%u -> %u)", s0, s1);
    ticks(svc, 9); /* ticks 1..9: nothing pushed */
    CHECK(cspr_service_wake_seq(svc) == s1, "quiet ticks do not wake");
    CHECK(cspr_service_wait(svc, s0, 1000000000LL) == s1, "a moved sequence returns at once");
    const int64_t t0 = cspr_rt_test_now_ns();
    CHECK(cspr_service_wait(svc, s1, 20000000LL) == s1, "no push: times out");
    const double waited_ms = (double)(cspr_rt_test_now_ns() - t0) / 1e6;
    CHECK(waited_ms >= 19.0, "waited %.1f ms of 20", waited_ms);
    command(svc, CSPR_CMD_ESTOP, 0.0); /* tick 10: telemetry, a reply and a mode event in one tick */
    CHECK(cspr_service_wake_seq(svc) == s1 + 1, "one wake-up per tick, whatever it pushed");
    drain_events(svc, CSPR_EVENT_MODE);
    drain_telemetry(svc);
    free(svc);

    svc = make_service();
    CHECK(cspr_service_start(svc) == CSPR_OK, "service start");
    int records = 0, wakes = 0, ordered = 1;
    int64_t last_tick = -1;
    uint32_t seen = cspr_service_wake_seq(svc);
    while (records < 50) {
        const uint32_t now = cspr_service_wait(svc, seen, 2000000000LL);
        if (now == seen) break; /* 2 s without a record: the loop is not waking us */
        seen = now;
        ++wakes;
        cspr_telemetry t;
        while (cspr_service_poll_telemetry(svc, &t)) {
            ordered &= t.tick > last_tick && t.wall_time > 1e9;
            last_tick = t.tick;
            ++records;
        }
    }
    cspr_service_stop(svc);
    CHECK(records >= 50 && ordered, "woken for %d records in order (%d wake-ups)", records, wakes);
    const int64_t t1 = cspr_rt_test_now_ns();
    CHECK(cspr_service_wait(svc, cspr_service_wake_seq(svc), 1000000LL) == cspr_service_wake_seq(svc), "stopped");
    CHECK(cspr_rt_test_now_ns() - t1 < 1000000000LL, "a timed wait on a stopped service returns");
    free(svc);
}

int main(void)
{
    test_wake();
    test_rt_loop();
    test_rt_wake_between_ticks();
    test_last_motion();
    test_names();
    test_ring();
    test_transition_table();
    test_lifecycle();
    return test_summary();
}
