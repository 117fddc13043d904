/* Private: two doubles a vector (GCC / Clang vector extensions: SSE2 on x86-64, NEON on aarch64, plain code
 * elsewhere), for loops over the cables two at a time. Each lane does the IEEE operations the scalar code would, in
 * the same order: the results are bit-identical to it. */
#ifndef CSPR_SIMD_V2_H
#define CSPR_SIMD_V2_H

#include <math.h>
#include <string.h>

typedef double cspr_v2 __attribute__((vector_size(16)));

static inline cspr_v2 v2_load(const double *p)
{
    cspr_v2 v;
    memcpy(&v, p, sizeof v); /* unaligned-safe; compiles to one load */
    return v;
}

static inline void v2_store(double *p, cspr_v2 v) { memcpy(p, &v, sizeof v); }

static inline cspr_v2 v2_splat(double s) { return (cspr_v2){s, s}; }

static inline cspr_v2 v2_sqrt(cspr_v2 x) { return (cspr_v2){sqrt(x[0]), sqrt(x[1])}; }

/* A comparison of two cspr_v2 gives this: all ones (true) or zero per lane. */
typedef long long cspr_v2_mask __attribute__((vector_size(16)));

/* mask ? a : b, lane by lane */
static inline cspr_v2 v2_select(cspr_v2_mask mask, cspr_v2 a, cspr_v2 b)
{
    return (cspr_v2)((mask & (cspr_v2_mask)a) | (~mask & (cspr_v2_mask)b));
}

#endif
