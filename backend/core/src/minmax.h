/* Private: inline min / max of finite doubles (fmin / fmax are library calls unless NaN rules are relaxed). */
#ifndef CSPR_MINMAX_H
#define CSPR_MINMAX_H

static inline double cspr_dmin(double a, double b) { return a < b ? a : b; }
static inline double cspr_dmax(double a, double b) { return a > b ? a : b; }

#endif
