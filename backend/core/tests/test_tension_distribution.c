/* C tests of the cspr core: kinematics, the tension distribution (centroid walk, enumeration, closed form),
 * constructed degenerate cases, bad input and a seeded fuzz. Built plainly and with ASan + UBSan by `make test`.
 * Usage: test_core [fuzz_count]  (default 20000). */
#include <math.h>

#define PI 3.14159265358979323846
#define SQRT1_2 0.70710678118654752440
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TEST_RNG_SEED 0x9E3779B97F4A7C15ull
#include "test_support.h"
#include "cspr/kinematics.h"
#include "cspr/tension_distribution.h"
#include "td_internal.h"


static const double MASS = 91.058, COM[3] = {-0.034, -0.013, 0.264}, G[3] = {0.0, 0.0, -9.81};


static double residual_rel(const double *W, const double *t, const double *f, int m)
{
    double err = 0.0, scale = 0.0;
    for (int r = 0; r < 6; ++r) {
        double s = 0.0, a = 0.0;
        for (int k = 0; k < m; ++k) {
            s += W[r * m + k] * t[k];
            a += fabs(W[r * m + k] * t[k]);
        }
        err = fmax(err, fabs(s - f[r]));
        scale = fmax(scale, fmax(fabs(f[r]), a));
    }
    return err / fmax(scale, 1e-300);
}

static int in_bounds(const double *t, const double *lo, const double *hi, int m)
{
    for (int k = 0; k < m; ++k)
        if (!(t[k] >= lo[k] && t[k] <= hi[k])) return 0;
    return 1;
}

static void fill(double *x, int n, double v)
{
    for (int i = 0; i < n; ++i) x[i] = v;
}

static void test_status_table(void)
{
    for (int s = 0; s < CSPR_STATUS_COUNT; ++s) {
        CHECK(strlen(cspr_status_name(s)) > 0 && strlen(cspr_status_message(s)) > 0, "status %d", s);
        for (int r = 0; r < s; ++r) CHECK(strcmp(cspr_status_name(s), cspr_status_name(r)) != 0, "dup %d %d", s, r);
    }
    CHECK(strcmp(cspr_status_name(-1), "unknown") == 0 && strcmp(cspr_status_name(99), "unknown") == 0, "range");
}

static void test_rotation(void)
{
    /* reference_static_cases[1] of data/cogiro.json prints R for (-0.5, 0.2, 0.3) */
    const double Rref[9] = {0.936293364, -0.289629478, 0.198669331, 0.168350301, 0.866534101,
                            0.469868947, -0.308241648, -0.406489135, 0.860089338};
    double R[9];
    cspr_rotation_xyz(-0.5, 0.2, 0.3, R);
    for (int i = 0; i < 9; ++i) CHECK(fabs(R[i] - Rref[i]) < 1e-8, "R[%d] = %.9f", i, R[i]);
}

static void cogiro_problem(const double pose[6], double mass, double *W, double *f, double *L)
{
    CHECK(cspr_wrench_matrix(&COGIRO_A[0][0], &COGIRO_B[0][0], 8, pose, W, L) == CSPR_OK, "wrench matrix");
    CHECK(cspr_static_wrench(mass, COM, pose, G, f) == CSPR_OK, "static wrench");
}

static void test_reference_cases(void)
{
    /* data/cogiro.json reference_static_cases (independent enumeration + LP), t in [100, 5000] N */
    const double poses[3][6] = {{0, 0, 2, 0, 0, 0}, {-3, -1, 2, -0.5, 0.2, 0.3}, {6.5, 4.5, 0.5, 0, 0, 0}};
    const double lengths[3][8] = {{9.743148, 9.183277, 9.425611, 9.473757, 9.768421, 9.19735, 9.5009, 9.561887},
                                  {7.135216, 6.813476, 8.259195, 7.833099, 12.889531, 11.651628, 11.636914, 11.53957},
                                  {17.725434, 17.208904, 14.288165, 14.643786, 5.078685, 4.062197, 11.165549,
                                   10.508139}};
    const double tens[2][8] = {{370.261, 356.27, 377.374, 362.282, 346.717, 381.357, 357.843, 374.679},
                               {598.415, 311.426, 234.204, 404.405, 183.467, 408.981, 197.905, 306.412}};
    const int nverts[2] = {4, 5};
    const double areas[2] = {1051952.916, 312792.05};
    double lo[8], hi[8];
    fill(lo, 8, 100.0);
    fill(hi, 8, 5000.0);
    for (int c = 0; c < 3; ++c) {
        double W[48], f[6], L[8];
        cogiro_problem(poses[c], MASS, W, f, L);
        for (int k = 0; k < 8; ++k) CHECK(fabs(L[k] - lengths[c][k]) < 1e-5, "case %d length %d", c, k);
        for (int meth = 0; meth < 2; ++meth) {
            cspr_td_result r;
            cspr_status st = cspr_td_solve(W, f, lo, hi, 8, (cspr_td_method)meth, NULL, &r);
            if (c == 2) {
                CHECK(st == CSPR_INFEASIBLE, "case 2 method %d: %s", meth, cspr_status_name(st));
                continue;
            }
            CHECK(st == CSPR_OK, "case %d method %d: %s", c, meth, cspr_status_name(st));
            CHECK(r.n_vertices == nverts[c], "case %d: %d vertices", c, r.n_vertices);
            CHECK(fabs(r.area - areas[c]) < 1e-6 * areas[c], "case %d area %.3f", c, r.area);
            for (int k = 0; k < 8; ++k) CHECK(fabs(r.tensions[k] - tens[c][k]) < 1e-3, "case %d t%d", c, k);
            CHECK(residual_rel(W, r.tensions, f, 8) < 1e-12, "case %d residual", c);
        }
    }
}

/* Random CoGiRo problems across the workspace: the methods agree, W t = f, bounds hold, warm = cold. */
static void test_random_cogiro(int count)
{
    double lo[8], hi[8];
    fill(lo, 8, 100.0);
    fill(hi, 8, 5000.0);
    int n_ok = 0, n_inf = 0, n_warm = 0;
    cspr_td_warm_start ws;
    memset(&ws, 0, sizeof ws);
    double max_iter = 0;
    for (int i = 0; i < count; ++i) {
        const double pose[6] = {uniform(-6.5, 6.5), uniform(-4.8, 4.8), uniform(0.0, 4.5),
                                uniform(-0.5, 0.5), uniform(-0.5, 0.5), uniform(-0.6, 0.6)};
        double W[48], f[6], L[8];
        cogiro_problem(pose, uniform(20.0, 600.0), W, f, L);
        for (int r = 0; r < 6; ++r) f[r] += uniform(-100.0, 100.0);
        cspr_td_result rc, re, rw;
        cspr_status sc = cspr_td_solve(W, f, lo, hi, 8, CSPR_TD_CENTROID, NULL, &rc);
        cspr_status se = cspr_td_solve(W, f, lo, hi, 8, CSPR_TD_ENUMERATION, NULL, &re);
        cspr_status sw = cspr_td_solve(W, f, lo, hi, 8, CSPR_TD_CENTROID, &ws, &rw);
        CHECK(sc == se || (rc.area < 1e-3 && re.area < 1e-3), "pose %d: centroid %s, enumeration %s", i,
              cspr_status_name(sc), cspr_status_name(se));
        CHECK(sc == sw, "pose %d: warm %s cold %s", i, cspr_status_name(sw), cspr_status_name(sc));
        if (rc.iterations > max_iter) max_iter = rc.iterations;
        CHECK(rc.iterations <= 2 * 8 + 2, "iterations %d", rc.iterations);
        if (cspr_status_is_success(sc)) {
            ++n_ok;
            n_warm += rw.warm_started;
            CHECK(in_bounds(rc.tensions, lo, hi, 8), "pose %d out of bounds", i);
            CHECK(residual_rel(W, rc.tensions, f, 8) < 1e-9, "pose %d residual %g", i, residual_rel(W, rc.tensions, f, 8));
            if (cspr_status_is_success(se) && rc.area > 1.0)
                for (int k = 0; k < 8; ++k)
                    CHECK(fabs(rc.tensions[k] - re.tensions[k]) < 1e-6 * 5000.0, "pose %d t%d", i, k);
            for (int k = 0; k < 8; ++k) CHECK(fabs(rc.tensions[k] - rw.tensions[k]) < 1e-7 * 5000.0, "warm t%d", k);
            /* the benchmark's textbook enumeration (hull of every feasible crossing) finds the same centroid */
            cspr_td_result rt;
            const cspr_status st = cspr_td_solve_textbook(W, f, lo, hi, 8, &rt);
            if (rc.area > 1.0) {
                CHECK(st == CSPR_OK, "pose %d: textbook %s", i, cspr_status_name(st));
                for (int k = 0; k < 8; ++k)
                    CHECK(fabs(rc.tensions[k] - rt.tensions[k]) < 1e-6 * 5000.0, "pose %d textbook t%d", i, k);
            }
        } else {
            ++n_inf;
            CHECK(sc == CSPR_INFEASIBLE, "pose %d: %s", i, cspr_status_name(sc));
        }
    }
    printf("random CoGiRo problems: %d, feasible %d, infeasible %d, warm-started %d, max walk steps %.0f\n", count,
           n_ok, n_inf, n_warm, max_iter);
    CHECK(n_ok > count / 10 && n_inf > count / 10, "both classes present: %d ok %d infeasible", n_ok, n_inf);
}

/* --- constructed problems with a designed nullspace ------------------------------------------------------- */

/* Build W (6 x 8) whose nullspace is spanned by the columns of Nd (8 x 2, row-major), by Gram-Schmidt
 * completion with seeded random vectors. */
static void design_W(const double Nd[16], double W[48])
{
    double Q[8][8]; /* Q[c] = column c */
    int n = 0;
    for (int c = 0; c < 8 + 30 && n < 8; ++c) {
        double v[8];
        for (int i = 0; i < 8; ++i) v[i] = (c < 2) ? Nd[2 * i + c] : uniform(-1.0, 1.0);
        for (int p = 0; p < n; ++p) {
            double d = 0.0;
            for (int i = 0; i < 8; ++i) d += Q[p][i] * v[i];
            for (int i = 0; i < 8; ++i) v[i] -= d * Q[p][i];
        }
        double s = 0.0;
        for (int i = 0; i < 8; ++i) s += v[i] * v[i];
        s = sqrt(s);
        if (s < 1e-6) continue;
        for (int i = 0; i < 8; ++i) Q[n][i] = v[i] / s;
        ++n;
    }
    for (int r = 0; r < 6; ++r)
        for (int i = 0; i < 8; ++i) W[r * 8 + i] = Q[2 + r][i];
}

static void wrench_of(const double W[48], const double t[8], double f[6])
{
    for (int r = 0; r < 6; ++r) {
        f[r] = 0.0;
        for (int k = 0; k < 8; ++k) f[r] += W[r * 8 + k] * t[k];
    }
}

/* Rows spread around the circle so the polygon is bounded; t* = mid-box. */
static void base_design(double Nd[16], double tstar[8])
{
    for (int k = 0; k < 8; ++k) {
        const double a = 2.0 * PI * k / 8.0 + 0.1;
        Nd[2 * k] = cos(a);
        Nd[2 * k + 1] = sin(a);
        tstar[k] = 500.0;
    }
}

static cspr_status solve_designed(const double Nd[16], const double tstar[8], cspr_td_method meth, cspr_td_result *r)
{
    double W[48], f[6], lo[8], hi[8];
    fill(lo, 8, 100.0);
    fill(hi, 8, 1000.0);
    design_W(Nd, W);
    wrench_of(W, tstar, f);
    cspr_status st = cspr_td_solve(W, f, lo, hi, 8, meth, NULL, r);
    if (cspr_status_is_success(st)) {
        CHECK(in_bounds(r->tensions, lo, hi, 8), "designed: out of bounds");
        CHECK(residual_rel(W, r->tensions, f, 8) < 1e-9, "designed: residual %g", residual_rel(W, r->tensions, f, 8));
    }
    return st;
}

static void test_designed_cases(void)
{
    double Nd[16], ts[8];
    cspr_td_result r, re;
    for (int meth = 0; meth < 2; ++meth) {
        const cspr_td_method M = (cspr_td_method)meth;
        /* regular octagon-like polygon */
        base_design(Nd, ts);
        CHECK(solve_designed(Nd, ts, M, &r) == CSPR_OK && r.n_vertices >= 8, "base: %d vertices", r.n_vertices);
        /* by symmetry of the design the centroid tensions are t* = 550? no: the box is [100, 1000] around 500,
         * asymmetric; only check the status here. Three lines through one vertex: */
        base_design(Nd, ts);
        Nd[0] = 1.0;
        Nd[1] = 0.0;
        Nd[2] = 0.0;
        Nd[3] = 1.0;
        Nd[4] = SQRT1_2;
        Nd[5] = SQRT1_2;
        ts[0] = ts[1] = ts[2] = 1000.0; /* t_max lines of cables 0, 1, 2 all pass through lambda = 0 */
        cspr_status st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_OK, "triple vertex: %s", cspr_status_name(st));
        int at_origin = 0;
        for (int v = 0; v < r.n_vertices; ++v) {
            /* the shared vertex appears once (in lambda of the core's own basis it is where t0 = t1 = t2 = 1000) */
            double t0 = r.t_p[0] + r.N[0] * r.vertices[2 * v] + r.N[1] * r.vertices[2 * v + 1];
            double t1 = r.t_p[1] + r.N[2] * r.vertices[2 * v] + r.N[3] * r.vertices[2 * v + 1];
            at_origin += fabs(t0 - 1000.0) < 1e-6 && fabs(t1 - 1000.0) < 1e-6;
        }
        CHECK(at_origin == 1, "triple vertex found %d times", at_origin);
        /* coincident lines: cables 3 and 7 identical rows and tensions */
        base_design(Nd, ts);
        Nd[14] = Nd[6];
        Nd[15] = Nd[7];
        ts[7] = ts[3];
        st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_OK, "coincident: %s", cspr_status_name(st));
        /* zero row: cable 5's tension is fixed by W alone */
        base_design(Nd, ts);
        Nd[10] = Nd[11] = 0.0;
        st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_OK && fabs(r.tensions[5] - 500.0) < 1e-6, "zero row feasible: %s", cspr_status_name(st));
        ts[5] = 1000.5;
        st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_INFEASIBLE, "zero row out of bounds: %s", cspr_status_name(st));
        /* segment: cables 0 and 1 with opposite rows, both at t_max: a zero-width slab */
        base_design(Nd, ts);
        Nd[2] = -Nd[0];
        Nd[3] = -Nd[1];
        ts[0] = ts[1] = 1000.0;
        st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_DEGENERATE && r.n_vertices == 2, "segment: %s, %d vertices", cspr_status_name(st),
              r.n_vertices);
        /* point: a second pinched pair (cables 2, 3) */
        Nd[4] = Nd[1];
        Nd[5] = -Nd[0];
        Nd[6] = -Nd[4];
        Nd[7] = -Nd[5];
        ts[2] = ts[3] = 1000.0;
        st = solve_designed(Nd, ts, M, &r);
        CHECK(st == CSPR_DEGENERATE && r.n_vertices == 1, "point: %s, %d vertices", cspr_status_name(st),
              r.n_vertices);
        /* empty: two cables that must exceed t_max together */
        base_design(Nd, ts);
        Nd[2] = -Nd[0];
        Nd[3] = -Nd[1];
        ts[0] = ts[1] = 1000.0;
        ts[1] = 1000.0 + 1.0; /* t0 + t1 = 2001 > 2 t_max along the slab */
        st = solve_designed(Nd, ts, M, &re);
        CHECK(st == CSPR_INFEASIBLE, "empty: %s", cspr_status_name(st));
        for (int k = 0; k < 8; ++k) CHECK(re.tensions[k] == 0.0, "no tensions reported on failure");
    }
}

static void test_bad_input(void)
{
    double W[48], f[6], L[8], lo[8], hi[8];
    const double pose[6] = {0, 0, 2, 0, 0, 0};
    cogiro_problem(pose, MASS, W, f, L);
    fill(lo, 8, 100.0);
    fill(hi, 8, 5000.0);
    cspr_td_result r;
    CHECK(cspr_td_solve(W, f, lo, hi, 8, CSPR_TD_CENTROID, NULL, NULL) == CSPR_INVALID_INPUT, "NULL out");
    CHECK(cspr_td_solve(NULL, f, lo, hi, 8, CSPR_TD_CENTROID, NULL, &r) == CSPR_INVALID_INPUT, "NULL W");
    CHECK(cspr_td_solve(W, f, lo, hi, 7, CSPR_TD_CENTROID, NULL, &r) == CSPR_UNSUPPORTED, "m = 7");
    CHECK(cspr_td_solve(W, f, lo, hi, 5, CSPR_TD_CLOSED_FORM, NULL, &r) == CSPR_INVALID_INPUT, "m = 5");
    CHECK(cspr_td_solve(W, f, lo, hi, 17, CSPR_TD_CLOSED_FORM, NULL, &r) == CSPR_INVALID_INPUT, "m = 17");
    CHECK(cspr_td_solve(W, f, lo, hi, 8, (cspr_td_method)9, NULL, &r) == CSPR_INVALID_INPUT, "method");
    double Wn[48];
    memcpy(Wn, W, sizeof W);
    Wn[13] = NAN;
    CHECK(cspr_td_solve(Wn, f, lo, hi, 8, CSPR_TD_CENTROID, NULL, &r) == CSPR_INVALID_INPUT, "NaN in W");
    double fi[6];
    memcpy(fi, f, sizeof f);
    fi[2] = INFINITY;
    CHECK(cspr_td_solve(W, fi, lo, hi, 8, CSPR_TD_CENTROID, NULL, &r) == CSPR_INVALID_INPUT, "inf in f");
    double hi2[8];
    memcpy(hi2, hi, sizeof hi);
    hi2[4] = 100.0;
    CHECK(cspr_td_solve(W, f, lo, hi2, 8, CSPR_TD_CENTROID, NULL, &r) == CSPR_INVALID_INPUT, "t_min = t_max");
    /* rank deficiency: two identical columns pairs make rank < 6 */
    double Wr[48];
    memcpy(Wr, W, sizeof W);
    for (int i = 0; i < 8; ++i) Wr[5 * 8 + i] = Wr[4 * 8 + i];
    CHECK(cspr_td_solve(Wr, f, lo, hi, 8, CSPR_TD_CENTROID, NULL, &r) == CSPR_RANK_DEFICIENT, "rank");
    /* kinematics */
    double bad_pose[6] = {0, 0, NAN, 0, 0, 0};
    CHECK(cspr_wrench_matrix(&COGIRO_A[0][0], &COGIRO_B[0][0], 8, bad_pose, W, L) == CSPR_INVALID_INPUT, "NaN pose");
    double Acoinc[3] = {0.5032, -0.4928, 2.0};
    CHECK(cspr_wrench_matrix(Acoinc, &COGIRO_B[0][0], 1, pose, W, L) == CSPR_DEGENERATE_GEOMETRY, "zero-length cable");
    CHECK(cspr_static_wrench(-1.0, COM, pose, G, f) == CSPR_INVALID_INPUT, "negative mass");
    /* closed form works for m = 6..16 and says when it leaves the box */
    const double pose0[6] = {0, 0, 2, 0, 0, 0};
    cogiro_problem(pose0, MASS, W, f, L);
    cspr_status st = cspr_td_solve(W, f, lo, hi, 8, CSPR_TD_CLOSED_FORM, NULL, &r);
    CHECK(st == CSPR_OK || st == CSPR_BOUNDS_VIOLATED, "closed form: %s", cspr_status_name(st));
    if (st == CSPR_OK) CHECK(residual_rel(W, r.tensions, f, 8) < 1e-12 && in_bounds(r.tensions, lo, hi, 8), "cf");
}

/* Fuzz: arbitrary W, f and bounds, from tame to wild; the core must never report success with tensions out of
 * bounds or a large residual, never a non-finite tension, and always a known status. */
static void test_fuzz(int count)
{
    int counts[CSPR_STATUS_COUNT] = {0};
    for (int i = 0; i < count; ++i) {
        const int m = (i % 5 == 0) ? 6 + (int)(urand() * 11) : 8;
        const double scale = pow(10.0, uniform(-6.0, 6.0));
        double W[6 * 16], f[6], lo[16], hi[16];
        for (int j = 0; j < 6 * m; ++j) W[j] = uniform(-1.0, 1.0) * ((urand() < 0.05) ? 0.0 : 1.0);
        if (urand() < 0.02) W[(int)(urand() * 6 * m)] = (urand() < 0.5) ? NAN : INFINITY;
        for (int k = 0; k < m; ++k) {
            lo[k] = uniform(-0.1, 1.0) * scale;
            hi[k] = lo[k] + uniform(-0.01, 2.0) * scale;
        }
        if (urand() < 0.5) {
            /* a wrench made by tensions inside the box: feasible unless the box is empty */
            double ts[16];
            for (int k = 0; k < m; ++k) ts[k] = lo[k] + urand() * (hi[k] - lo[k]);
            for (int r = 0; r < 6; ++r) {
                f[r] = 0.0;
                for (int k = 0; k < m; ++k) f[r] += W[r * m + k] * ts[k];
            }
        } else {
            for (int r = 0; r < 6; ++r) f[r] = uniform(-1.0, 1.0) * scale;
        }
        for (int meth = 0; meth < 3; ++meth) {
            cspr_td_result r;
            cspr_status st = cspr_td_solve(W, f, lo, hi, m, (cspr_td_method)meth, NULL, &r);
            CHECK(st >= 0 && st < CSPR_STATUS_COUNT, "status %d", st);
            if (st >= 0 && st < CSPR_STATUS_COUNT) ++counts[st];
            if (cspr_status_is_success(st)) {
                CHECK(in_bounds(r.tensions, lo, hi, m), "fuzz %d method %d: success out of bounds", i, meth);
                CHECK(residual_rel(W, r.tensions, f, m) < 1e-8, "fuzz %d method %d: residual %g", i, meth,
                      residual_rel(W, r.tensions, f, m));
            }
        }
    }
    printf("fuzz: %d problems x 3 methods; statuses:", count);
    for (int s = 0; s < CSPR_STATUS_COUNT; ++s) printf(" %s=%d", cspr_status_name(s), counts[s]);
    printf("\n");
}

int main(int argc, char **argv)
{
    const int count = (argc > 1) ? atoi(argv[1]) : 20000;
    test_status_table();
    test_rotation();
    test_reference_cases();
    test_random_cogiro(count);
    test_designed_cases();
    test_bad_input();
    test_fuzz(count);
    return test_summary();
}
