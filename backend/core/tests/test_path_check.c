/* Tests of the job path check with dynamics (cspr/path_check.h) on the CoGiRo model. */
#include <math.h>

#include "cspr/dynamics.h"
#include "cspr/path_check.h"
#include "test_support.h"

#define CAP 512
static int seg[CAP], kind[CAP], idx[CAP], sst[CAP], swk[CAP], dst[CAP], dwk[CAP];
static double t[CAP], s[CAP], val[CAP], smg[CAP], dmg[CAP], x[CAP * 6], xd[CAP * 6], xdd[CAP * 6], wr[CAP * 6],
    ts[CAP * 8], td[CAP * 8];
static const cspr_path_samples OUT = {seg, kind, idx, sst, swk, dst, dwk, t, s, val, smg, dmg, x, xd, xdd, wr, ts, td};

static cspr_path_check_config config(void)
{
    cspr_path_check_config c = {{-7, -5, 0, -0.5, -0.5, -3.2}, {7, 5, 5, 0.5, 0.5, 3.2}, 0.1, 20.0, 0.05, 0.05, 9};
    return c;
}

static void test_samples_follow_the_trajectory(void)
{
    cspr_robot_model md;
    test_cogiro_model(&md);
    const cspr_path_check_config cfg = config();
    const double a[2][6] = {{0, 0, 1, 0, 0, 0}, {0, 0, 1.5, 0, 0, 0}};
    const double b[2][6] = {{1, 0.5, 1, 0, 0, 0.2}, {0, 0, 1.5, 0, 0, 0}}; /* the second has zero length */
    const double kg[2] = {50.0, 0.0};
    const cspr_traj_limits lim = {0.5, 0.5, 0.3, 0.3, 0.0};
    int n = 0;
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 2, &lim, 0, NULL, &n, NULL) == CSPR_OK, "count");
    const int n0 = cspr_path_segment_samples(a[0], b[0], &cfg);
    CHECK(n0 == (int)ceil(1.875 * sqrt(1.25) / 0.05) + 1 + 2, "segment samples %d", n0);
    CHECK(n == n0 + 1, "total %d", n);
    int got = 0;
    int64_t ns = 0;
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 2, &lim, CAP, (cspr_path_samples *)&OUT, &got, &ns) == CSPR_OK, "run");
    CHECK(got == n && ns > 0, "got %d", got);
    cspr_trajectory tr;
    const double wp[2][6] = {{0, 0, 1, 0, 0, 0}, {1, 0.5, 1, 0, 0, 0.2}};
    CHECK(cspr_trajectory_plan(&tr, wp, 2, &lim) == CSPR_OK, "plan");
    cspr_robot_model loaded = md;
    loaded.mass += 50.0;
    double peak_acc = 0.0, max_step = 0.0;
    for (int j = 0; j < n0; ++j) {
        double e[6], ed[6], edd[6], f[6];
        cspr_trajectory_eval(&tr, t[j], e, ed, edd);
        cspr_inverse_dynamics(&loaded, e, ed, edd, f);
        for (int k = 0; k < 6; ++k) {
            CHECK(fabs(e[k] - x[6 * j + k]) < 1e-12 && fabs(edd[k] - xdd[6 * j + k]) < 1e-12, "sample %d axis %d", j, k);
            CHECK(fabs(f[k] - wr[6 * j + k]) < 1e-9, "wrench %d %d", j, k);
        }
        peak_acc = fmax(peak_acc, hypot(xdd[6 * j], xdd[6 * j + 1]));
        if (j > 0) max_step = fmax(max_step, hypot(x[6 * j] - x[6 * j - 6], x[6 * j + 1] - x[6 * j - 5]));
        CHECK(seg[j] == 0 && kind[j] == CSPR_PATH_OK && dmg[j] > 0 && smg[j] > 0, "verdict %d: %d", j, kind[j]);
        CHECK(j == 0 || t[j] > t[j - 1], "time order %d", j);
    }
    const double T = cspr_trajectory_duration(&tr), d = sqrt(1.25);
    CHECK(fabs(peak_acc - 5.773502691896258 * d / (T * T)) < 1e-9, "the acceleration peak is sampled: %g m/s^2",
          peak_acc);
    CHECK(max_step <= 0.05 + 1e-12, "samples %g m apart", max_step);
    CHECK(s[0] == 0.0 && s[n0 - 1] == 1.0, "ends");
    CHECK(seg[n0] == 1 && t[n0] == 0.0 && kind[n0] == CSPR_PATH_OK && xdd[6 * n0 + 2] == 0.0, "zero-length segment");
}

static void test_dynamic_failure_and_bad_input(void)
{
    cspr_robot_model md;
    test_cogiro_model(&md);
    const cspr_path_check_config cfg = config();
    const double a[1][6] = {{0, 0, 1, 0, 0, 0}}, b[1][6] = {{0, 0, 3, 0, 0, 0}};
    const double kg[1] = {0.0};
    /* a 2 m lift: with t_max just above the static need, an acceleration of 10 m/s^2 cannot be produced */
    for (int i = 0; i < 8; ++i) md.t_max[i] = 600.0;
    int n = 0;
    const cspr_traj_limits slow = {0.05, 0.05, 0.3, 0.3, 0.0}, fast = {5.0, 10.0, 0.3, 0.3, 0.0};
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 1, &slow, CAP, (cspr_path_samples *)&OUT, &n, NULL) == CSPR_OK, "s");
    int fails = 0;
    for (int j = 0; j < n; ++j) fails += kind[j] != CSPR_PATH_OK;
    CHECK(fails == 0, "slow: %d failures", fails);
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 1, &fast, CAP, (cspr_path_samples *)&OUT, &n, NULL) == CSPR_OK, "f");
    int dyn = 0;
    for (int j = 0; j < n; ++j) {
        CHECK(kind[j] == CSPR_PATH_OK || kind[j] == CSPR_PATH_DYNAMIC_TENSIONS, "fast %d: %d", j, kind[j]);
        dyn += kind[j] == CSPR_PATH_DYNAMIC_TENSIONS;
    }
    CHECK(dyn > 0, "fast: no dynamic failure");
    const double far[1][6] = {{0, 0, 6, 0, 0, 0}};
    CHECK(cspr_path_check(&md, &cfg, a, far, kg, 1, &slow, CAP, (cspr_path_samples *)&OUT, &n, NULL) == CSPR_OK, "p");
    CHECK(kind[n - 1] == CSPR_PATH_POSE_LIMIT && idx[n - 1] == 2 && val[n - 1] == 6.0, "pose limit");
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 1, &slow, 3, (cspr_path_samples *)&OUT, &n, NULL) ==
              CSPR_INVALID_INPUT, "cap");
    const double neg[1] = {-1.0};
    CHECK(cspr_path_check(&md, &cfg, a, b, neg, 1, &slow, CAP, NULL, &n, NULL) == CSPR_INVALID_INPUT, "payload");
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 0, &slow, CAP, NULL, &n, NULL) == CSPR_INVALID_INPUT, "n_seg");
    md.m = 7;
    CHECK(cspr_path_check(&md, &cfg, a, b, kg, 1, &slow, CAP, NULL, &n, NULL) == CSPR_UNSUPPORTED, "m");
}

int main(void)
{
    test_samples_follow_the_trajectory();
    test_dynamic_failure_and_bad_input();
    return test_summary();
}
