/* Drive I/O of the simulated plant. See cspr/drive_io_sim.h. */
#include "cspr/drive_io_sim.h"

#include <math.h>
#include <string.h>

#include "minmax.h"
#include "rotation.h"

static const char *const DRIVE_FAULT_NAMES[CSPR_DRIVE_FAULT_COUNT] = {"stale", "drive", "comm"};

const char *cspr_drive_fault_name(int k)
{
    return (k >= 0 && k < CSPR_DRIVE_FAULT_COUNT) ? DRIVE_FAULT_NAMES[k] : "unknown";
}

cspr_status cspr_drive_io_sim_init(cspr_drive_io_sim *d, const cspr_robot_model *plant_model, const double x0[6],
                                   const double t0[], int n_substeps, double dt)
{
    if (!d || !plant_model || !(dt > 0.0) || !isfinite(dt)) return CSPR_INVALID_INPUT;
    memset(d, 0, sizeof *d);
    const cspr_status st = cspr_plant_init(&d->plant, plant_model, x0, t0, n_substeps);
    if (st != CSPR_OK) return st;
    d->dt = dt;
    d->mass_target = plant_model->mass;
    return CSPR_OK;
}

cspr_status cspr_drive_io_sim_set_mass(cspr_drive_io_sim *d, double mass, double ramp_s)
{
    if (!d || !(mass > 0.0) || !isfinite(mass) || !(ramp_s > 0.0) || !isfinite(ramp_s)) return CSPR_INVALID_INPUT;
    d->mass_target = mass;
    d->mass_rate = fabs(mass - d->plant.model.mass) / ramp_s;
    return CSPR_OK;
}

void cspr_drive_measurement_angles(cspr_drive_measurement *m)
{
    if (!m->angles_deferred) return;
    euler_xyz_from_matrix(m->rotation, m->pose + 3);
    m->angles_deferred = 0;
}

static cspr_status sim_read(void *ctx, cspr_drive_measurement *out)
{
    cspr_drive_io_sim *d = ctx;
    const cspr_plant *p = &d->plant;
    const int m = p->model.m;
    ++d->reads;
    out->m = m;
    if (d->cached_at != d->writes + 1) {
        cspr_plant_encoders(p, d->cached_q);
        cspr_plant_pose_R(p, d->cached_pose, d->cached_pose_rate, d->cached_R); /* angles deferred */
        d->cached_at = d->writes + 1;
    }
    memcpy(out->q, d->cached_q, sizeof(double) * (size_t)m);
    memcpy(out->qd, p->qd, sizeof(double) * (size_t)m);
    memcpy(out->tension, p->tension, sizeof(double) * (size_t)m);
    out->tension_valid = 1;
    out->faults = 0;
    out->stale = 0;
    out->seq = d->writes + 1;
    out->pose_valid = 1;
    memcpy(out->pose, d->cached_pose, sizeof out->pose);
    memcpy(out->pose_rate, d->cached_pose_rate, sizeof out->pose_rate);
    out->rotation_valid = 1;
    memcpy(out->rotation, d->cached_R, sizeof out->rotation);
    out->angles_deferred = 1;
    out->length_valid = 1;
    memcpy(out->length, p->length, sizeof(double) * (size_t)m);
    out->slack_mask = p->slack_mask;
    return CSPR_OK;
}

static cspr_status sim_write(void *ctx, const cspr_drive_command *cmd)
{
    cspr_drive_io_sim *d = ctx;
    for (int i = 0; i < d->plant.model.m; ++i)
        if (!isfinite(cmd->torque[i])) return CSPR_INVALID_INPUT; /* refused before anything changes */
    ++d->writes;
    d->plant.brake = cmd->brake ? 1 : 0;
    /* the payload (a gripper takes or releases it) changes the true mass progressively */
    d->plant.model.mass = cspr_ramp_toward(d->plant.model.mass, d->mass_target, d->mass_rate * d->dt);
    return cspr_plant_step(&d->plant, cmd->torque, d->dt);
}

static void sim_report(void *ctx, cspr_drive_report *out)
{
    const cspr_drive_io_sim *d = ctx;
    memset(out, 0, sizeof *out);
    out->reads = d->reads;
    out->writes = d->writes;
    out->samples = d->writes; /* every write produces the next state */
    out->slack_events = d->plant.slack_events;
}

cspr_drive_io cspr_drive_io_sim_io(cspr_drive_io_sim *d)
{
    const cspr_drive_io io = {d, sim_read, sim_write, sim_report};
    return io;
}
