/* Drive I/O: the simulated drives give exactly the plant's trajectory; the ring drives keep the latest sample and
 * count stale ticks. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cspr/drive_io_ring.h"
#include "cspr/drive_io_sim.h"
#include "test_support.h"

/* The same torque sequence through the drive I/O and straight into a plant: bit-identical states. */
static void test_sim_matches_plant(void)
{
    cspr_robot_model md;
    test_cogiro_model(&md);
    const double x0[6] = {0.3, -0.2, 2.1, 0.01, -0.02, 0.03};
    double t0[8];
    for (int i = 0; i < 8; ++i) t0[i] = 400.0 + 10.0 * i; /* not an equilibrium: the platform moves */
    const double dt = 5e-4;
    cspr_plant direct;
    cspr_drive_io_sim *sim = malloc(sizeof *sim);
    CHECK(cspr_plant_init(&direct, &md, x0, t0, 2) == CSPR_OK, "plant init");
    CHECK(cspr_drive_io_sim_init(sim, &md, x0, t0, 2, dt) == CSPR_OK, "sim drive init");
    const cspr_drive_io io = cspr_drive_io_sim_io(sim);
    cspr_drive_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.m = 8;
    int same = 1;
    cspr_drive_measurement meas;
    for (int k = 0; k < 4000; ++k) {
        for (int i = 0; i < 8; ++i) cmd.torque[i] = 0.0225 * 450.0 + 3.0 * sin(0.01 * k + i);
        CHECK(io.read(io.ctx, &meas) == CSPR_OK, "read");
        /* the control step reads the same state twice (after its write and at the next tick's start): the second
         * read of an unchanged plant (served from the drives' cache) is the first, bit for bit */
        cspr_drive_measurement again;
        CHECK(io.read(io.ctx, &again) == CSPR_OK, "second read");
        /* the simulation defers the Euler angles to whoever reads them: derived from the rotation they carry */
        same &= meas.angles_deferred && meas.rotation_valid;
        cspr_drive_measurement_angles(&meas);
        cspr_drive_measurement_angles(&again);
        same &= !meas.angles_deferred;
        same &= memcmp(again.q, meas.q, 8 * sizeof again.q[0]) == 0 && memcmp(again.pose, meas.pose, sizeof again.pose) == 0;
        same &= memcmp(again.pose_rate, meas.pose_rate, sizeof again.pose_rate) == 0 && again.seq == meas.seq;
        double enc[8], x[6], xd[6];
        cspr_plant_encoders(&direct, enc);
        cspr_plant_pose(&direct, x, xd);
        same &= memcmp(enc, meas.q, sizeof enc) == 0 && memcmp(direct.qd, meas.qd, sizeof enc) == 0;
        same &= memcmp(direct.tension, meas.tension, sizeof enc) == 0 && memcmp(x, meas.pose, sizeof x) == 0;
        same &= memcmp(xd, meas.pose_rate, sizeof xd) == 0;
        same &= memcmp(direct.length, meas.length, sizeof enc) == 0 && meas.slack_mask == direct.slack_mask;
        CHECK(io.write(io.ctx, &cmd) == CSPR_OK, "write");
        cspr_plant_step(&direct, cmd.torque, dt);
    }
    CHECK(same, "drive I/O measurements are the plant's, bit for bit, over 4000 ticks");
    CHECK(memcmp(&direct, &sim->plant, sizeof direct) == 0, "final plant states identical");
    CHECK(meas.tension_valid && meas.pose_valid && meas.length_valid && !meas.stale && meas.faults == 0,
          "the simulation measures tensions and pose");
    double moved = 0.0;
    for (int j = 0; j < 3; ++j) moved = fmax(moved, fabs(meas.pose[j] - x0[j]));
    CHECK(moved > 1e-3, "the platform moved (%g m): the comparison is not trivial", moved);
    /* the brakes hold the motors whatever the torque */
    double q_before[8];
    memcpy(q_before, sim->plant.q, sizeof q_before);
    cmd.brake = 1;
    for (int k = 0; k < 100; ++k) io.write(io.ctx, &cmd);
    CHECK(memcmp(q_before, sim->plant.q, sizeof q_before) == 0, "brakes hold the winches");
    /* a non-finite torque is refused, the plant unchanged */
    cmd.brake = 0;
    cmd.torque[3] = NAN;
    cspr_plant before = sim->plant;
    CHECK(io.write(io.ctx, &cmd) == CSPR_INVALID_INPUT && memcmp(&before, &sim->plant, sizeof before) == 0,
          "NaN torque refused");
    /* the payload ramps linearly to the new mass, 0.5 s at 2 kHz = 1000 writes */
    CHECK(cspr_drive_io_sim_set_mass(sim, md.mass + 100.0, 0.5) == CSPR_OK, "set mass");
    cmd.torque[3] = 0.0;
    for (int k = 0; k < 500; ++k) io.write(io.ctx, &cmd);
    CHECK(fabs(sim->plant.model.mass - (md.mass + 50.0)) < 1e-9, "half way after 0.25 s: %g kg", sim->plant.model.mass);
    for (int k = 0; k < 600; ++k) io.write(io.ctx, &cmd);
    CHECK(sim->plant.model.mass == md.mass + 100.0, "there after 0.5 s: %g kg", sim->plant.model.mass);
    CHECK(cspr_drive_io_sim_set_mass(sim, -1.0, 0.5) == CSPR_INVALID_INPUT, "negative mass refused");
    free(sim);
}

static cspr_drive_sample sample(int64_t seq, double q0)
{
    cspr_drive_sample s;
    memset(&s, 0, sizeof s);
    s.seq = seq;
    for (int i = 0; i < 8; ++i) {
        s.q[i] = q0 + i;
        s.qd[i] = 0.1 * i;
    }
    return s;
}

static void test_ring_latest_and_stale(void)
{
    cspr_drive_io_ring *d = malloc(sizeof *d);
    CHECK(cspr_drive_io_ring_init(d, 8, 3) == CSPR_OK, "init");
    CHECK(cspr_drive_io_ring_init(d, 17, 3) == CSPR_INVALID_INPUT, "m = 17 refused");
    cspr_drive_io_ring_init(d, 8, 3);
    const cspr_drive_io io = cspr_drive_io_ring_io(d);
    cspr_drive_measurement meas;
    CHECK(io.read(io.ctx, &meas) == CSPR_INVALID_INPUT && meas.stale && (meas.faults & CSPR_DRIVE_FAULT_COMM),
          "no sample yet: refused, comm fault");
    /* three samples arrive between two ticks: the control step sees only the newest */
    for (int k = 1; k <= 3; ++k) {
        const cspr_drive_sample s = sample(k, 10.0 * k);
        CHECK(cspr_drive_ring_push_measurement(d, &s), "push %d", k);
    }
    CHECK(io.read(io.ctx, &meas) == CSPR_OK && meas.seq == 3 && meas.q[0] == 30.0 && meas.q[7] == 37.0 && !meas.stale,
          "latest sample: seq %lld, q0 %g", (long long)meas.seq, meas.q[0]);
    CHECK(!meas.tension_valid && meas.faults == 0 && !meas.pose_valid, "no load cells, no pose from the drives");
    /* read again within the tick: same sample, still fresh (reads are idempotent) */
    CHECK(io.read(io.ctx, &meas) == CSPR_OK && meas.seq == 3 && !meas.stale, "idempotent read");
    cspr_drive_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.m = 8;
    cmd.tick = 1;
    cmd.torque[0] = 5.0;
    io.write(io.ctx, &cmd);
    /* ticks without a new sample: stale, and after more than 3 of them in a row the stale fault */
    for (int k = 0; k < 3; ++k) {
        io.read(io.ctx, &meas);
        CHECK(meas.stale && meas.seq == 3 && !(meas.faults & CSPR_DRIVE_FAULT_STALE), "stale tick %d, no fault yet", k);
        cmd.tick = 2 + k;
        io.write(io.ctx, &cmd);
    }
    io.read(io.ctx, &meas);
    cmd.tick = 5;
    io.write(io.ctx, &cmd);
    io.read(io.ctx, &meas);
    CHECK(meas.faults & CSPR_DRIVE_FAULT_STALE, "4 stale ticks > 3: stale fault (faults %d)", meas.faults);
    cspr_drive_report rep;
    io.report(io.ctx, &rep);
    CHECK(rep.stale_ticks == 4 && rep.max_stale_run == 4 && rep.samples == 3 && rep.writes == 5,
          "report: %lld stale, run %lld, %lld samples, %lld writes", (long long)rep.stale_ticks,
          (long long)rep.max_stale_run, (long long)rep.samples, (long long)rep.writes);
    /* a fresh sample clears the stale fault; a drive's own fault bit passes through */
    cspr_drive_sample s = sample(4, 1.0);
    s.faults = CSPR_DRIVE_FAULT_DRIVE;
    s.tension_valid = 1;
    s.tension[2] = 777.0;
    cspr_drive_ring_push_measurement(d, &s);
    io.read(io.ctx, &meas);
    CHECK(meas.faults == CSPR_DRIVE_FAULT_DRIVE && meas.tension_valid && meas.tension[2] == 777.0 && !meas.stale,
          "fresh sample: faults %d", meas.faults);
    io.write(io.ctx, &cmd);
    /* the bridge pops the newest command only */
    cspr_drive_command got;
    CHECK(cspr_drive_ring_pop_command(d, &got) && got.tick == 5 && got.torque[0] == 5.0, "newest command: tick %lld",
          (long long)got.tick);
    CHECK(!cspr_drive_ring_pop_command(d, &got), "nothing new");
    /* a non-finite torque never reaches the drives */
    cmd.torque[1] = INFINITY;
    CHECK(io.write(io.ctx, &cmd) == CSPR_INVALID_INPUT && !cspr_drive_ring_pop_command(d, &got), "inf refused");
    /* a full measurement ring drops (counted) and the consumer still gets the newest it holds */
    for (int k = 0; k < CSPR_DRIVE_RING_CAP + 5; ++k) {
        const cspr_drive_sample t = sample(100 + k, 0.0);
        cspr_drive_ring_push_measurement(d, &t);
    }
    CHECK(atomic_load(&d->meas_ring.dropped) == 5, "5 dropped");
    io.read(io.ctx, &meas);
    CHECK(meas.seq == 100 + CSPR_DRIVE_RING_CAP - 1, "newest kept: %lld", (long long)meas.seq);
    CHECK(strcmp(cspr_drive_fault_name(0), "stale") == 0 && strcmp(cspr_drive_fault_name(2), "comm") == 0 &&
              strcmp(cspr_drive_fault_name(3), "unknown") == 0,
          "drive fault names");
    free(d);
}

/* First-order hold between samples: q + qd k dt, k ticks since the sample, at most 4 here. */
static void test_ring_extrapolation(void)
{
    cspr_drive_io_ring *d = malloc(sizeof *d);
    cspr_drive_io_ring_init(d, 8, 3);
    CHECK(cspr_drive_io_ring_set_extrapolation(d, -1e-3, 4) == CSPR_INVALID_INPUT, "negative dt refused");
    CHECK(cspr_drive_io_ring_set_extrapolation(d, 5e-4, -1) == CSPR_INVALID_INPUT, "negative bound refused");
    CHECK(cspr_drive_io_ring_set_extrapolation(d, 5e-4, 4) == CSPR_OK, "dt 0.5 ms, at most 4 ticks");
    const cspr_drive_io io = cspr_drive_io_ring_io(d);
    const cspr_drive_sample s = sample(1, 10.0); /* q_i = 10 + i [rad], qd_i = 0.1 i [rad/s] */
    cspr_drive_ring_push_measurement(d, &s);
    cspr_drive_measurement meas;
    cspr_drive_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.m = 8;
    io.read(io.ctx, &meas);
    CHECK(meas.q[2] == 12.0 && meas.qd[2] == 0.2, "on the sample's tick: the sample (q2 %g)", meas.q[2]);
    for (int k = 1; k <= 6; ++k) {
        io.write(io.ctx, &cmd);
        io.read(io.ctx, &meas);
        const int kk = k < 4 ? k : 4;
        const double want = 12.0 + 0.2 * kk * 5e-4;
        CHECK(fabs(meas.q[2] - want) < 1e-12 && meas.qd[2] == 0.2, "tick %d: q2 %.9f, want %.9f", k, meas.q[2], want);
    }
    const cspr_drive_sample s2 = sample(2, 20.0);
    cspr_drive_ring_push_measurement(d, &s2);
    io.read(io.ctx, &meas);
    CHECK(meas.q[2] == 22.0, "a fresh sample: no extrapolation (q2 %g)", meas.q[2]);
    free(d);
}

int main(void)
{
    test_sim_matches_plant();
    test_ring_latest_and_stale();
    test_ring_extrapolation();
    return test_summary();
}
