/* Drive I/O implemented by the simulated plant (cspr/plant.h): write applies the torques for one control period
 * dt and advances the plant; read returns the encoder angles (quantised), the motor speeds, the cable tensions
 * (tension_valid = 1, as if the drives had load cells) and the simulation's truth for supervision and logs (pose,
 * geometric lengths, slack). The simulated world's payload (picked or placed) is set here too: it is the plant's
 * business, not the controller's. Real-time safe after init. */
#ifndef CSPR_DRIVE_IO_SIM_H
#define CSPR_DRIVE_IO_SIM_H

#include "cspr/drive_io.h"
#include "cspr/plant.h"

typedef struct {
    cspr_plant plant;
    double dt;              /* control period [s]: one write advances the plant by dt */
    double mass_target;     /* plant mass being ramped to [kg] */
    double mass_rate;       /* its ramp rate [kg/s] */
    int64_t reads, writes;
    /* the derived part of the last measurement (quantised encoders, pose from the quaternion: trig and floor), kept
     * for the writes count it was computed at: the control step reads the same state twice (after its write, for
     * the supervisor, and at the next tick's start) and only a write changes it */
    int64_t cached_at;      /* writes + 1 when the cache below is valid, 0: none */
    double cached_q[CSPR_MAX_CABLES], cached_pose[6], cached_pose_rate[6], cached_R[9];
} cspr_drive_io_sim;

/* The plant at rest at pose x0 [m, rad] holding tensions t0 [N] (cspr_plant_init), stepped by dt [s] per write. */
cspr_status cspr_drive_io_sim_init(cspr_drive_io_sim *d, const cspr_robot_model *plant_model, const double x0[6],
                                   const double t0[], int n_substeps, double dt);

/* The drive I/O interface of d (d must outlive it and not move). */
cspr_drive_io cspr_drive_io_sim_io(cspr_drive_io_sim *d);

/* The simulated world's mass [kg] (platform + payload), reached by a linear ramp over ramp_s [s] (> 0) from the
 * present one, one control period per write. CSPR_INVALID_INPUT unless mass > 0 and finite. */
cspr_status cspr_drive_io_sim_set_mass(cspr_drive_io_sim *d, double mass, double ramp_s);

#endif
