/* The safety supervisor: each stop reason, latched once, and what the control step does about it. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cspr/controller.h"
#include "cspr/drive_io_ring.h"
#include "cspr/sim.h"
#include "cspr/supervisor.h"
#include "test_support.h"

static void test_each_stop_reason(void)
{
    cspr_supervisor sv;
    const cspr_supervisor_config bad = {0.0};
    CHECK(cspr_supervisor_init(&sv, &bad) == CSPR_INVALID_INPUT, "threshold 0 refused");
    const cspr_supervisor_config cfg = {0.05};
    CHECK(cspr_supervisor_init(&sv, &cfg) == CSPR_OK, "init");
    /* TD failure: raised once, counted every tick */
    CHECK(cspr_supervisor_check_controller(&sv, CSPR_CTRL_FAULT_TORQUE_LIMIT) == 0 && sv.torque_limit_ticks == 1,
          "torque limit: counted, no stop");
    CHECK(cspr_supervisor_check_controller(&sv, CSPR_CTRL_FAULT_TD_FAILED | CSPR_CTRL_FAULT_PID_DROPPED) ==
              CSPR_STOP_TD_FAILURE,
          "TD failure stops");
    CHECK(cspr_supervisor_check_controller(&sv, CSPR_CTRL_FAULT_TD_FAILED) == 0 && sv.td_failures == 2,
          "latched: raised once, %lld ticks counted", (long long)sv.td_failures);
    /* tracking error: on the measured pose, skipped without one */
    cspr_drive_measurement m;
    memset(&m, 0, sizeof m);
    const double x_d[6] = {1.0, 2.0, 3.0, 0.0, 0.0, 0.0};
    m.pose[0] = 1.0;
    m.pose[1] = 2.0;
    m.pose[2] = 3.0 - 0.06;
    CHECK(cspr_supervisor_check_motion(&sv, x_d, &m) == 0 && sv.last_err_pos == 0.0, "no pose measured: no check");
    m.pose_valid = 1;
    m.pose[2] = 3.0 - 0.049;
    CHECK(cspr_supervisor_check_motion(&sv, x_d, &m) == 0 && fabs(sv.last_err_pos - 0.049) < 1e-12, "49 mm: fine");
    m.pose[2] = 3.0 - 0.051;
    CHECK(cspr_supervisor_check_motion(&sv, x_d, &m) == CSPR_STOP_TRACKING_ERROR, "51 mm: stop");
    CHECK(cspr_supervisor_check_motion(&sv, x_d, &m) == 0, "latched");
    /* drives: a failed read or fault bits */
    memset(&m, 0, sizeof m);
    CHECK(cspr_supervisor_check_drives(&sv, CSPR_OK, &m) == 0 && sv.drive_fault_ticks == 0, "healthy drives");
    m.faults = CSPR_DRIVE_FAULT_STALE;
    CHECK(cspr_supervisor_check_drives(&sv, CSPR_OK, &m) == CSPR_STOP_DRIVE_FAULT && sv.drive_faults == 1,
          "stale samples stop");
    m.faults = 0;
    CHECK(cspr_supervisor_check_drives(&sv, CSPR_INVALID_INPUT, &m) == 0 && sv.drive_fault_ticks == 2,
          "a failed read: counted, latched already");
    /* requested: a stop but not a fault */
    CHECK(cspr_supervisor_request_stop(&sv) == CSPR_STOP_REQUESTED, "requested");
    CHECK(sv.stop_reasons == (CSPR_STOP_TD_FAILURE | CSPR_STOP_TRACKING_ERROR | CSPR_STOP_DRIVE_FAULT | CSPR_STOP_REQUESTED),
          "all four latched: %d", sv.stop_reasons);
    CHECK(cspr_supervisor_faults(&sv) == CSPR_STOP_FAULTS && !(CSPR_STOP_FAULTS & CSPR_STOP_REQUESTED),
          "the faults are the three that need a reset");
    cspr_supervisor_clear(&sv);
    CHECK(sv.stop_reasons == 0 && sv.td_failures == 2, "clear forgets the reasons, keeps the counters");
    CHECK(cspr_supervisor_request_stop(&sv) == CSPR_STOP_REQUESTED && cspr_supervisor_faults(&sv) == 0,
          "a requested stop alone is no fault");
    const char *names[] = {"td_failure", "tracking_error", "requested", "drive_fault"};
    for (int k = 0; k < CSPR_STOP_COUNT; ++k) CHECK(strcmp(cspr_stop_reason_name(k), names[k]) == 0, "name %d", k);
    CHECK(strcmp(cspr_stop_reason_name(CSPR_STOP_COUNT), "unknown") == 0, "past the end");
    CHECK(fabs(cspr_orientation_error((const double[]){0.1, 0, 0}, (const double[]){0.1, 0, 0.02}) - 0.02) < 1e-9,
          "orientation error of a 20 mrad yaw");
}

static cspr_sim *hold_sim(double x)
{
    cspr_robot_model md;
    test_cogiro_model(&md);
    cspr_controller_config cc;
    cspr_controller_default_config(&cc);
    cspr_sim_config sc;
    cspr_sim_default_config(&sc);
    const double wp[2][6] = {{0, 0, 2, 0, 0, 0}, {x, 0, 2, 0, 0, 0}};
    const cspr_traj_limits lim = {0.5, 0.5, 0.3, 0.3, 0.0};
    cspr_trajectory tr;
    cspr_trajectory_plan(&tr, wp, 2, &lim);
    cspr_sim *s = malloc(sizeof *s);
    CHECK(cspr_sim_init(s, &md, &cc, &md, &sc, &tr) == CSPR_OK, "sim init");
    return s;
}

/* In the control step: a tracking error stops on the path (ramp down), a drive fault engages the brakes. */
static void test_step_reactions(void)
{
    cspr_sim *s = hold_sim(0.5);
    s->sup.cfg.max_position_error_m = 2e-5; /* 20 um: the motion's own lag (same-tick error, < 0.1 mm) trips it */
    cspr_sim_start(s);
    int k = 0;
    for (; k < 4000 && !s->sup.stop_reasons; ++k) cspr_sim_step(s, NULL);
    CHECK(s->sup.stop_reasons == CSPR_STOP_TRACKING_ERROR && s->phase == CSPR_MOTION_RAMP_DOWN && !s->brake,
          "tracking error after %d ticks: controlled stop (phase %d)", k, s->phase);
    cspr_sim_resume(s);
    CHECK(s->phase == CSPR_MOTION_RAMP_DOWN, "no resume before a reset");
    for (k = 0; k < 2000 && s->phase != CSPR_MOTION_HOLD; ++k) cspr_sim_step(s, NULL);
    CHECK(s->phase == CSPR_MOTION_HOLD && s->sigma_dot == 0.0, "stopped on the path after %d ticks", k);
    free(s);

    /* external drives that never answer: the first step raises the drive fault and brakes */
    s = hold_sim(0.5);
    cspr_drive_io_ring *ring = malloc(sizeof *ring);
    cspr_drive_io_ring_init(ring, 8, 2);
    const cspr_drive_io io = cspr_drive_io_ring_io(ring);
    cspr_sim_attach_drives(s, &io);
    cspr_sim_start(s);
    cspr_sim_sample smp;
    cspr_sim_step(s, &smp);
    CHECK((s->sup.stop_reasons & CSPR_STOP_DRIVE_FAULT) && s->brake && s->phase == CSPR_MOTION_HOLD,
          "no drive sample: drive fault, brakes (reasons %d)", s->sup.stop_reasons);
    cspr_drive_command cmd;
    CHECK(cspr_drive_ring_pop_command(ring, &cmd) && cmd.brake == 1, "the brake command reached the ring");
    CHECK(smp.err_pos == 0.0 && smp.t_sim[0] == 0.0, "no pose, no tensions measured: none logged");
    /* samples arrive (the drives hold the start pose): after a reset the loop runs on them */
    cspr_drive_sample ds;
    memset(&ds, 0, sizeof ds);
    ds.seq = 1;
    for (int i = 0; i < 8; ++i) ds.q[i] = 0.0; /* homed at the start pose: l0 = L there, q = 0 (no stretch) */
    cspr_drive_ring_push_measurement(ring, &ds);
    cspr_sim_brake(s, 0);
    cspr_sim_clear_faults(s);
    cspr_sim_step(s, &smp);
    CHECK(s->sup.stop_reasons == 0 && !s->brake, "fresh sample, reset: running (reasons %d)", s->sup.stop_reasons);
    CHECK(cspr_drive_ring_pop_command(ring, &cmd) && cmd.brake == 0 && cmd.torque[0] > 0.0 && isfinite(cmd.torque[0]),
          "a torque command went out (%g N m)", cmd.torque[0]);
    /* and with no further sample the ring goes stale (more than 2 stale ticks) -> drive fault again */
    for (k = 0; k < 10 && !(s->sup.stop_reasons & CSPR_STOP_DRIVE_FAULT); ++k) cspr_sim_step(s, NULL);
    CHECK((s->sup.stop_reasons & CSPR_STOP_DRIVE_FAULT) && s->brake, "stale drives stop the loop after %d ticks", k);
    free(ring);
    free(s);
}

/* The step reuses the desired state it evaluated at the end of the previous tick, and takes acos of the orientation
 * error only on a new smallest cosine: every logged x_d, xd_d, xdd_d is a fresh evaluation at that tick's sigma and
 * rate, err_ori the error between the logged poses (to 1e-8 rad: it comes from the rotation matrices), and
 * err_ori_max is the largest per-tick error, bit for bit, also across a new trajectory. */
static void test_step_reuse_is_exact(void)
{
    cspr_robot_model md;
    test_cogiro_model(&md);
    cspr_controller_config cc;
    cspr_controller_default_config(&cc);
    cspr_sim_config sc;
    cspr_sim_default_config(&sc);
    const double wp[2][6] = {{0, 0, 2, 0, 0, 0}, {0.3, -0.1, 2.2, 0.05, -0.03, 0.1}}; /* [m, rad] */
    const cspr_traj_limits lim = {0.5, 0.5, 0.3, 0.3, 0.0};
    cspr_trajectory tr;
    cspr_trajectory_plan(&tr, wp, 2, &lim);
    cspr_sim *s = malloc(sizeof *s);
    CHECK(cspr_sim_init(s, &md, &cc, &md, &sc, &tr) == CSPR_OK, "sim init");
    cspr_sim_start(s);
    double ori_max = 0.0, ori_dev = 0.0;
    int exact = 1, ticks = 0;
    for (int pass = 0; pass < 2; ++pass) {
        for (int k = 0; k < 6000 && !cspr_sim_finished(s); ++k, ++ticks) {
            const double sigma = s->sigma, rate = s->sigma_dot, rate_dot = s->sigma_ddot;
            cspr_sim_sample smp;
            cspr_sim_step(s, &smp);
            double x[6], v[6], a[6];
            cspr_trajectory_eval(&s->traj, sigma, x, v, a);
            for (int j = 0; j < 6; ++j) {
                exact &= smp.x_d[j] == x[j] && smp.xd_d[j] == v[j] * rate;
                exact &= smp.xdd_d[j] == a[j] * rate * rate + v[j] * rate_dot;
            }
            /* the step takes the error from the rotation matrices (the controller's R(x_d), the plant's R), not
             * from the Euler angles again: the same angle up to their rounding (acos near 1 magnifies it) */
            const double ori_euler = cspr_orientation_error(smp.x_d + 3, smp.x + 3);
            exact &= fabs(smp.err_ori - ori_euler) <= 1e-8; /* measured: 4e-10 */
            ori_dev = fmax(ori_dev, fabs(smp.err_ori - ori_euler));
            ori_max = fmax(ori_max, smp.err_ori);
        }
        /* a new trajectory back to the start: the reused state must not outlive the old one */
        const double back[2][6] = {{0.3, -0.1, 2.2, 0.05, -0.03, 0.1}, {0, 0, 2, 0, 0, 0}};
        cspr_trajectory_plan(&tr, back, 2, &lim);
        CHECK(pass == 1 || cspr_sim_load(s, &tr) == CSPR_OK, "load the way back");
        cspr_sim_start(s);
    }
    CHECK(exact, "%d ticks: logged desired states fresh evaluations, err_ori the supervisor's (within %.3g rad)",
          ticks, ori_dev);
    CHECK(ori_max > 1e-5 && s->stats.err_ori_max == ori_max, "err_ori_max %.17g rad is the largest tick's %.17g rad",
          s->stats.err_ori_max, ori_max);
    free(s);
}

int main(void)
{
    test_each_stop_reason();
    test_step_reactions();
    test_step_reuse_is_exact();
    return test_summary();
}
