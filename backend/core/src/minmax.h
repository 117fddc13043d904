/* Private: inline min / max of finite doubles (fmin / fmax are library calls unless NaN rules are relaxed). */
#ifndef CSPR_MINMAX_H
#define CSPR_MINMAX_H

static inline double cspr_dmin(double a, double b) { return a < b ? a : b; }
static inline double cspr_dmax(double a, double b) { return a > b ? a : b; }

/* Move `current` towards `target` by at most `step` >= 0 (the mass ramps of the simulation). */
static inline double cspr_ramp_toward(double current, double target, double step)
{
    const double d = target - current;
    if ((d < 0.0 ? -d : d) <= step) return target;
    return current + (target > current ? step : -step);
}

#endif
