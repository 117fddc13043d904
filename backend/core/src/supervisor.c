/* The safety supervisor: drive, controller and tracking checks, latched stop reasons. See cspr/supervisor.h. */
#include "cspr/supervisor.h"

#include <math.h>
#include <string.h>

#include "cspr/controller.h"
#include "cspr/kinematics.h"
#include "vec3.h"

static const char *const STOP_NAMES[CSPR_STOP_COUNT] = {"td_failure", "tracking_error", "requested", "drive_fault"};

const char *cspr_stop_reason_name(int k) { return (k >= 0 && k < CSPR_STOP_COUNT) ? STOP_NAMES[k] : "unknown"; }

cspr_status cspr_supervisor_init(cspr_supervisor *sv, const cspr_supervisor_config *cfg)
{
    if (!sv || !cfg || !(cfg->max_position_error_m > 0.0)) return CSPR_INVALID_INPUT;
    memset(sv, 0, sizeof *sv);
    sv->cfg = *cfg;
    return CSPR_OK;
}

/* Latch `bit`; return it if it is new. */
static int raise_once(cspr_supervisor *sv, int bit)
{
    if (sv->stop_reasons & bit) return 0;
    sv->stop_reasons |= bit;
    return bit;
}

int cspr_supervisor_check_drives(cspr_supervisor *sv, cspr_status read_status, const cspr_drive_measurement *m)
{
    sv->drive_faults = m->faults;
    if (read_status == CSPR_OK && m->faults == 0) return 0;
    ++sv->drive_fault_ticks;
    return raise_once(sv, CSPR_STOP_DRIVE_FAULT);
}

int cspr_supervisor_check_controller(cspr_supervisor *sv, int ctrl_faults)
{
    int raised = 0;
    if (ctrl_faults & CSPR_CTRL_FAULT_TD_FAILED) {
        ++sv->td_failures;
        raised |= raise_once(sv, CSPR_STOP_TD_FAILURE);
    }
    if (ctrl_faults & CSPR_CTRL_FAULT_TORQUE_LIMIT) ++sv->torque_limit_ticks;
    return raised;
}

int cspr_supervisor_check_motion(cspr_supervisor *sv, const double x_d[6], const cspr_drive_measurement *m)
{
    if (!m->pose_valid) {
        sv->last_err_pos = 0.0;
        return 0;
    }
    const double ep[3] = {x_d[0] - m->pose[0], x_d[1] - m->pose[1], x_d[2] - m->pose[2]};
    sv->last_err_pos = norm3(ep);
    if (sv->last_err_pos > sv->cfg.max_position_error_m) return raise_once(sv, CSPR_STOP_TRACKING_ERROR);
    return 0;
}

int cspr_supervisor_request_stop(cspr_supervisor *sv) { return raise_once(sv, CSPR_STOP_REQUESTED); }

int cspr_supervisor_faults(const cspr_supervisor *sv) { return sv->stop_reasons & CSPR_STOP_FAULTS; }

void cspr_supervisor_clear(cspr_supervisor *sv) { sv->stop_reasons = 0; }

double cspr_orientation_error(const double a[3], const double b[3]) { return acos(cspr_orientation_cos(a, b)); }

double cspr_orientation_cos(const double a[3], const double b[3])
{
    double Ra[9], Rb[9];
    cspr_rotation_xyz(a[0], a[1], a[2], Ra);
    cspr_rotation_xyz(b[0], b[1], b[2], Rb);
    return cspr_rotation_cos(Ra, Rb);
}

double cspr_rotation_cos(const double Ra[9], const double Rb[9])
{
    double tr = 0.0; /* trace(Ra^T Rb) */
    for (int i = 0; i < 9; ++i) tr += Ra[i] * Rb[i];
    double c = 0.5 * (tr - 1.0);
    return c > 1.0 ? 1.0 : (c < -1.0 ? -1.0 : c);
}
