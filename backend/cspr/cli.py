"""The ``cspr`` command line (also ``python -m cspr``).

Angles: ``--pose`` takes x y z [m] and phi theta psi in radians, or in degrees with ``--deg`` (XYZ Euler angles,
R = Rx(phi) Ry(theta) Rz(psi)).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cspr.robot import Robot, RobotConfigError
from cspr.settings import get_settings
from cspr.tension_distribution import distribute

log = logging.getLogger("cspr")


def _pose_radians(values: Sequence[float], degrees: bool) -> np.ndarray:
    pose = np.asarray(values, dtype=float)
    if degrees:
        pose[3:] = np.radians(pose[3:])
    return pose


def cmd_td(args: argparse.Namespace) -> int:
    """Tension distribution at one static pose."""
    robot = Robot.load(args.robot)
    if args.mass is not None:
        robot = robot.with_mass(args.mass)
    t_min = robot.t_min if args.tmin is None else np.full(robot.m, args.tmin)
    t_max = robot.t_max if args.tmax is None else np.full(robot.m, args.tmax)
    pose = _pose_radians(args.pose, args.deg)
    W = robot.wrench_matrix(pose)
    f = robot.static_wrench(pose, payload_mass=args.payload)
    r = distribute(W, f, t_min, t_max, method=args.method)
    if args.json:
        out = {
            "status": r.status,
            "message": r.message,
            "pose": pose.tolist(),
            "wrench": f.tolist(),
            "tensions_N": None if r.tensions is None else r.tensions.tolist(),
            "vertices": r.vertices.tolist(),
            "centroid": None if r.centroid is None else r.centroid.tolist(),
            "area_N2": r.area,
            "margin_tension_N": r.margin_tension,
            "compute_ns": r.compute_ns,
        }
        print(json.dumps(out, indent=2))
    else:
        deg = np.degrees(pose[3:])
        print(
            f"robot {robot.name}: m = {robot.m}, mass {robot.mass + args.payload:.3f} kg "
            f"(payload {args.payload:g} kg), t in [{t_min.min():g}, {t_max.max():g}] N"
        )
        print(f"pose [m, deg]: {pose[0]:.4f} {pose[1]:.4f} {pose[2]:.4f}  {deg[0]:.3f} {deg[1]:.3f} {deg[2]:.3f}")
        print(f"wrench f [N, N m]: {np.array2string(f, precision=3)}")
        print(f"method {args.method}: status {r.status} — {r.message}")
        if r.tensions is not None:
            print("tensions [N]: " + " ".join(f"{t:.3f}" for t in r.tensions))
            print(f"margin to the bounds: {r.margin_tension:.3f} N")
        if len(r.vertices):
            print(f"polygon: {len(r.vertices)} vertices (counter-clockwise, λ [N]), area {r.area:.3f} N²")
            for (x, y), (p, q) in zip(r.vertices, r.vertex_lines, strict=True):
                print(
                    f"  ({x:11.4f}, {y:11.4f})  on t{p // 2 + 1}={'min' if p % 2 else 'max'}, "
                    f"t{q // 2 + 1}={'min' if q % 2 else 'max'}"
                )
        if r.centroid is not None:
            print(f"centroid λ_c: ({r.centroid[0]:.4f}, {r.centroid[1]:.4f})")
        print(f"compute time: {r.compute_ns / 1000:.2f} µs (one cold call, includes nullspace)")
    if args.plot:
        from cspr.plotting import plot_polygon

        title = (
            f"{robot.name}, pose [{', '.join(f'{v:g}' for v in args.pose)}]"
            f"{' (m, deg)' if args.deg else ' (m, rad)'}, {robot.mass + args.payload:g} kg"
        )
        plot_polygon(r, t_min, t_max, args.plot, title=title)
        if not args.json:
            print(f"plot: {args.plot}")
    return 0 if r.ok else 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``cspr`` command."""
    p = argparse.ArgumentParser(prog="cspr", description="cspr: control software for cable-suspended parallel robots")
    p.add_argument("--log-level", default=None, help="DEBUG, INFO, WARNING (default: CSPR_LOG_LEVEL or INFO)")
    sub = p.add_subparsers(dest="command", required=True)
    td = sub.add_parser("td", help="tension distribution at a static pose (prints status, tensions, polygon)")
    td.add_argument("--robot", default="cogiro", help="robot name in shared/robots or a path to a .toml file")
    td.add_argument(
        "--pose",
        nargs=6,
        type=float,
        required=True,
        metavar=("X", "Y", "Z", "PHI", "THETA", "PSI"),
        help="platform pose: x y z [m] and XYZ Euler angles [rad, or deg with --deg]",
    )
    td.add_argument("--deg", action="store_true", help="the pose's angles are in degrees")
    td.add_argument("--mass", type=float, default=None, help="platform mass [kg] (default: the robot file's)")
    td.add_argument("--payload", type=float, default=0.0, help="payload mass at the platform COM [kg]")
    td.add_argument("--tmin", type=float, default=None, help="minimum tension [N] (default: the robot file's)")
    td.add_argument("--tmax", type=float, default=None, help="maximum tension [N] (default: the robot file's)")
    td.add_argument("--method", choices=["centroid", "enumeration", "closed_form"], default="centroid")
    td.add_argument("--plot", type=Path, default=None, help="write the polygon plot (PNG), as the paper's Fig. 1")
    td.add_argument("--json", action="store_true", help="print the result as JSON")
    td.set_defaults(func=cmd_td)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cspr`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = args.log_level or get_settings().log_level
    logging.basicConfig(level=level.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (RobotConfigError, ValueError) as exc:
        log.error("%s", exc)
        return 1


if __name__ == "__main__":
    sys.exit(main())
