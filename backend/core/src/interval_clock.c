/* The controller's interval clock: calibration of the time-stamp counter. See interval_clock.h. */
#include "interval_clock.h"

#include <pthread.h>
#include <stdio.h>
#include <string.h>

_Atomic double cspr_interval_ns_per_tick = 0.0;

#if CSPR_INTERVAL_TSC
static int kernel_keeps_time_with_tsc(void)
{
    FILE *f = fopen("/sys/devices/system/clocksource/clocksource0/current_clocksource", "r");
    if (!f) return 0;
    char name[32] = {0};
    const int ok = fgets(name, sizeof name, f) != NULL;
    fclose(f);
    return ok && strncmp(name, "tsc", 3) == 0 && (name[3] == '\n' || name[3] == '\0');
}
#endif

static void calibrate(void)
{
#if CSPR_INTERVAL_TSC
    if (!kernel_keeps_time_with_tsc()) return;
    const int64_t t0 = cspr_monotonic_ns();
    const uint64_t c0 = __rdtsc();
    int64_t t1 = t0;
    while (t1 - t0 < 2000000) t1 = cspr_monotonic_ns(); /* 2 ms */
    const uint64_t c1 = __rdtsc();
    const double f = (double)(t1 - t0) / (double)(c1 - c0);
    /* a counter between 100 MHz and 20 GHz, or none at all */
    if (c1 > c0 && f > 0.05 && f < 10.0) atomic_store(&cspr_interval_ns_per_tick, f);
#endif
}

void cspr_interval_clock_init(void)
{
    /* once per process; a concurrent caller waits for the first one, so no tick ever mixes the two kinds of stamp */
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, calibrate);
}
