/* Private: an interval clock for timing the controller's tick from inside it. Two clock_gettime(CLOCK_MONOTONIC)
 * reads cost ~46 ns a tick on the development VM (vDSO, ~4 % of a simulated tick); two reads of the x86 time-stamp
 * counter ~20 ns. The counter is used only where the kernel itself keeps time with it (clocksource "tsc": a
 * constant, synchronised counter), scaled by a factor measured once against CLOCK_MONOTONIC at
 * cspr_interval_clock_init (outside any tick: it spins 2 ms once per process); elsewhere (another clocksource,
 * another architecture, a calibration that makes no sense) it is CLOCK_MONOTONIC itself. */
#ifndef CSPR_INTERVAL_CLOCK_H
#define CSPR_INTERVAL_CLOCK_H

#include <stdatomic.h>
#include <stdint.h>

#include "monotonic_clock.h"

#if defined(__x86_64__)
#include <x86intrin.h>
#define CSPR_INTERVAL_TSC 1
#else
#define CSPR_INTERVAL_TSC 0
#endif

/* ns per counter tick; 0: the counter is not used (the stamps are CLOCK_MONOTONIC ns). Set once by init. */
extern _Atomic double cspr_interval_ns_per_tick;

static inline double cspr_interval_factor(void)
{
    return atomic_load_explicit(&cspr_interval_ns_per_tick, memory_order_relaxed);
}

/* Measure the counter against CLOCK_MONOTONIC if not done yet (idempotent; outside real-time code). */
void cspr_interval_clock_init(void);

/* A stamp: counter ticks, or ns. */
static inline int64_t cspr_interval_stamp(void)
{
#if CSPR_INTERVAL_TSC
    if (cspr_interval_factor() > 0.0) return (int64_t)__rdtsc();
#endif
    return cspr_monotonic_ns();
}

/* The time between two stamps [ns]. */
static inline int64_t cspr_interval_ns(int64_t from, int64_t to)
{
#if CSPR_INTERVAL_TSC
    const double f = cspr_interval_factor();
    if (f > 0.0) return (int64_t)((double)(to - from) * f + 0.5);
#endif
    return to - from;
}

#endif
