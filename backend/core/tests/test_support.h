/* Shared by the C test binaries: the CHECK macro with its counters, the closing line, and the CoGiRo geometry
 * (shared/robots/cogiro.toml: LIRMM description document of 23 May 2016, Table I, Nov-2015 survey). */
#ifndef CSPR_TEST_SUPPORT_H
#define CSPR_TEST_SUPPORT_H

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "cspr/robot_model.h"

static int g_failures = 0, g_checks = 0;

#define CHECK(cond, ...)                                                                                             \
    do {                                                                                                             \
        ++g_checks;                                                                                                  \
        if (!(cond)) {                                                                                               \
            ++g_failures;                                                                                            \
            fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond);                                 \
            fprintf(stderr, __VA_ARGS__);                                                                            \
            fputc('\n', stderr);                                                                                     \
        }                                                                                                            \
    } while (0)

/* The closing line the CI reads ("N passed, N failed") and the exit code. */
static inline int test_summary(void)
{
    printf("%d passed, %d failed\n", g_checks - g_failures, g_failures);
    return g_failures ? 1 : 0;
}

/* Seeded, reproducible random numbers (xorshift64*); a test file may define TEST_RNG_SEED before the include. */
#ifndef TEST_RNG_SEED
#define TEST_RNG_SEED 0x9E3779B97F4A7C15ull
#endif
static uint64_t g_rng = TEST_RNG_SEED;
static inline double urand(void)
{
    g_rng ^= g_rng >> 12;
    g_rng ^= g_rng << 25;
    g_rng ^= g_rng >> 27;
    return (double)((g_rng * 2685821657736338717ull) >> 11) * (1.0 / 9007199254740992.0);
}
static inline double uniform(double lo, double hi) { return lo + (hi - lo) * urand(); }

/* CoGiRo frame exit points A_i (base frame) and platform attachment points B_i (platform frame) [m]. */
static const double COGIRO_A[8][3] = {{-7.1775, -5.4361, 5.3911}, {-7.4594, -5.1504, 5.3999},
                                      {-7.3911, 5.194, 5.3976},   {-7.1026, 5.4753, 5.4094},
                                      {7.2398, 5.3759, 5.4093},   {7.5208, 5.0851, 5.42},
                                      {7.4461, -5.2539, 5.3874},  {7.1608, -5.5342, 5.3973}};
static const double COGIRO_B[8][3] = {{0.5032, -0.4928, 0.0},    {-0.5097, 0.3508, 0.9976},
                                      {-0.5032, -0.27, 0.0},     {0.496, 0.3561, 0.9996},
                                      {-0.5032, 0.4928, 0.0},    {0.4998, -0.3404, 0.9991},
                                      {0.5021, 0.275, -0.0007},  {-0.5045, -0.3463, 0.9976}};
static const double COGIRO_MASS = 91.058;                       /* [kg] */
static const double COGIRO_COM[3] = {-0.034, -0.013, 0.264};    /* [m], platform frame */

/* A CoGiRo model for the loop tests: the geometry above, winches homed at the pose (0, 0, 2) m (l0 = the cable
 * lengths there), t in [100, 5000] N, the simulator's winch and cable parameters. */
static inline void test_cogiro_model(cspr_robot_model *md)
{
    memset(md, 0, sizeof *md);
    md->m = 8;
    memcpy(md->a, COGIRO_A, sizeof COGIRO_A);
    memcpy(md->b, COGIRO_B, sizeof COGIRO_B);
    md->mass = COGIRO_MASS;
    const double I[9] = {36.598, -0.453, 3.012, -0.453, 35.982, -1.539, 3.012, -1.539, 25.439};
    memcpy(md->com, COGIRO_COM, sizeof COGIRO_COM);
    memcpy(md->inertia_com, I, sizeof I);
    md->gravity[2] = -9.81;
    const double home[6] = {0, 0, 2, 0, 0, 0};
    double L[8];
    cspr_cable_lengths(&md->a[0][0], &md->b[0][0], 8, home, L);
    for (int i = 0; i < 8; ++i) {
        md->t_min[i] = 100.0;
        md->t_max[i] = 5000.0;
        md->r[i] = 0.022508;
        md->l0[i] = L[i];
        md->motor_inertia[i] = 0.03;
        md->viscous[i] = 0.05;
        md->dry[i] = 1.5;
        md->torque_max[i] = 120.0;
    }
    md->cable_EA = 8.2051e5;
    md->cable_damping_ratio = 0.05;
    md->encoder_counts_per_rev = 1048576;
}

#endif
