/* The real-time loop on absolute deadlines, and the simulation run on it. See cspr/rt_loop.h. */
#define _GNU_SOURCE
#include "cspr/rt_loop.h"

#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

static int64_t ts_ns(const struct timespec *t) { return (int64_t)t->tv_sec * 1000000000LL + t->tv_nsec; }

static void ts_add(struct timespec *t, int64_t ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) {
        t->tv_nsec -= 1000000000L;
        ++t->tv_sec;
    }
}

/* Sleep until the absolute CLOCK_MONOTONIC deadline `next`; with a wake function, wait on the wake word instead
 * (FUTEX_WAIT_BITSET takes an absolute CLOCK_MONOTONIC timeout: the same deadline, the same hrtimer as
 * clock_nanosleep) and run the wake function each time another thread bumps the word before the deadline. The
 * sleeping flag and the word are seq_cst on both sides, as in robot_service.c: either the waker sees the loop
 * asleep (and makes the FUTEX_WAKE), or the loop sees the new word (and does not sleep). */
static void sleep_until(cspr_rt_loop *L, const struct timespec *next, uint32_t *seen_io)
{
    if (!L->wake_fn) {
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, next, NULL);
        return;
    }
    const int64_t deadline = ts_ns(next);
    for (;;) {
        /* a wake during the tick that just ran (after it took its commands) is handled now, not a period later */
        const uint32_t seen = atomic_load(&L->wake_word);
        if (seen != *seen_io) {
            *seen_io = seen;
            L->wake_fn(L->ctx);
            atomic_fetch_add_explicit(&L->wakes, 1, memory_order_relaxed);
            continue;
        }
        atomic_store(&L->sleeping, 1u);
        if (atomic_load(&L->wake_word) == seen)
            syscall(SYS_futex, (uint32_t *)&L->wake_word, FUTEX_WAIT_BITSET_PRIVATE, seen, next, NULL,
                    FUTEX_BITSET_MATCH_ANY); /* 0 woken, -1 ETIMEDOUT / EAGAIN (moved) / EINTR */
        atomic_store(&L->sleeping, 0u);
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (ts_ns(&now) >= deadline || atomic_load_explicit(&L->stop_flag, memory_order_acquire)) return;
    }
}

void cspr_rt_loop_on_wake(cspr_rt_loop *L, cspr_rt_wake_fn fn) { L->wake_fn = fn; }

void cspr_rt_loop_wake(cspr_rt_loop *L)
{
    atomic_fetch_add(&L->wake_word, 1u);
    if (atomic_load(&L->sleeping))
        syscall(SYS_futex, (uint32_t *)&L->wake_word, FUTEX_WAKE_PRIVATE, INT_MAX, NULL, NULL, 0);
}

static void *loop_main(void *p)
{
    cspr_rt_loop *L = p;
    const int64_t period = (int64_t)(1e9 / L->cfg.rate_hz + 0.5);
    struct timespec next, now, done;
    clock_gettime(CLOCK_MONOTONIC, &next);
    int64_t prev_start = 0, last_compute = 0;
    uint32_t wake_seen = atomic_load(&L->wake_word);
    for (int64_t k = 0; !atomic_load_explicit(&L->stop_flag, memory_order_acquire); ++k) {
        sleep_until(L, &next, &wake_seen);
        clock_gettime(CLOCK_MONOTONIC, &now);
        const int64_t start = ts_ns(&now);
        const int end = L->fn(L->ctx, k, k ? start - prev_start : 0, last_compute);
        prev_start = start;
        clock_gettime(CLOCK_MONOTONIC, &done);
        last_compute = ts_ns(&done) - start;
        atomic_store_explicit(&L->last_compute_ns, last_compute, memory_order_relaxed);
        ts_add(&next, period);
        const int64_t late = ts_ns(&done) - ts_ns(&next);
        if (late > 0) {
            /* overrun: the deadlines already missed are skipped (counted), not run back to back: a burst of
             * catch-up ticks would feed the drives commands computed for instants that are gone */
            const int64_t missed = late / period + 1;
            ts_add(&next, missed * period);
            atomic_fetch_add_explicit(&L->overruns, 1, memory_order_relaxed);
            atomic_fetch_add_explicit(&L->skipped, missed, memory_order_relaxed);
        }
        atomic_fetch_add_explicit(&L->ticks, 1, memory_order_relaxed);
        if (end) break;
    }
    return NULL;
}

cspr_status cspr_rt_loop_start(cspr_rt_loop *L, const cspr_rt_config *cfg, cspr_rt_tick_fn fn, void *ctx)
{
    if (!L || !cfg || !fn || !(cfg->rate_hz > 0.0) || cfg->rate_hz > 100000.0 || cfg->fifo_priority < 0 ||
        cfg->fifo_priority > 99)
        return CSPR_INVALID_INPUT;
    if (atomic_load(&L->running)) return CSPR_INVALID_INPUT;
    L->cfg = *cfg;
    L->fn = fn;
    L->ctx = ctx;
    atomic_store(&L->stop_flag, 0);
    atomic_store(&L->ticks, 0);
    atomic_store(&L->overruns, 0);
    atomic_store(&L->skipped, 0);
    atomic_store(&L->last_compute_ns, 0);
    atomic_store(&L->sleeping, 0u);
    atomic_store(&L->wakes, 0);
    cspr_rt_report *rep = &L->report;
    memset(rep, 0, sizeof *rep);
    /* memory locking: before the loop starts, never inside it */
    if (cfg->lock_memory) {
        rep->mlock_ok = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
        if (rep->mlock_ok)
            snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall: locked");
        else
            snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall refused: %s", strerror(errno));
    } else {
        snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall: not requested");
    }
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    if (cfg->fifo_priority > 0) {
        struct sched_param sp = {.sched_priority = cfg->fifo_priority};
        pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
        pthread_attr_setschedpolicy(&attr, SCHED_FIFO);
        pthread_attr_setschedparam(&attr, &sp);
    }
    if (cfg->cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cfg->cpu, &set);
        rep->affinity_ok = pthread_attr_setaffinity_np(&attr, sizeof set, &set) == 0;
        snprintf(rep->affinity_message, sizeof rep->affinity_message,
                 rep->affinity_ok ? "pinned to CPU %d" : "affinity refused (CPU %d)", cfg->cpu);
    } else {
        snprintf(rep->affinity_message, sizeof rep->affinity_message, "affinity: not requested");
    }
    int e = pthread_create(&L->thread, &attr, loop_main, L);
    if (e != 0 && cfg->fifo_priority > 0) {
        /* SCHED_FIFO needs CAP_SYS_NICE / an rtprio limit: run with normal scheduling and say so */
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "SCHED_FIFO %d refused (%s): normal scheduling",
                 cfg->fifo_priority, strerror(e));
        pthread_attr_setinheritsched(&attr, PTHREAD_INHERIT_SCHED);
        e = pthread_create(&L->thread, &attr, loop_main, L);
    } else if (cfg->fifo_priority > 0) {
        rep->fifo_ok = 1;
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "SCHED_FIFO priority %d", cfg->fifo_priority);
    } else {
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "normal scheduling (SCHED_FIFO not requested)");
    }
    pthread_attr_destroy(&attr);
    if (e != 0) {
        if (rep->mlock_ok) munlockall();
        return CSPR_INVALID_INPUT;
    }
    atomic_store(&L->running, 1);
    return CSPR_OK;
}

void cspr_rt_loop_join(cspr_rt_loop *L)
{
    if (!atomic_load(&L->running)) return;
    pthread_join(L->thread, NULL);
    atomic_store(&L->running, 0);
    L->report.ticks = atomic_load(&L->ticks);
    L->report.overruns = atomic_load(&L->overruns);
    L->report.skipped = atomic_load(&L->skipped);
    if (L->report.mlock_ok) munlockall();
}

void cspr_rt_loop_stop(cspr_rt_loop *L)
{
    if (!atomic_load(&L->running)) return;
    atomic_store_explicit(&L->stop_flag, 1, memory_order_release);
    cspr_rt_loop_join(L);
}

/* --- the simulation on the loop (`cspr simulate --realtime`) ------------------------------------------------- */

typedef struct {
    cspr_sim *sim;
    int64_t n;
    int log_every;
    double *log;
    int64_t log_capacity, logged;
    int64_t *period_ns, *compute_ns, *ctrl_ns;
    cspr_sim_sample smp;
} sim_run;

static int sim_tick(void *ctx, int64_t k, int64_t period_ns, int64_t prev_compute_ns)
{
    sim_run *a = ctx;
    a->period_ns[k] = period_ns;
    if (k > 0) a->compute_ns[k - 1] = prev_compute_ns;
    /* read -> step -> write: the drive I/O calls inside cspr_sim_step; the sample (1.2 kB cleared and filled) only
     * on the ticks that log it */
    const int want = a->log && (k % a->log_every) == 0 && a->logged < a->log_capacity;
    cspr_sim_step(a->sim, want ? &a->smp : NULL);
    if (a->ctrl_ns) a->ctrl_ns[k] = a->sim->last_ctrl_ns; /* the controller's own time, measured inside the tick */
    if (want) {
        memcpy(a->log + a->logged * CSPR_SIM_SAMPLE_DOUBLES, &a->smp, sizeof a->smp);
        ++a->logged;
    }
    return k + 1 >= a->n;
}

cspr_status cspr_rt_run_sim(cspr_sim *sim, const cspr_rt_config *cfg, int64_t n, int log_every, double *log,
                            int64_t log_capacity, int64_t *period_ns, int64_t *compute_ns, int64_t *ctrl_ns,
                            cspr_rt_report *rep)
{
    if (!sim || !cfg || !rep || !period_ns || !compute_ns || n < 1 || log_every < 1) return CSPR_INVALID_INPUT;
    sim_run a;
    memset(&a, 0, sizeof a);
    a.sim = sim;
    a.n = n;
    a.log_every = log_every;
    a.log = log;
    a.log_capacity = log_capacity;
    a.period_ns = period_ns;
    a.compute_ns = compute_ns;
    a.ctrl_ns = ctrl_ns;
    cspr_rt_loop loop;
    memset(&loop, 0, sizeof loop);
    const cspr_status st = cspr_rt_loop_start(&loop, cfg, sim_tick, &a);
    if (st != CSPR_OK) {
        memset(rep, 0, sizeof *rep);
        return st;
    }
    cspr_rt_loop_join(&loop);
    compute_ns[n - 1] = atomic_load(&loop.last_compute_ns);
    *rep = loop.report;
    rep->logged = a.logged;
    return CSPR_OK;
}
