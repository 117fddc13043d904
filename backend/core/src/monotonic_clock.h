/* Private: monotonic time in [ns] (clock_gettime(CLOCK_MONOTONIC) is served by the vDSO on Linux: no syscall). */
#ifndef CSPR_MONOTONIC_CLOCK_H
#define CSPR_MONOTONIC_CLOCK_H

#include <stdint.h>
#include <time.h>

static inline int64_t cspr_monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + (int64_t)ts.tv_nsec;
}

#endif
