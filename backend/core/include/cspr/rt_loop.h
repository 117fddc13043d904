/* Real-time loop: a thread that ticks at a fixed rate on absolute deadlines (clock_nanosleep, CLOCK_MONOTONIC):
 * read -> step -> write -> sleep, nothing else (no allocation, no I/O inside the loop). Optional SCHED_FIFO,
 * mlockall and CPU affinity where the system permits; the report says what was granted and why not. */
#ifndef CSPR_RT_LOOP_H
#define CSPR_RT_LOOP_H

#include <stdint.h>

#include "cspr/sim.h"

typedef struct {
    double rate_hz;      /* loop rate [Hz] (2000 default) */
    int fifo_priority;   /* SCHED_FIFO priority 1..99; 0 = normal scheduling */
    int cpu;             /* pin to this CPU; -1 = no affinity */
    int lock_memory;     /* 1: mlockall(MCL_CURRENT | MCL_FUTURE) */
} cspr_rt_config;

typedef struct {
    int64_t ticks;       /* ticks run */
    int64_t overruns;    /* ticks that finished after the next deadline */
    int64_t logged;      /* samples written */
    int fifo_ok, mlock_ok, affinity_ok;
    char fifo_message[96], mlock_message[96], affinity_message[96];
} cspr_rt_report;

/* Run the simulation for n ticks in a real-time thread (blocking until done). period_ns[k]: time between the
 * starts of ticks k-1 and k [ns] (0 for k = 0); compute_ns[k]: time spent in tick k [ns]. Samples every
 * log_every ticks into log (log_capacity rows). */
cspr_status cspr_rt_run_sim(cspr_sim *sim, const cspr_rt_config *cfg, int64_t n, int log_every, double *log,
                            int64_t log_capacity, int64_t *period_ns, int64_t *compute_ns, cspr_rt_report *report);

#endif
