/* Private: 3-vector and 3 x 3 (row-major) helpers, inline. */
#ifndef CSPR_VEC3_H
#define CSPR_VEC3_H

#include <math.h>

static inline void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

static inline double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline double norm3(const double a[3]) { return sqrt(dot3(a, a)); }

static inline void mat3_vec(const double M[9], const double v[3], double out[3])
{
    out[0] = M[0] * v[0] + M[1] * v[1] + M[2] * v[2];
    out[1] = M[3] * v[0] + M[4] * v[1] + M[5] * v[2];
    out[2] = M[6] * v[0] + M[7] * v[1] + M[8] * v[2];
}

static inline void mat3_tvec(const double M[9], const double v[3], double out[3])
{
    out[0] = M[0] * v[0] + M[3] * v[1] + M[6] * v[2];
    out[1] = M[1] * v[0] + M[4] * v[1] + M[7] * v[2];
    out[2] = M[2] * v[0] + M[5] * v[1] + M[8] * v[2];
}

/* Solve the symmetric positive definite 3 x 3 system A x = b (Cholesky). Returns 0 if A is not SPD. */
static inline int spd3_solve(const double A[9], const double b[3], double x[3])
{
    const double l00 = sqrt(A[0]);
    if (!(l00 > 0.0)) return 0;
    const double l10 = A[3] / l00, l20 = A[6] / l00;
    const double d1 = A[4] - l10 * l10;
    if (!(d1 > 0.0)) return 0;
    const double l11 = sqrt(d1), l21 = (A[7] - l20 * l10) / l11;
    const double d2 = A[8] - l20 * l20 - l21 * l21;
    if (!(d2 > 0.0)) return 0;
    const double l22 = sqrt(d2);
    const double y0 = b[0] / l00, y1 = (b[1] - l10 * y0) / l11, y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    x[2] = y2 / l22;
    x[1] = (y1 - l21 * x[2]) / l11;
    x[0] = (y0 - l10 * x[1] - l20 * x[2]) / l00;
    return 1;
}

#endif
