/* Job path check with dynamics (see cspr/path_check.h). */
#include "cspr/path_check.h"

#include <math.h>
#include <string.h>

#include "cspr/dynamics.h"
#include "cspr/kinematics.h"
#include "cspr/tension_distribution.h"
#include "monotonic_clock.h"

/* peak of ds/dtau of the quintic s = 10 tau^3 - 15 tau^4 + 6 tau^5 (at tau = 1/2) */
#define QUINTIC_PEAK_RATE 1.875

static int config_ok(const cspr_path_check_config *cfg)
{
    if (!cfg) return 0;
    for (int k = 0; k < 6; ++k)
        if (!isfinite(cfg->pose_min[k]) || !isfinite(cfg->pose_max[k]) || cfg->pose_min[k] > cfg->pose_max[k]) return 0;
    return isfinite(cfg->length_min) && isfinite(cfg->length_max) && cfg->length_min <= cfg->length_max &&
           isfinite(cfg->step_m) && cfg->step_m > 0.0 && isfinite(cfg->step_rad) && cfg->step_rad > 0.0 &&
           cfg->min_samples >= 2 && cfg->min_samples <= CSPR_PATH_MAX_SEGMENT_SAMPLES - 2;
}

/* Evenly spaced instants N (the samples are N + 2 with the acceleration peaks); 1 for a zero-length segment. */
static int even_instants(const double start[6], const double end[6], const cspr_path_check_config *cfg)
{
    double dp2 = 0.0, da = 0.0;
    for (int k = 0; k < 3; ++k) {
        const double d = end[k] - start[k];
        dp2 += d * d;
    }
    for (int k = 3; k < 6; ++k) da = fmax(da, fabs(end[k] - start[k]));
    const double spans = fmax(sqrt(dp2) / cfg->step_m, da / cfg->step_rad);
    if (!isfinite(spans)) return 0;
    if (spans == 0.0) return 1;
    const double n = ceil(QUINTIC_PEAK_RATE * spans) + 1.0;
    if (n > (double)(CSPR_PATH_MAX_SEGMENT_SAMPLES - 2)) return 0;
    return n < cfg->min_samples ? cfg->min_samples : (int)n;
}

int cspr_path_segment_samples(const double start[6], const double end[6], const cspr_path_check_config *cfg)
{
    if (!start || !end || !config_ok(cfg)) return 0;
    for (int k = 0; k < 6; ++k)
        if (!isfinite(start[k]) || !isfinite(end[k])) return 0;
    const int n = even_instants(start, end, cfg);
    return n <= 1 ? n : n + 2;
}

/* smallest margin min(t - t_min, t_max - t) and its cable */
static double weakest(const double *t, const double *lo, const double *hi, int m, int *cable)
{
    double best = INFINITY;
    *cable = -1;
    for (int i = 0; i < m; ++i) {
        const double g = fmin(t[i] - lo[i], hi[i] - t[i]);
        if (g < best) {
            best = g;
            *cable = i;
        }
    }
    return best;
}

static void check_sample(const cspr_robot_model *md, const cspr_path_check_config *cfg, const double x[6],
                         const double xd[6], const double xdd[6], cspr_td_warm_start *ws_static,
                         cspr_td_warm_start *ws_dyn, const cspr_path_samples *out, int j)
{
    const int m = md->m;
    out->kind[j] = CSPR_PATH_OK;
    out->index[j] = -1;
    out->value[j] = 0.0;
    out->static_status[j] = out->dyn_status[j] = -1;
    out->static_weakest[j] = out->dyn_weakest[j] = -1;
    out->static_margin[j] = out->dyn_margin[j] = 0.0;
    memset(out->t_static + (long)j * m, 0, sizeof(double) * (size_t)m);
    memset(out->t_dyn + (long)j * m, 0, sizeof(double) * (size_t)m);
    double *f = out->wrench + 6L * j;
    if (cspr_inverse_dynamics(md, x, xd, xdd, f) != CSPR_OK) memset(f, 0, 6 * sizeof(double));
    for (int k = 0; k < 6; ++k) {
        if (x[k] < cfg->pose_min[k] || x[k] > cfg->pose_max[k]) {
            out->kind[j] = CSPR_PATH_POSE_LIMIT;
            out->index[j] = k;
            out->value[j] = x[k];
            return;
        }
    }
    double W[6 * CSPR_MAX_CABLES], L[CSPR_MAX_CABLES];
    const cspr_status kst = cspr_wrench_matrix(&md->a[0][0], &md->b[0][0], m, x, W, L);
    if (kst != CSPR_OK) {
        out->kind[j] = CSPR_PATH_KINEMATICS;
        out->value[j] = (double)kst;
        return;
    }
    for (int i = 0; i < m; ++i) {
        if (L[i] < cfg->length_min || L[i] > cfg->length_max) {
            out->kind[j] = CSPR_PATH_CABLE_LENGTH;
            out->index[j] = i;
            out->value[j] = L[i];
            return;
        }
    }
    double fs[6];
    cspr_static_wrench(md->mass, md->com, x, md->gravity, fs);
    cspr_td_result r;
    cspr_status st = cspr_td_solve(W, fs, md->t_min, md->t_max, m, CSPR_TD_CENTROID, ws_static, &r);
    out->static_status[j] = (int)st;
    if (!cspr_status_is_success(st)) {
        out->kind[j] = CSPR_PATH_STATIC_TENSIONS;
        return;
    }
    memcpy(out->t_static + (long)j * m, r.tensions, sizeof(double) * (size_t)m);
    out->static_margin[j] = weakest(r.tensions, md->t_min, md->t_max, m, &out->static_weakest[j]);
    st = cspr_td_solve(W, f, md->t_min, md->t_max, m, CSPR_TD_CENTROID, ws_dyn, &r);
    out->dyn_status[j] = (int)st;
    if (!cspr_status_is_success(st)) {
        out->kind[j] = CSPR_PATH_DYNAMIC_TENSIONS;
        return;
    }
    memcpy(out->t_dyn + (long)j * m, r.tensions, sizeof(double) * (size_t)m);
    out->dyn_margin[j] = weakest(r.tensions, md->t_min, md->t_max, m, &out->dyn_weakest[j]);
}

cspr_status cspr_path_check(const cspr_robot_model *model, const cspr_path_check_config *cfg, const double starts[][6],
                            const double ends[][6], const double *payload_kg, int n_seg, const cspr_traj_limits *lim,
                            int cap, cspr_path_samples *out, int *n_samples, int64_t *compute_ns)
{
    const int64_t t0 = cspr_monotonic_ns();
    cspr_status st = CSPR_OK;
    int total = 0;
    if (n_samples) *n_samples = 0;
    if (!model || !starts || !ends || !payload_kg || !lim || !n_samples || n_seg < 1 ||
        n_seg > CSPR_PATH_MAX_SEGMENTS || !config_ok(cfg) || cspr_robot_model_check(model) != CSPR_OK) {
        st = CSPR_INVALID_INPUT;
        goto done;
    }
    if (model->m != 8) {
        st = CSPR_UNSUPPORTED;
        goto done;
    }
    for (int k = 0; k < n_seg; ++k) {
        const int n = cspr_path_segment_samples(starts[k], ends[k], cfg);
        if (n == 0 || !isfinite(payload_kg[k]) || payload_kg[k] < 0.0 || total + n > CSPR_PATH_MAX_SAMPLES) {
            st = CSPR_INVALID_INPUT;
            goto done;
        }
        total += n;
    }
    if (!out) {
        *n_samples = total;
        goto done;
    }
    if (total > cap) {
        st = CSPR_INVALID_INPUT;
        goto done;
    }
    {
        static const double PEAK_A = 0.21132486540518713; /* (3 - sqrt(3)) / 6: largest acceleration */
        static const double PEAK_B = 0.78867513459481287; /* (3 + sqrt(3)) / 6: largest deceleration */
        cspr_robot_model md = *model;
        cspr_trajectory tr;
        int j = 0;
        for (int k = 0; k < n_seg; ++k) {
            const double wp[2][6] = {{starts[k][0], starts[k][1], starts[k][2], starts[k][3], starts[k][4], starts[k][5]},
                                     {ends[k][0], ends[k][1], ends[k][2], ends[k][3], ends[k][4], ends[k][5]}};
            st = cspr_trajectory_plan(&tr, wp, 2, lim);
            if (st != CSPR_OK) goto done;
            const double T = cspr_trajectory_duration(&tr);
            md.mass = model->mass + payload_kg[k];
            cspr_td_warm_start ws_static, ws_dyn; /* cold at the start of each segment: one continuous path each */
            memset(&ws_static, 0, sizeof ws_static);
            memset(&ws_dyn, 0, sizeof ws_dyn);
            const int N = even_instants(starts[k], ends[k], cfg);
            const int n = N <= 1 ? 1 : N + 2;
            int i = 0, peaks = 0;
            for (int q = 0; q < n; ++q) {
                double tau;
                if (N <= 1) {
                    tau = 0.0;
                } else {
                    const double even = (double)i / (double)(N - 1);
                    const double peak = peaks == 0 ? PEAK_A : peaks == 1 ? PEAK_B : 2.0;
                    if (peak < even) {
                        tau = peak;
                        ++peaks;
                    } else {
                        tau = i == N - 1 ? 1.0 : even;
                        ++i;
                    }
                }
                const double s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
                double *x = out->x + 6L * j, *xd = out->xd + 6L * j, *xdd = out->xdd + 6L * j;
                if (T > 0.0) {
                    cspr_trajectory_eval(&tr, tau * T, x, xd, xdd);
                } else {
                    memcpy(x, starts[k], 6 * sizeof(double));
                    memset(xd, 0, 6 * sizeof(double));
                    memset(xdd, 0, 6 * sizeof(double));
                }
                out->segment[j] = k;
                out->t[j] = tau * T;
                out->s[j] = s;
                check_sample(&md, cfg, x, xd, xdd, &ws_static, &ws_dyn, out, j);
                ++j;
            }
        }
        *n_samples = j;
    }
done:
    if (compute_ns) *compute_ns = cspr_monotonic_ns() - t0;
    return st;
}
