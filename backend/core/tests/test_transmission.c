/* Drum <-> cable transmission (eqs. (16)-(17) of the paper): hand values, round trips, homing. */
#include <math.h>
#include <string.h>

#include "cspr/transmission.h"
#include "test_support.h"

#define M_PI 3.14159265358979323846

static void model(cspr_robot_model *md)
{
    memset(md, 0, sizeof *md);
    md->m = 3;
    for (int i = 0; i < 3; ++i) {
        md->r[i] = 0.0225;
        md->l0[i] = 10.0 + i;
    }
}

static void test_hand_values(void)
{
    /* (17) for CoGiRo: pitch radius 67.5 mm, thread pitch 5 mm, reduction 3 -> 0.0225 m/rad (paper) */
    double r = 0.0;
    CHECK(cspr_tx_drum_ratio(0.0675, 0.005, 3.0, &r) == CSPR_OK, "drum ratio");
    const double want = sqrt(4.0 * M_PI * M_PI * 0.0675 * 0.0675 + 0.005 * 0.005) / (6.0 * M_PI);
    CHECK(fabs(r - want) < 1e-15 && fabs(r - 0.0225) < 5e-6, "r = %.7f m/rad (paper: 0.0225)", r);
    CHECK(cspr_tx_drum_ratio(0.0675, 0.0, 1.0, &r) == CSPR_OK && fabs(r - 0.0675) < 1e-15,
          "no pitch, no reduction: r is the drum radius (%g)", r);
    CHECK(cspr_tx_drum_ratio(0.0, 0.005, 3.0, &r) == CSPR_INVALID_INPUT, "zero radius refused");
    CHECK(cspr_tx_drum_ratio(0.0675, 0.005, NAN, &r) == CSPR_INVALID_INPUT, "NaN refused");
    /* (16): l = l0 - r q; 100 rad wind 2.25 m of cable in */
    cspr_robot_model md;
    model(&md);
    CHECK(fabs(cspr_tx_length(&md, 0, 100.0) - 7.75) < 1e-12, "l(100 rad) = %g m", cspr_tx_length(&md, 0, 100.0));
    CHECK(fabs(cspr_tx_angle(&md, 1, 11.0 - 0.45) - 20.0) < 1e-12, "q(l) = %g rad", cspr_tx_angle(&md, 1, 10.55));
    CHECK(fabs(cspr_tx_length_rate(&md, 0, 2.0) + 0.045) < 1e-15, "winding in at 2 rad/s shortens at 45 mm/s");
    CHECK(fabs(cspr_tx_angle_rate(&md, 0, -0.045) - 2.0) < 1e-12, "and back");
    CHECK(fabs(cspr_tx_torque(&md, 2, 1000.0) - 22.5) < 1e-12, "1000 N on the drum: 22.5 N m at the motor");
    CHECK(fabs(cspr_tx_tension(&md, 2, 22.5) - 1000.0) < 1e-9, "and back");
}

static void test_round_trip_and_homing(void)
{
    cspr_robot_model md;
    model(&md);
    double q[3], L[3], q2[3];
    for (int k = 0; k < 1000; ++k) {
        for (int i = 0; i < 3; ++i) q[i] = uniform(-500.0, 500.0);
        cspr_tx_lengths(&md, q, L);
        cspr_tx_angles(&md, L, q2);
        for (int i = 0; i < 3; ++i) CHECK(fabs(q2[i] - q[i]) < 1e-9, "round trip %g -> %g", q[i], q2[i]);
    }
    /* homing: motors at q while the cables are surveyed at L -> l0 = L + r q, and (16) then gives L back */
    const double qh[3] = {12.0, -3.0, 0.5}, Lh[3] = {6.2, 7.9, 5.05};
    CHECK(cspr_tx_home(&md, qh, Lh) == CSPR_OK, "home");
    for (int i = 0; i < 3; ++i) {
        CHECK(fabs(md.l0[i] - (Lh[i] + 0.0225 * qh[i])) < 1e-12, "l0[%d] = %g", i, md.l0[i]);
        CHECK(fabs(cspr_tx_length(&md, i, qh[i]) - Lh[i]) < 1e-12, "l(q_home) = L_surveyed");
    }
    const double bad[3] = {0.0, NAN, 0.0};
    const double l0_before = md.l0[0];
    CHECK(cspr_tx_home(&md, bad, Lh) == CSPR_INVALID_INPUT && md.l0[0] == l0_before, "NaN homing refused, no change");
    CHECK(cspr_tx_lengths(NULL, q, L) == CSPR_INVALID_INPUT, "NULL refused");
}

int main(void)
{
    test_hand_values();
    test_round_trip_and_homing();
    return test_summary();
}
