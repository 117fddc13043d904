/* The control step: drives (read) -> path-time scaled trajectory -> controller -> supervisor -> drives (write).
 * See cspr/sim.h. */
#include "cspr/sim.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "cspr/kinematics.h"
#include "minmax.h"

#define PI 3.14159265358979323846
#define GOVERNOR_TAU_S 0.05 /* time constant of the path rate following the governor's target [s] */

typedef struct {
    const char *name;
    int offset, length;
} field_t;

#define FIELD(f, n) {#f, (int)(offsetof(cspr_sim_sample, f) / sizeof(double)), n}
static const field_t FIELDS[] = {
    FIELD(t, 1), FIELD(sigma, 1), FIELD(phase, 1), FIELD(x_d, 6), FIELD(xd_d, 6), FIELD(xdd_d, 6), FIELD(x, 6),
    FIELD(xd, 6),
    FIELD(x_eval, 6), FIELD(f, 6), FIELD(f_ff, 6), FIELD(dx, 6), FIELD(t_cmd, CSPR_MAX_CABLES),
    FIELD(t_sim, CSPR_MAX_CABLES), FIELD(torque, CSPR_MAX_CABLES), FIELD(q_d, CSPR_MAX_CABLES),
    FIELD(q_meas, CSPR_MAX_CABLES), FIELD(td_status, 1), FIELD(faults, 1), FIELD(margin_lambda, 1),
    FIELD(margin_tension, 1), FIELD(n_vertices, 1), FIELD(vertices, 2 * CSPR_MAX_VERTICES), FIELD(centroid, 2),
    FIELD(err_pos, 1), FIELD(err_ori, 1), FIELD(ctrl_ns, 1), FIELD(slack_mask, 1),
};

int cspr_sim_sample_field(int index, const char **name, int *offset, int *length)
{
    if (index < 0 || index >= (int)(sizeof FIELDS / sizeof FIELDS[0])) return 0;
    *name = FIELDS[index].name;
    *offset = FIELDS[index].offset;
    *length = FIELDS[index].length;
    return 1;
}

void cspr_sim_default_config(cspr_sim_config *cfg)
{
    cfg->dt = 5e-4;
    cfg->n_substeps = 1; /* converged: 1, 2 and 4 substeps agree to 1 um on Table I (docs/control.md) */
    cfg->stop_time_s = 0.5;
    cfg->max_position_error_m = 0.05;
    cfg->estimate_bias = 1;
    cfg->governor_start_m = 0.005; /* nominal Table I stays below 0.3 mm, 300 kg with mismatch below 4 mm */
    cfg->governor_full_m = 0.02;
    cfg->governor_min_rate = 0.05;
}

/* Static-equilibrium tensions of a model at pose x (centroid TD). */
static cspr_status static_tensions(const cspr_robot_model *md, const double x[6], double *t)
{
    double W[6 * CSPR_MAX_CABLES], f[6];
    cspr_status st = cspr_wrench_matrix(&md->a[0][0], &md->b[0][0], md->m, x, W, NULL);
    if (st != CSPR_OK) return st;
    st = cspr_static_wrench(md->mass, md->com, x, md->gravity, f);
    if (st != CSPR_OK) return st;
    cspr_td_result r;
    st = cspr_td_solve(W, f, md->t_min, md->t_max, md->m, CSPR_TD_CENTROID, NULL, &r);
    if (!cspr_status_is_success(st)) return st == CSPR_DEGENERATE ? CSPR_OK : st;
    memcpy(t, r.tensions, sizeof(double) * (size_t)md->m);
    return CSPR_OK;
}

cspr_status cspr_sim_init(cspr_sim *s, const cspr_robot_model *ctrl_model, const cspr_controller_config *ctrl_cfg,
                          const cspr_robot_model *plant_model, const cspr_sim_config *cfg, const cspr_trajectory *traj)
{
    if (!s || !ctrl_model || !ctrl_cfg || !plant_model || !cfg || !traj || traj->n < 1) return CSPR_INVALID_INPUT;
    if (!(cfg->dt > 0.0) || !(cfg->stop_time_s > 0.0) || !(cfg->max_position_error_m > 0.0)) return CSPR_INVALID_INPUT;
    if (ctrl_model->m != plant_model->m) return CSPR_INVALID_INPUT;
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    s->traj = *traj;
    cspr_controller_config cc = *ctrl_cfg;
    cc.dt = cfg->dt;
    cspr_status st = cspr_controller_init(&s->ctrl, ctrl_model, &cc);
    if (st != CSPR_OK) return st;
    double x0[6], v0[6], a0[6], t_true[CSPR_MAX_CABLES], t_model[CSPR_MAX_CABLES];
    cspr_trajectory_eval(traj, 0.0, x0, v0, a0);
    st = static_tensions(plant_model, x0, t_true);
    if (st != CSPR_OK) return st;
    st = static_tensions(ctrl_model, x0, t_model);
    if (st != CSPR_OK) return st;
    st = cspr_drive_io_sim_init(&s->sim_drive, plant_model, x0, t_true, cfg->n_substeps, cfg->dt);
    if (st != CSPR_OK) return st;
    s->io = cspr_drive_io_sim_io(&s->sim_drive);
    const cspr_supervisor_config sup = {cfg->max_position_error_m};
    st = cspr_supervisor_init(&s->sup, &sup);
    if (st != CSPR_OK) return st;
    cspr_controller_reset(&s->ctrl, t_model);
    s->phase = CSPR_MOTION_HOLD;
    s->ctrl_mass_target = ctrl_model->mass;
    s->io.read(s->io.ctx, &s->meas);
    s->stats.min_margin_tmin = s->stats.min_margin_tmax = s->stats.min_sim_tension = INFINITY;
    s->ori_cos_min = 2.0;
    return CSPR_OK;
}

void cspr_sim_attach_drives(cspr_sim *s, const cspr_drive_io *io)
{
    s->io = *io;
    memset(&s->meas, 0, sizeof s->meas);
}

static void ramp(cspr_sim *s, double to, int phase)
{
    s->ramp_from = s->sigma_dot;
    s->ramp_to = to;
    s->ramp_elapsed = 0.0;
    s->phase = phase;
}

void cspr_sim_start(cspr_sim *s)
{
    /* at rest before the motion: the static wrench the model misses, from the measured tensions (when the drives
     * measure them), into the feedforward */
    if (s->cfg.estimate_bias && s->phase == CSPR_MOTION_HOLD && s->meas.tension_valid && !s->brake) {
        double x[6];
        cspr_sim_desired_pose(s, x);
        cspr_controller_estimate_bias(&s->ctrl, x, s->meas.tension);
    }
    /* the trajectory starts from rest at a waypoint and accelerates smoothly by itself: no ramp needed */
    s->phase = CSPR_MOTION_RUN;
    s->sigma_dot = 1.0;
    s->sigma_ddot = 0.0;
}

void cspr_sim_pause(cspr_sim *s)
{
    if (s->phase == CSPR_MOTION_RUN || s->phase == CSPR_MOTION_RAMP_UP) ramp(s, 0.0, CSPR_MOTION_RAMP_DOWN);
}

void cspr_sim_resume(cspr_sim *s)
{
    if (cspr_supervisor_faults(&s->sup)) return; /* faults need a reset */
    if (s->phase == CSPR_MOTION_HOLD || s->phase == CSPR_MOTION_RAMP_DOWN) ramp(s, 1.0, CSPR_MOTION_RAMP_UP);
}

/* Advance the path time: sigma_dot follows a raised-cosine ramp, so the desired acceleration stays continuous. */
static void advance_path(cspr_sim *s)
{
    const double dt = s->cfg.dt, T = s->cfg.stop_time_s;
    if (s->phase == CSPR_MOTION_RAMP_DOWN || s->phase == CSPR_MOTION_RAMP_UP) {
        const double tau0 = s->ramp_elapsed, tau1 = tau0 + dt;
        const double dv = s->ramp_to - s->ramp_from;
        if (tau1 >= T) {
            /* exact integral up to the end of the ramp, then the final rate */
            const double sig_ramp = s->ramp_from * (T - tau0) + dv * ((T - tau0) / 2.0 + T * sin(PI * tau0 / T) / (2.0 * PI));
            s->sigma += sig_ramp + s->ramp_to * (tau1 - T);
            s->sigma_dot = s->ramp_to;
            s->sigma_ddot = 0.0;
            s->phase = (s->ramp_to > 0.0) ? CSPR_MOTION_RUN : CSPR_MOTION_HOLD;
        } else {
            const double F1 = s->ramp_from * tau1 + dv * (tau1 / 2.0 - T * sin(PI * tau1 / T) / (2.0 * PI));
            const double F0 = s->ramp_from * tau0 + dv * (tau0 / 2.0 - T * sin(PI * tau0 / T) / (2.0 * PI));
            s->sigma += F1 - F0;
            s->sigma_dot = s->ramp_from + dv * (1.0 - cos(PI * tau1 / T)) / 2.0;
            s->sigma_ddot = dv * PI / (2.0 * T) * sin(PI * tau1 / T);
            s->ramp_elapsed = tau1;
        }
    } else if (s->phase == CSPR_MOTION_RUN) {
        /* the tracking governor: when the controller's own error estimate (J+ dq, what the motor angles say; no
         * pose sensor needed) exceeds governor_start_m, the path slows (down to governor_min_rate of its speed at
         * governor_full_m) so that the platform catches up instead of being left behind; the rate follows its target
         * through a first-order lag (GOVERNOR_TAU_S) so the desired velocity stays continuous */
        double target = 1.0;
        const double e0 = s->cfg.governor_start_m, e1 = s->cfg.governor_full_m;
        if (e0 > 0.0 && e1 > e0 && s->last_err_est > e0)
            target = cspr_dmax(s->cfg.governor_min_rate, 1.0 - (1.0 - s->cfg.governor_min_rate) *
                                                               cspr_dmin(1.0, (s->last_err_est - e0) / (e1 - e0)));
        const double rate = (target - s->sigma_dot) / GOVERNOR_TAU_S;
        s->sigma_ddot = rate;
        s->sigma_dot = cspr_dmin(1.0, cspr_dmax(0.0, s->sigma_dot + rate * dt));
        s->sigma += s->sigma_dot * dt;
        if (target < 1.0) ++s->stats.governor_ticks;
    } else {
        s->sigma_dot = s->sigma_ddot = 0.0;
    }
    const double total = cspr_trajectory_duration(&s->traj);
    if (s->sigma >= total) {
        s->sigma = total;
        if (s->phase != CSPR_MOTION_HOLD) {
            s->phase = CSPR_MOTION_HOLD;
            s->sigma_dot = s->sigma_ddot = 0.0;
        }
    }
}

void cspr_sim_desired_pose(const cspr_sim *s, double x[6])
{
    cspr_trajectory_eval(&s->traj, s->sigma, x, NULL, NULL);
}

cspr_status cspr_sim_load(cspr_sim *s, const cspr_trajectory *traj)
{
    if (!s || !traj || traj->n < 1) return CSPR_INVALID_INPUT;
    if (s->phase != CSPR_MOTION_HOLD) return CSPR_INVALID_INPUT;
    double here[6], start[6];
    cspr_sim_desired_pose(s, here);
    cspr_trajectory_eval(traj, 0.0, start, NULL, NULL);
    for (int j = 0; j < 6; ++j)
        if (!(fabs(here[j] - start[j]) <= 1e-6)) return CSPR_INVALID_INPUT;
    s->traj = *traj;
    s->sigma = s->sigma_dot = s->sigma_ddot = 0.0;
    s->phase = CSPR_MOTION_HOLD;
    s->next_valid = 0;
    return CSPR_OK;
}

void cspr_sim_hold_here(cspr_sim *s)
{
    double here[6];
    cspr_sim_desired_pose(s, here);
    const cspr_traj_limits lim = {1.0, 1.0, 1.0, 1.0, 0.0};
    const double wp[1][6] = {{here[0], here[1], here[2], here[3], here[4], here[5]}};
    cspr_trajectory_plan(&s->traj, wp, 1, &lim);
    s->sigma = s->sigma_dot = s->sigma_ddot = 0.0;
    s->phase = CSPR_MOTION_HOLD;
    s->next_valid = 0;
}

cspr_status cspr_sim_set_masses(cspr_sim *s, double ctrl_mass, double plant_mass)
{
    if (!(ctrl_mass > 0.0) || !(plant_mass > 0.0) || !isfinite(ctrl_mass) || !isfinite(plant_mass))
        return CSPR_INVALID_INPUT;
    s->ctrl_mass_target = ctrl_mass;
    s->ctrl_mass_rate = fabs(ctrl_mass - s->ctrl.model.mass) / CSPR_SIM_MASS_RAMP_S;
    return cspr_drive_io_sim_set_mass(&s->sim_drive, plant_mass, CSPR_SIM_MASS_RAMP_S);
}

void cspr_sim_clear_faults(cspr_sim *s)
{
    cspr_supervisor_clear(&s->sup);
    cspr_controller_reset(&s->ctrl, s->ctrl.t_last);
}

void cspr_sim_brake(cspr_sim *s, int on)
{
    s->brake = on ? 1 : 0; /* commanded to the drives at the next write */
    if (on) {
        /* the path stops where the brakes caught the platform: a later reset holds that pose, not one the path
         * would have reached meanwhile */
        s->phase = CSPR_MOTION_HOLD;
        s->sigma_dot = s->sigma_ddot = 0.0;
    }
}

int cspr_sim_finished(const cspr_sim *s)
{
    return s->phase == CSPR_MOTION_HOLD && s->sigma >= cspr_trajectory_duration(&s->traj);
}

/* The every-tick figures (cspr_sim_stats). */
static void update_stats(cspr_sim *s, const cspr_drive_measurement *ms, const double x_d[6],
                         const cspr_controller_output *out, double err_pos, double ori_cos, int ran)
{
    cspr_sim_stats *st = &s->stats;
    const cspr_robot_model *md = &s->ctrl.model;
    ++st->ticks;
    (void)x_d;
    if (ms->pose_valid) {
        ++st->err_ticks;
        st->err_pos_max = cspr_dmax(st->err_pos_max, err_pos);
        st->err_pos_sq_sum += err_pos * err_pos;
        if (ori_cos < s->ori_cos_min) {
            s->ori_cos_min = ori_cos;
            st->err_ori_max = cspr_dmax(st->err_ori_max, acos(ori_cos));
        }
    }
    if (ms->tension_valid)
        for (int i = 0; i < md->m; ++i) st->min_sim_tension = cspr_dmin(st->min_sim_tension, ms->tension[i]);
    if (ms->slack_mask) ++st->slack_ticks;
    if (out->faults & CSPR_CTRL_FAULT_PID_SCALED) ++st->pid_scaled_ticks;
    if (out->motor_side_scale > 0.0) ++st->motor_side_ticks;
    if (!ran) {
        s->have_t_prev = 0; /* brakes: the next controller tick starts a new sequence of steps */
        return;
    }
    for (int i = 0; i < md->m; ++i) {
        if (s->have_t_prev) st->max_tension_step = cspr_dmax(st->max_tension_step, fabs(out->tensions[i] - s->t_prev[i]));
        st->min_margin_tmin = cspr_dmin(st->min_margin_tmin, out->tensions[i] - md->t_min[i]);
        st->min_margin_tmax = cspr_dmin(st->min_margin_tmax, md->t_max[i] - out->tensions[i]);
        s->t_prev[i] = out->tensions[i];
    }
    s->have_t_prev = 1;
}

cspr_status cspr_sim_step(cspr_sim *s, cspr_sim_sample *sample)
{
    s->ctrl.model.mass = cspr_ramp_toward(s->ctrl.model.mass, s->ctrl_mass_target, s->ctrl_mass_rate * s->cfg.dt);
    /* 1. read the drives at t_k; without a trustworthy measurement the loop cannot be closed: brakes */
    cspr_drive_measurement meas;
    meas.rotation_valid = meas.angles_deferred = 0; /* a drive I/O that knows no rotation leaves them so */
    const cspr_status rst = s->io.read(s->io.ctx, &meas);
    if (cspr_supervisor_check_drives(&s->sup, rst, &meas)) cspr_sim_brake(s, 1);
    /* 2. the desired state at the path time of this same tick, sigma_k: the controller compares the measurement of
     * t_k with it, and the logged error is |p_d(sigma_k) - p(t_k)| (the path advances after the write) */
    cspr_controller_input in;
    double x[6], v[6], a[6];
    if (s->next_valid && s->next_sigma == s->sigma) {
        memcpy(x, s->next_x, sizeof x);
        memcpy(v, s->next_v, sizeof v);
        memcpy(a, s->next_a, sizeof a);
    } else {
        cspr_trajectory_eval(&s->traj, s->sigma, x, v, a);
    }
    for (int j = 0; j < 6; ++j) {
        in.x_d[j] = x[j];
        in.xd_d[j] = v[j] * s->sigma_dot;
        in.xdd_d[j] = a[j] * s->sigma_dot * s->sigma_dot + v[j] * s->sigma_ddot;
    }
    const int m = s->ctrl.model.m;
    memcpy(in.q_meas, meas.q, sizeof(double) * (size_t)m);
    in.integrate = 1;
    const double t_k = s->t;
    const double sigma_k = s->sigma;
    const int phase_k = s->phase;
    /* 3. the controller */
    cspr_controller_output out;
    cspr_status st = CSPR_OK;
    const int ran = !s->brake;
    if (s->brake) {
        /* brakes on: the controller is not run; report the held tensions, no torque */
        memset(&out, 0, sizeof out);
        for (int j = 0; j < 6; ++j) out.x_eval[j] = in.x_d[j];
        for (int i = 0; i < m; ++i) out.tensions[i] = s->ctrl.t_last[i];
    } else {
        st = cspr_controller_step(&s->ctrl, &in, &out);
    }
    /* 4. the supervisor: a TD failure stops the motion smoothly on the path */
    if (cspr_supervisor_check_controller(&s->sup, out.faults)) cspr_sim_pause(s);
    /* 5. write the drives (the simulated plant advances by dt), then the path time */
    cspr_drive_command cmd;
    cmd.m = m;
    memcpy(cmd.torque, out.torque, sizeof(double) * (size_t)m);
    cmd.brake = s->brake;
    cmd.tick = s->tick;
    const cspr_status pst = s->io.write(s->io.ctx, &cmd);
    s->last_err_est = ran ? sqrt(out.dx[0] * out.dx[0] + out.dx[1] * out.dx[1] + out.dx[2] * out.dx[2]) : 0.0;
    advance_path(s);
    s->t += s->cfg.dt;
    ++s->tick;
    /* 6. the state that command produced (t_k+1) against the desired pose of sigma_k+1: a large tracking error stops
     * the motion smoothly on the path */
    s->io.read(s->io.ctx, &s->meas);
    cspr_trajectory_eval(&s->traj, s->sigma, s->next_x, s->next_v, s->next_a);
    s->next_sigma = s->sigma;
    s->next_valid = 1;
    if (cspr_supervisor_check_motion(&s->sup, s->next_x, &s->meas)) cspr_sim_pause(s);
    s->last_ctrl_ns = out.compute_ns;
    memcpy(s->last_tp, out.tp, sizeof s->last_tp);
    memcpy(s->last_nullspace, out.nullspace, sizeof s->last_nullspace);
    /* the same-tick error of the measurement the controller used */
    double err_pos = 0.0, ori_cos = 1.0;
    if (meas.pose_valid) {
        const double ep[3] = {in.x_d[0] - meas.pose[0], in.x_d[1] - meas.pose[1], in.x_d[2] - meas.pose[2]};
        err_pos = sqrt(ep[0] * ep[0] + ep[1] * ep[1] + ep[2] * ep[2]);
        /* from the rotation matrices both sides already hold when they can (six sincos less a tick) */
        if (meas.rotation_valid && out.R_d_valid) {
            ori_cos = cspr_rotation_cos(out.R_d, meas.rotation);
        } else {
            cspr_drive_measurement_angles(&meas);
            ori_cos = cspr_orientation_cos(in.x_d + 3, meas.pose + 3);
        }
    }
    update_stats(s, &meas, in.x_d, &out, err_pos, ori_cos, ran);
    if (sample) {
        /* one row = tick k: the measurement of t_k, the desired state of sigma_k and the command computed from them
         * (applied over [t_k, t_k+1]) */
        cspr_drive_measurement_angles(&meas); /* the logged pose needs them */
        const cspr_drive_measurement *ms = &meas;
        memset(sample, 0, sizeof *sample);
        sample->t = t_k;
        sample->sigma = sigma_k;
        sample->phase = phase_k;
        for (int j = 0; j < 6; ++j) {
            sample->x_d[j] = in.x_d[j];
            sample->xd_d[j] = in.xd_d[j];
            sample->xdd_d[j] = in.xdd_d[j];
            sample->x[j] = ms->pose[j];
            sample->xd[j] = ms->pose_rate[j];
            sample->x_eval[j] = out.x_eval[j];
            sample->f[j] = out.f[j];
            sample->f_ff[j] = out.f_ff[j];
            sample->dx[j] = out.dx[j];
        }
        for (int i = 0; i < m; ++i) {
            sample->t_cmd[i] = out.tensions[i];
            sample->t_sim[i] = ms->tension_valid ? ms->tension[i] : 0.0;
            sample->torque[i] = out.torque[i];
            sample->q_d[i] = out.q_d[i];
            sample->q_meas[i] = in.q_meas[i];
        }
        sample->td_status = out.td_status;
        sample->faults = out.faults;
        sample->margin_lambda = out.margin_lambda;
        sample->margin_tension = out.margin_tension;
        sample->n_vertices = out.n_vertices;
        memcpy(sample->vertices, out.vertices, sizeof(double) * 2 * (size_t)out.n_vertices);
        sample->centroid[0] = out.centroid[0];
        sample->centroid[1] = out.centroid[1];
        sample->err_pos = err_pos;
        sample->err_ori = meas.pose_valid ? acos(ori_cos) : 0.0; /* acos(1) = 0 exactly */
        sample->ctrl_ns = (double)out.compute_ns;
        sample->slack_mask = ms->slack_mask;
    }
    if (pst != CSPR_OK) return pst;
    return st;
}

int64_t cspr_sim_run(cspr_sim *s, int64_t n, int64_t hold_ticks, int log_every, double *log, int64_t log_capacity,
                     int64_t *n_logged, int64_t *tick_ns)
{
    int64_t logged = 0, k = 0;
    cspr_sim_sample smp;
    for (; k < n; ++k) {
        const int want = log && log_every > 0 && (k % log_every == 0) && logged < log_capacity;
        cspr_sim_step(s, want ? &smp : NULL); /* the sample is only filled when it is logged */
        if (tick_ns) tick_ns[k] = s->last_ctrl_ns;
        if (want) {
            memcpy(log + logged * CSPR_SIM_SAMPLE_DOUBLES, &smp, sizeof smp);
            ++logged;
        }
        /* the count of ticks at rest survives across calls, so a run in chunks holds as long as one call */
        s->finished_ticks = cspr_sim_finished(s) ? s->finished_ticks + 1 : 0;
        if (s->finished_ticks > hold_ticks) {
            ++k;
            break;
        }
    }
    if (n_logged) *n_logged = logged;
    return k;
}
