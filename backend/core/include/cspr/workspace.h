/* Static wrench-feasible workspace on a horizontal grid: at each (x, y) of the grid, with the platform at height z
 * and orientation rpy, can admissible cable tensions hold the platform (and its payload) still?
 *
 * A grid point is feasible when the centroid tension distribution (CSPR_TD_CENTROID, see tension_distribution.h)
 * of the static wrench at pose (x, y, z, rpy) succeeds (status ok or degenerate). Points where the geometry is
 * degenerate (a cable of zero length), the pose is singular (rank W < 6) or the polygon walk does not close count
 * as infeasible. Cable length limits are not part of this test (wrench feasibility only).
 *
 * Grid: x_i = x_min + i (x_max - x_min) / (nx - 1) for i < nx - 1 and x_{nx-1} = x_max (numpy.linspace's
 * samples, bit for bit); nx == 1 samples x_min only. The same for y. Outputs are row-major with y outer:
 * element [j * nx + i] is the point (x_i, y_j).
 *
 * Real-time properties: no allocation (the caller owns the outputs), no I/O, no locks, bounded loops. Each row is
 * a continuous path, so the tension distribution is warm-started from one point to the next along it (cold at the
 * start of each row). The static wrench depends on the orientation only and is computed once.
 */
#ifndef CSPR_WORKSPACE_H
#define CSPR_WORKSPACE_H

#include <stdint.h>

#include "cspr/limits.h"
#include "cspr/status.h"

/* Largest grid side accepted (nx, ny in [1, CSPR_WORKSPACE_MAX_N]). */
#define CSPR_WORKSPACE_MAX_N 1024

/* The wrench-feasible workspace on an nx x ny grid at height z [m] and orientation rpy = (phi, theta, psi) [rad]
 * (XYZ Euler angles, R = Rx(phi) Ry(theta) Rz(psi)).
 *
 * a, b: frame exit points (base frame) and platform attachment points (platform frame), m x 3 row-major [m].
 * mass: total mass carried [kg] (platform + payload), >= 0, its centre at com (platform frame) [m].
 * gravity: gravity vector in the base frame [m/s^2]. t_min, t_max: per-cable tension bounds [N] (m each).
 * feasible: ny * nx bytes, 1 where feasible, 0 elsewhere.
 * margin: ny * nx, may be NULL: the tension margin min_k min(t_k - t_min_k, t_max_k - t_k) [N] of the centroid
 *         tensions, 0 where infeasible.
 * compute_ns: may be NULL: wall time of the whole call [ns] (also written on failure).
 *
 * Returns CSPR_OK when the grid was computed (whatever the fraction of feasible points);
 * CSPR_INVALID_INPUT for a NULL pointer, m outside [6, 16], nx or ny outside [1, CSPR_WORKSPACE_MAX_N], a
 * non-finite number, mass < 0, t_min >= t_max, x_min >= x_max when nx > 1 (x_min > x_max when nx == 1), the same
 * for y, or a problem the tension distribution refuses (e.g. a wrench beyond its magnitude bound); outputs are
 * untouched when the inputs are refused before the grid starts, zeroed when the tension distribution refuses;
 * CSPR_UNSUPPORTED when m != 8 (the centroid method needs a degree of redundancy of 2). */
cspr_status cspr_workspace_grid(const double *a, const double *b, int m, double mass, const double com[3],
                                const double gravity[3], const double *t_min, const double *t_max, double z,
                                const double rpy[3], double x_min, double x_max, int nx, double y_min, double y_max,
                                int ny, unsigned char *feasible, double *margin, int64_t *compute_ns);

#endif
