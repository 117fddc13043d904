/* Real-time loop thread on absolute deadlines. See cspr/rt_loop.h. */
#define _GNU_SOURCE
#include "cspr/rt_loop.h"

#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

typedef struct {
    cspr_sim *sim;
    cspr_rt_config cfg;
    int64_t n;
    int log_every;
    double *log;
    int64_t log_capacity;
    int64_t *period_ns, *compute_ns;
    cspr_rt_report *rep;
} loop_args;

static int64_t ts_ns(const struct timespec *t) { return (int64_t)t->tv_sec * 1000000000LL + t->tv_nsec; }

static void ts_add(struct timespec *t, int64_t ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) {
        t->tv_nsec -= 1000000000L;
        ++t->tv_sec;
    }
}

static void *loop_main(void *p)
{
    loop_args *a = p;
    const int64_t period = (int64_t)(1e9 / a->cfg.rate_hz + 0.5);
    cspr_sim_sample smp;
    struct timespec next, now, done;
    clock_gettime(CLOCK_MONOTONIC, &next);
    int64_t prev_start = 0;
    for (int64_t k = 0; k < a->n; ++k) {
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        const int64_t start = ts_ns(&now);
        a->period_ns[k] = k ? start - prev_start : 0;
        prev_start = start;
        /* read -> step -> write: in simulation, the plant is read and written inside cspr_sim_step */
        cspr_sim_step(a->sim, &smp);
        if (a->log && (k % a->log_every) == 0 && a->rep->logged < a->log_capacity) {
            memcpy(a->log + a->rep->logged * CSPR_SIM_SAMPLE_DOUBLES, &smp, sizeof smp);
            ++a->rep->logged;
        }
        clock_gettime(CLOCK_MONOTONIC, &done);
        a->compute_ns[k] = ts_ns(&done) - start;
        ts_add(&next, period);
        if (ts_ns(&done) > ts_ns(&next)) ++a->rep->overruns;
        ++a->rep->ticks;
    }
    return NULL;
}

cspr_status cspr_rt_run_sim(cspr_sim *sim, const cspr_rt_config *cfg, int64_t n, int log_every, double *log,
                            int64_t log_capacity, int64_t *period_ns, int64_t *compute_ns, cspr_rt_report *rep)
{
    if (!sim || !cfg || !rep || !period_ns || !compute_ns || n < 1 || log_every < 1 || !(cfg->rate_hz > 0.0) ||
        cfg->rate_hz > 100000.0 || cfg->fifo_priority < 0 || cfg->fifo_priority > 99)
        return CSPR_INVALID_INPUT;
    memset(rep, 0, sizeof *rep);
    /* memory locking (before the loop starts, never inside it) */
    if (cfg->lock_memory) {
        if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
            rep->mlock_ok = 1;
            snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall: locked");
        } else {
            snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall refused: %s", strerror(errno));
        }
    } else {
        snprintf(rep->mlock_message, sizeof rep->mlock_message, "mlockall: not requested");
    }
    pthread_attr_t attr;
    pthread_attr_init(&attr);
    int use_fifo = 0;
    if (cfg->fifo_priority > 0) {
        struct sched_param sp = {.sched_priority = cfg->fifo_priority};
        pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
        pthread_attr_setschedpolicy(&attr, SCHED_FIFO);
        pthread_attr_setschedparam(&attr, &sp);
        use_fifo = 1;
    }
    if (cfg->cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cfg->cpu, &set);
        const int e = pthread_attr_setaffinity_np(&attr, sizeof set, &set);
        rep->affinity_ok = (e == 0);
        snprintf(rep->affinity_message, sizeof rep->affinity_message, e == 0 ? "pinned to CPU %d" : "affinity refused",
                 cfg->cpu);
    } else {
        snprintf(rep->affinity_message, sizeof rep->affinity_message, "affinity: not requested");
    }
    loop_args a = {sim, *cfg, n, log_every, log, log_capacity, period_ns, compute_ns, rep};
    pthread_t th;
    int e = pthread_create(&th, &attr, loop_main, &a);
    if (e != 0 && use_fifo) {
        /* SCHED_FIFO needs CAP_SYS_NICE / an rtprio limit: run with normal scheduling and say so */
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "SCHED_FIFO %d refused (%s): normal scheduling",
                 cfg->fifo_priority, strerror(e));
        pthread_attr_setinheritsched(&attr, PTHREAD_INHERIT_SCHED);
        e = pthread_create(&th, &attr, loop_main, &a);
    } else if (use_fifo) {
        rep->fifo_ok = 1;
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "SCHED_FIFO priority %d", cfg->fifo_priority);
    } else {
        snprintf(rep->fifo_message, sizeof rep->fifo_message, "normal scheduling (SCHED_FIFO not requested)");
    }
    pthread_attr_destroy(&attr);
    if (e != 0) return CSPR_INVALID_INPUT;
    pthread_join(th, NULL);
    if (rep->mlock_ok) munlockall();
    return CSPR_OK;
}
