/* The real-time loop, the one used by `cspr simulate --realtime` (cspr_rt_run_sim) and by the control service
 * thread (cspr/robot_service.h): a thread that calls a tick function at a fixed rate on absolute deadlines
 * (clock_nanosleep TIMER_ABSTIME on CLOCK_MONOTONIC, so a late tick does not shift the ones after it; a tick that
 * ends past the next deadline is an overrun, and the deadlines it missed are skipped and counted, never run back to
 * back):
 * read -> step -> write inside the tick function, nothing else in the loop (no allocation, no I/O).
 *
 * Start-up, before the first tick and never inside the loop: mlockall(MCL_CURRENT | MCL_FUTURE) if asked, CPU
 * affinity if asked, SCHED_FIFO at the asked priority; where the system refuses (no CAP_SYS_NICE / rtprio limit, a
 * CPU that does not exist, RLIMIT_MEMLOCK), the loop still runs with what was granted and the report says what and
 * why ("SCHED_FIFO 80 refused (Operation not permitted): normal scheduling"). */
#ifndef CSPR_RT_LOOP_H
#define CSPR_RT_LOOP_H

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

#include "cspr/sim.h"

typedef struct {
    double rate_hz;      /* loop rate [Hz] (2000 default), in (0, 100000] */
    int fifo_priority;   /* SCHED_FIFO priority 1..99; 0 = normal scheduling */
    int cpu;             /* pin to this CPU; -1 = no affinity */
    int lock_memory;     /* 1: mlockall(MCL_CURRENT | MCL_FUTURE) */
} cspr_rt_config;

typedef struct {
    int64_t ticks;       /* ticks run */
    int64_t overruns;    /* ticks that finished after the next deadline */
    int64_t skipped;     /* deadlines skipped after overruns (periods in which no tick started) */
    int64_t logged;      /* samples written (cspr_rt_run_sim) */
    int fifo_ok, mlock_ok, affinity_ok;
    char fifo_message[96], mlock_message[96], affinity_message[96];
} cspr_rt_report;

/* One tick: k counts from 0; period_ns is the time between the starts of ticks k-1 and k [ns] (0 for k = 0);
 * prev_compute_ns the time tick k-1 took [ns] (0 for k = 0). Return 0 to go on, non-zero to end the loop after it.
 * Runs in the real-time thread: no allocation, no locks, no I/O. */
typedef int (*cspr_rt_tick_fn)(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns);

/* Called in the real-time thread when another thread wakes the loop between two ticks (cspr_rt_loop_wake): for
 * work that should not wait for the next deadline (commands, an e-stop). The same rules as a tick; it does not
 * move the deadlines: the next tick still starts at its own. */
typedef void (*cspr_rt_wake_fn)(void *ctx);

typedef struct {
    cspr_rt_config cfg;
    cspr_rt_tick_fn fn;
    void *ctx;
    cspr_rt_wake_fn wake_fn;      /* NULL: the loop sleeps through to its deadlines (cspr_rt_loop_on_wake) */
    _Atomic uint32_t wake_word;   /* bumped by cspr_rt_loop_wake; the loop sleeps on it (futex) */
    _Atomic uint32_t sleeping;    /* 1 while the loop thread waits between ticks */
    _Atomic int64_t wakes;        /* wake-ups handled between ticks */
    pthread_t thread;
    _Atomic int stop_flag;        /* set by cspr_rt_loop_stop */
    _Atomic int running;          /* 1 between a successful start and stop / join */
    _Atomic int64_t ticks, overruns, skipped;
    _Atomic int64_t last_compute_ns; /* duration of the last tick [ns] */
    cspr_rt_report report;        /* written by start (messages) and at the end (ticks, overruns) */
} cspr_rt_loop;

/* Check cfg, lock memory / set affinity and priority as asked (with fallback), start the thread.
 * CSPR_INVALID_INPUT for a bad config, a NULL fn, a loop already running, or a thread that cannot be created. */
cspr_status cspr_rt_loop_start(cspr_rt_loop *loop, const cspr_rt_config *cfg, cspr_rt_tick_fn fn, void *ctx);

/* Before cspr_rt_loop_start: call fn(ctx) in the loop thread whenever cspr_rt_loop_wake is called while the loop
 * waits for its next deadline (NULL: never; the default after zero-initialisation). */
void cspr_rt_loop_on_wake(cspr_rt_loop *loop, cspr_rt_wake_fn fn);

/* From any thread: wake the loop if it waits between ticks, so that its wake function runs now rather than at the
 * next tick. One atomic increment, and one FUTEX_WAKE syscall only when the loop sleeps. Never blocks. */
void cspr_rt_loop_wake(cspr_rt_loop *loop);

/* Ask the loop to end after the current tick and join it (no-op if not running). */
void cspr_rt_loop_stop(cspr_rt_loop *loop);

/* Wait for the tick function to end the loop, and join it (no-op if not running). */
void cspr_rt_loop_join(cspr_rt_loop *loop);

/* Run the simulation for n ticks in the real-time loop (blocking until done). period_ns[k]: time between the
 * starts of ticks k-1 and k [ns] (0 for k = 0); compute_ns[k]: the whole of tick k [ns] (drive read, controller,
 * supervisor, drive write -- the simulated plant's step --, logging); ctrl_ns[k] (may be NULL): the controller's own
 * part of it, the controller's clock (cspr_controller_output.compute_ns). Samples every log_every ticks into log
 * (log_capacity rows); the sample is only built on those ticks. */
cspr_status cspr_rt_run_sim(cspr_sim *sim, const cspr_rt_config *cfg, int64_t n, int log_every, double *log,
                            int64_t log_capacity, int64_t *period_ns, int64_t *compute_ns, int64_t *ctrl_ns,
                            cspr_rt_report *report);

#endif
