"""The ``cspr`` command line (also ``python -m cspr``).

Subcommands: ``td`` (tension distribution at one static pose), ``workspace`` (the static wrench-feasible workspace
on a grid at one height, orientation in degrees) and ``simulate`` (a waypoint motion of the simulated robot under the
dual-space feedforward controller, with its log, summary and figures).

Angles: ``--pose`` takes x y z [m] and phi theta psi in radians, or in degrees with ``--deg`` (XYZ Euler angles,
R = Rx(phi) Ry(theta) Rz(psi)). ``simulate --waypoints FILE`` takes poses in m and DEGREES (the operators'
unit); everything written by ``simulate`` is in m and rad except where a name says otherwise (``err_ori[deg]``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cspr import _core  # the bus verbs: the C core's table (cspr.bus.contract.VERBS, without importing jsonschema)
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


# --- cspr workspace -----------------------------------------------------------------------------------------------
def cmd_workspace(args: argparse.Namespace) -> int:
    """The static wrench-feasible workspace on a grid at one height, orientation and payload."""
    from cspr.workspace import plot_workspace, static_workspace

    robot = Robot.load(args.robot)
    if args.rated:
        robot = robot.rated()
    rpy_deg = [float(v) for v in args.rpy]
    grid = static_workspace(
        robot,
        args.z,
        rpy=[math.radians(v) for v in rpy_deg],
        payload_kg=args.payload,
        x_range=args.x_range,
        y_range=args.y_range,
        nx=args.nx,
        ny=args.ny,
    )
    extent = grid.feasible_extent()
    n_points = grid.feasible.size
    n_feasible = int(grid.feasible.sum())
    if args.json:
        out = {
            "robot": robot.name,
            "z_m": grid.z,
            "rpy_deg": rpy_deg,
            "payload_kg": grid.payload_kg,
            "total_mass_kg": robot.mass + grid.payload_kg,
            "t_min_N": robot.t_min.tolist(),
            "t_max_N": robot.t_max.tolist(),
            "nx": len(grid.xs),
            "ny": len(grid.ys),
            "x_range_m": [float(grid.xs[0]), float(grid.xs[-1])],
            "y_range_m": [float(grid.ys[0]), float(grid.ys[-1])],
            "feasible_fraction": grid.feasible_fraction,
            "feasible_points": n_feasible,
            "feasible_extent_m": None if extent is None else {"x": list(extent[:2]), "y": list(extent[2:])},
            "compute_ns": grid.compute_ns,
            "xs": grid.xs.tolist(),
            "ys": grid.ys.tolist(),
            "feasible": grid.feasible_rows(),
            "margin_N": grid.margin_N.tolist(),
        }
        print(json.dumps(out))
    else:
        print(
            f"robot {robot.name}: workspace at z = {grid.z:g} m, orientation (rx, ry, rz) = "
            f"({rpy_deg[0]:g}, {rpy_deg[1]:g}, {rpy_deg[2]:g}) deg, payload {grid.payload_kg:g} kg "
            f"(total {robot.mass + grid.payload_kg:g} kg), t in [{robot.t_min.min():g}, {robot.t_max.max():g}] N"
        )
        print(
            f"grid {len(grid.xs)} x {len(grid.ys)}: x in [{grid.xs[0]:g}, {grid.xs[-1]:g}] m, "
            f"y in [{grid.ys[0]:g}, {grid.ys[-1]:g}] m"
        )
        print(f"feasible: {100 * grid.feasible_fraction:.1f} % ({n_feasible} of {n_points} points)")
        if extent is None:
            print("feasible region: none on this grid")
        else:
            print(
                f"feasible region (grid points): x in [{extent[0]:.3f}, {extent[1]:.3f}] m, "
                f"y in [{extent[2]:.3f}, {extent[3]:.3f}] m"
            )
        per_point_us = grid.compute_ns / 1e3 / n_points
        print(f"compute time: {grid.compute_ns / 1e6:.2f} ms in C ({per_point_us:.2f} µs per point)")
    if args.plot:
        plot_workspace(grid, args.plot, robot)
        if not args.json:
            print(f"plot: {args.plot}")
    return 0


# --- cspr simulate ------------------------------------------------------------------------------------------------
class CliInputError(ValueError):
    """A command-line input the CLI refuses (exit code 1), with a one-line message."""


def _short(value: object, n: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= n else text[: n - 3] + "..."


def read_waypoints(path: Path) -> np.ndarray:
    """A waypoints file: a JSON list of poses [x, y, z, rx, ry, rz] in m and DEGREES -> (n, 6) in m and rad.

    Raises CliInputError naming the file and, for a bad pose, the waypoint (1-based, as the simulator's messages).
    """
    from cspr.simulation import waypoints_from_degrees

    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CliInputError(f"--waypoints {path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliInputError(
            f"--waypoints {path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    expect = "a JSON list of poses [x, y, z, rx, ry, rz] (m, deg)"
    if not isinstance(data, list):
        raise CliInputError(f"--waypoints {path}: expected {expect}, got a JSON {type(data).__name__}")
    if not data:
        raise CliInputError(f"--waypoints {path}: expected {expect}, got an empty list")
    for i, pose in enumerate(data):
        where = f"--waypoints {path}: waypoint {i + 1} of {len(data)}"
        if not isinstance(pose, list):
            raise CliInputError(
                f"{where}: expected a list of 6 numbers [x, y, z, rx, ry, rz] (m, deg), got {_short(pose)}"
            )
        if len(pose) != 6:
            raise CliInputError(f"{where}: expected 6 numbers [x, y, z, rx, ry, rz] (m, deg), got {len(pose)}")
        for name, v in zip(("x", "y", "z", "rx", "ry", "rz"), pose, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise CliInputError(f"{where}: {name} = {_short(v)} is not a number")
            if not math.isfinite(float(v) if abs(v) < 1e308 else math.inf):
                raise CliInputError(f"{where}: {name} = {_short(v)} is not finite")
    return waypoints_from_degrees(data)


def _pydantic_message(exc: Exception) -> str:
    errors = getattr(exc, "errors", None)
    if not callable(errors):
        return str(exc)
    return "; ".join(f"{'.'.join(str(x) for x in e.get('loc', ()))}: {e.get('msg', '')}" for e in errors())


def _progress_bar(total_s: float) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=round(total_s, 2),
        desc="simulating",
        unit="s",
        file=sys.stderr,
        mininterval=0.5,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}]",
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run a waypoint motion of the simulated robot; write summary.json, log.csv and the figures into --out."""
    import cspr
    from cspr import sim_report
    from cspr.simulation import (
        SCENARIOS,
        ControllerGains,
        Mismatch,
        MotionLimits,
        Simulator,
        waypoints_from_degrees,
    )

    # --- inputs (all checked before anything is written) ---
    if args.log_every < 1:
        raise CliInputError(f"--log-every: {args.log_every} must be >= 1")
    if not args.realtime and (args.fifo_priority or args.cpu >= 0 or args.mlock):
        log.warning("--fifo-priority, --cpu and --mlock only apply with --realtime; ignored")
    if args.waypoints is not None:
        waypoints = read_waypoints(args.waypoints)
        source = {"waypoints_file": str(args.waypoints)}
        label = args.waypoints.name
    else:
        waypoints = waypoints_from_degrees(SCENARIOS[args.scenario])
        source = {"scenario": args.scenario}
        label = args.scenario
    robot = Robot.load(args.robot)
    if args.mass is not None or args.tmin is not None or args.tmax is not None:
        try:
            robot = robot.with_mass(
                args.mass,
                t_min=None if args.tmin is None else np.full(robot.m, args.tmin),
                t_max=None if args.tmax is None else np.full(robot.m, args.tmax),
            )
        except ValueError as exc:
            raise CliInputError(f"--mass/--tmin/--tmax: {' '.join(str(exc).split())}") from None
    try:
        mismatch = Mismatch.parse(args.mismatch)
    except ValueError as exc:
        cause = exc.__cause__
        if cause is None or not callable(getattr(cause, "errors", None)):
            raise
        raise CliInputError(f"--mismatch: {_pydantic_message(cause)}") from None
    try:
        gains = ControllerGains(dry_friction_ff=not args.no_friction_ff)
        limits = MotionLimits(v_max_lin=args.v_max, a_max_lin=args.a_max, dwell_s=args.dwell)
    except ValueError as exc:  # pydantic's ValidationError
        raise CliInputError(f"motion limits: {_pydantic_message(exc)}") from None
    sim = Simulator(robot, waypoints, payload_kg=args.payload, gains=gains, limits=limits, mismatch=mismatch)
    args.realtime = args.realtime or args.drives == "simulated-can"  # the CAN bridge and drives run in real time
    mode = "real time" if args.realtime else "offline"
    log.info(
        "simulating %s on %s: %d waypoints, motion %.2f s, %s", label, robot.name, len(waypoints), sim.duration_s, mode
    )

    # --- run ---
    can = _simulated_can(args, robot, sim, waypoints) if args.drives == "simulated-can" else None
    if args.realtime:
        wall_s = sim.duration_s + 1.0 + 2 * sim.config.stop_time_s  # motion + Simulator.run's hold_s + margins
        log.info("real-time run at %g Hz: this takes about %.1f s of wall time", sim.config.rate_hz, wall_s)
        try:
            result = sim.run(
                log_every=args.log_every,
                realtime=True,
                fifo_priority=args.fifo_priority,
                cpu=args.cpu,
                lock_memory=args.mlock,
            )
        finally:
            figures = can.figures() if can is not None else None  # before stop: it closes the buses
            if can is not None:
                can.stop()
        if can is not None:
            pose = can.shafts.pose
            result.summary["drives"] = "simulated-can"
            result.summary["can"] = figures
            # the drives measure no pose: the log's pose errors are 0; the plant's truth at the end instead
            result.summary["final_position_error_mm"] = float(1e3 * np.linalg.norm(pose[:3] - waypoints[-1][:3]))
            log.info("CAN: %s", figures)
    else:
        from tqdm.contrib.logging import logging_redirect_tqdm

        bar = None
        next_log = [10.0]

        def progress(done_s: float, total_s: float) -> None:
            nonlocal bar
            if bar is None:
                bar = _progress_bar(total_s)
            bar.update(max(0.0, round(done_s, 2) - bar.n))
            if done_s >= next_log[0]:
                log.info("simulated %.0f of at most %.0f s", done_s, total_s)
                next_log[0] = (math.floor(done_s / 10.0) + 1) * 10.0

        try:
            with logging_redirect_tqdm():
                result = sim.run(log_every=args.log_every, progress=progress)
        finally:
            if bar is not None:
                bar.close()
    s = result.summary

    # --- outputs ---
    inputs = {
        **source,
        "waypoints_m_rad": waypoints,
        "waypoints_m_deg": np.hstack([waypoints[:, :3], np.degrees(waypoints[:, 3:])]),
        "robot": robot.name,
        "platform_mass_kg": robot.mass,
        "payload_kg": args.payload,
        "t_min_N": robot.t_min,
        "t_max_N": robot.t_max,
        "mismatch": mismatch.model_dump(),
        "gains": gains.model_dump(),
        "limits": limits.model_dump(),
        "sim_config": sim.config.model_dump(),
        "realtime": args.realtime,
        "fifo_priority": args.fifo_priority,
        "cpu": args.cpu,
        "mlock": args.mlock,
        "log_every": args.log_every,
        "cspr_version": cspr.__version__,
    }
    payload = f", payload {args.payload:g} kg" if args.payload else ""
    title = f"{robot.name}, {label}, {robot.mass + args.payload:g} kg{payload}"
    files = sim_report.write_all(
        result,
        args.out,
        robot_m=robot.m,
        t_min=robot.t_min,
        t_max=robot.t_max,
        inputs=inputs,
        title=title,
        plots=not args.no_plots,
    )

    # --- human summary ---
    print(
        f"{label} on {robot.name}: {len(waypoints)} waypoints, {robot.mass:g} kg platform{payload}, "
        f"t in [{robot.t_min.min():g}, {robot.t_max.max():g}] N, {mode}"
    )
    print(
        f"simulated {s['duration_s']:.2f} s (motion {s['motion_duration_s']:.2f} s), {s['steps']} steps at "
        f"{sim.config.rate_hz:g} Hz in {s['wall_s']:.2f} s wall ({s['realtime_factor']:.1f}x real time"
        + (f"; fastest 1 s chunk {s['realtime_factor_best_chunk']:.0f}x)" if "realtime_factor_best_chunk" in s else ")")
    )
    print(
        f"TD failures: {s['td_failures']} (PID dropped on {s['pid_dropped_samples']} logged ticks); PID saturated on "
        f"{s['pid_scaled_ticks']} ticks, {s['motor_side_ticks']} of them with the remainder at the motors"
    )
    print(
        f"commanded tensions: {s['min_tension_N']:.1f} .. {s['max_tension_N']:.1f} N, max step "
        f"{s['max_tension_step_N']:.3f} N per tick; simulated min {s['min_simulated_tension_N']:.1f} N"
    )
    print(
        f"tracking error: max {s['tracking_error_max_mm']:.3f} mm, rms {s['tracking_error_rms_mm']:.3f} mm; "
        f"orientation error max {s['orientation_error_max_deg']:.4f} deg"
    )
    print(f"polygon margin: min {s['min_polygon_margin_N']:.1f} N; torque-limit ticks {s['torque_limit_ticks']}")
    print(
        f"controller tick: p50 {s['tick_us_p50']:.2f} us, p99 {s['tick_us_p99']:.2f} us, max {s['tick_us_max']:.1f} us"
    )
    if "rt_overruns" in s:
        print(
            f"real-time loop: {s['rt_overruns']} overruns, period p50 {s['rt_period_us_p50']:.1f} us, jitter p50 "
            f"{s['rt_jitter_us_p50']:.1f} us, p99 {s['rt_jitter_us_p99']:.1f} us, max {s['rt_jitter_us_max']:.1f} us"
        )
        if "rt_tick_us_p50" in s:
            print(
                f"  whole tick in the loop (controller, plant, drive I/O, logging): p50 {s['rt_tick_us_p50']:.2f} us, "
                f"p99 {s['rt_tick_us_p99']:.2f} us; outside the controller "
                f"p50 {s['rt_outside_controller_us_p50']:.2f} us"
            )
        for key in ("rt_fifo", "rt_mlock", "rt_affinity"):
            print(f"  {s[key]}")
    print("files: " + ", ".join(str(f) for f in files))
    ok = s["finished"] and s["td_failures"] == 0
    if ok:
        print("result: finished, no TD failure")
        return 0
    reasons = ", ".join(s["stop_reasons"]) or "none"
    print(f"result: FAILED (finished: {s['finished']}, TD failures: {s['td_failures']}, stop reasons: {reasons})")
    return 2


def _drives_config(args: argparse.Namespace, robot: Robot) -> object | None:
    """The robot file's [drives] eased by --can-hz / --can-missing-limit (software buses on a loaded machine, see
    docs/drives.md; the heartbeat timeout then 1 s), or None when neither is given."""
    from cspr.drives.config import load_drives_config

    eased = {k: v for k, v in (("cycle_hz", args.can_hz), ("missing_tpdo_limit", args.can_missing_limit)) if v}
    if not eased:
        return None
    cfg = load_drives_config(robot.source_path)
    return type(cfg).model_validate({**cfg.model_dump(), **eased, "heartbeat_timeout_ms": 1000})


def _simulated_can(args: argparse.Namespace, robot: Robot, sim: object, waypoints: np.ndarray) -> object:
    """Simulated CAN drives (the C plant as their shafts) in the simulation's place of its plant, booted and
    enabled on the loop's holding torques (the loop runs 1 s at rest meanwhile)."""
    import threading

    from cspr.drives.config import load_drives_config
    from cspr.drives.link import SimulatedCan

    cfg = _drives_config(args, robot) or load_drives_config(robot.source_path)
    can = SimulatedCan(cfg, sim.plant_model, waypoints[0].tolist(), sim.config.rate_hz)
    sim.attach_drives(can.ring)
    can.start()
    hold = threading.Thread(target=sim.hold_realtime, args=(1.0,), name="cspr-sim-hold")
    hold.start()
    try:
        can.link.enable()
    except RuntimeError:
        hold.join()
        can.stop()
        raise
    hold.join()
    log.info("simulated CAN drives enabled: %s", can.link.bridge.drive_states())
    return can


def cmd_core(args: argparse.Namespace) -> int:
    """The control service of one robot on the Zenoh bus (runs until SIGINT / SIGTERM)."""
    from cspr.bus.contract import SchemaMismatchError
    from cspr.bus.zenoh_config import BusConfig, BusError
    from cspr.core_service import SWITCH_INTERVAL_S, ControlService, ServiceOptions, parse_endpoints
    from cspr.simulation import Mismatch, SimulationInputError

    robot = Robot.load(args.robot)
    try:
        bus = BusConfig.from_settings(
            listen=parse_endpoints(args.listen), connect=parse_endpoints(args.connect), mode=args.mode
        )
        opts = ServiceOptions(
            robot_id=args.robot_id,
            rate_hz=args.rate,
            telemetry_hz=args.telemetry_hz,
            fifo_priority=args.fifo_priority,
            cpu=args.cpu,
            lock_memory=args.mlock,
            mismatch=Mismatch.parse(args.mismatch),
            drives=args.drives,
            data_dir=get_settings().data_dir,
            on_link_loss=args.on_link_loss or get_settings().core_on_link_loss,
            link_timeout_s=get_settings().core_link_timeout_s,
            drives_config=_drives_config(args, robot) if args.drives != "simulated" else None,
        )
        service = ControlService(robot, bus, opts)
    except (SimulationInputError, ValueError, SchemaMismatchError, FileNotFoundError) as exc:
        log.error("%s", exc)
        return 1
    # hand the interpreter over every 0.5 ms instead of 5: the threads of a command (Zenoh's, woken by the request,
    # and the caller's, woken by the loop's reply) then wait for the pump's telemetry at most about that long
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        service.run_forever()
    except BusError as exc:
        log.error("bus: %s", exc)
        return 1
    return 0


def cmd_bus(args: argparse.Namespace) -> int:
    """Talk to control services on the bus: robots, state, cmd, watch."""
    import time

    from cspr.bus.client import BusClient, format_message
    from cspr.bus.zenoh_config import BusConfig, BusError
    from cspr.core_service import parse_endpoints

    connect = parse_endpoints(args.connect)
    if connect is None and not get_settings().zenoh_connect.strip():
        connect = ["tcp/127.0.0.1:7447"]  # the default control service's endpoint
    try:
        bus = BusConfig.from_settings(listen=[], connect=connect, mode=args.mode)
        client = BusClient(bus)
    except (BusError, ValueError) as exc:
        log.error("bus: %s", exc)
        return 1
    try:
        if args.action == "robots":
            for rid in client.robots():
                print(rid)
            return 0
        if not args.robot_id:
            log.error("%s needs a robot id", args.action)
            return 1
        if args.action == "state":
            print(format_message(client.state(args.robot_id)))
            return 0
        if args.action == "cmd":
            body = json.loads(args.body) if args.body else {}
            reply = client.command(args.robot_id, args.verb, body)
            print(format_message(reply))
            return 0 if reply["accepted"] else 2
        if args.action == "watch":
            client.subscribe(args.robot_id, "events", lambda m: print(format_message(m), flush=True))
            last: dict = {}
            client.subscribe(args.robot_id, "telemetry", lambda m: last.update(m))
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                time.sleep(1.0)
                if last:
                    p = last["pose"]["actual"]
                    print(
                        f"t={last['t']:.2f}s mode={last['mode']} pose=({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m "
                        f"err={last['tracking_error']['position_mm']:.2f} mm td={last['td']['status']}",
                        flush=True,
                    )
            return 0
    except (TimeoutError, ValueError, KeyError) as exc:
        log.error("%s", exc)
        return 1
    finally:
        client.close()
    return 1


def cmd_viz(args: argparse.Namespace) -> int:
    """The live 3D view (viser) of the robots on the bus (runs until SIGINT / SIGTERM)."""
    from cspr.bus.zenoh_config import BusError
    from cspr.viz import run

    try:
        return run(
            get_settings(),
            host=args.host,
            port=args.port,
            connect=args.connect,
            robot_ids=args.robot_id,
            robot_model=args.robot,
            mode=args.mode,
            on_ready=lambda line: print(line, flush=True),
        )
    except BusError as exc:
        log.error("bus: %s", exc)
        return 1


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
    td.add_argument("--method", choices=_core.names()["td_methods"], default="centroid")
    td.add_argument("--plot", type=Path, default=None, help="write the polygon plot (PNG), as the paper's Fig. 1")
    td.add_argument("--json", action="store_true", help="print the result as JSON")
    td.set_defaults(func=cmd_td)
    _add_workspace_parser(sub)
    _add_simulate_parser(sub)
    from cspr.jobs.cli_commands import add_api_parsers

    add_api_parsers(sub)  # `cspr api` (the job service) and `cspr token` (API tokens)
    return p


def _add_workspace_parser(sub: Any) -> None:
    ws = sub.add_parser(
        "workspace",
        help="static wrench-feasible workspace on an x-y grid at one height (fraction, extent, optional PNG)",
        description=(
            "The static wrench-feasible workspace on an nx x ny grid at height --z: a grid point is feasible when the "
            "centroid tension distribution finds tensions within the robot's [t_min, t_max] that hold the platform "
            "and payload still (cable length limits are not checked). Prints the feasible fraction, the C compute "
            "time and the x/y extent of the feasible grid points. Exit code 0 when the grid was computed (even if "
            "nothing is feasible), 1 on invalid input."
        ),
    )
    ws.add_argument("--robot", default="cogiro", help="robot name in shared/robots or a path to a .toml file")
    ws.add_argument("--z", type=float, required=True, metavar="M", help="platform height [m]")
    ws.add_argument(
        "--rpy",
        nargs=3,
        type=float,
        default=[0.0, 0.0, 0.0],
        metavar=("RX", "RY", "RZ"),
        help="platform orientation in DEGREES (XYZ Euler angles, R = Rx(rx) Ry(ry) Rz(rz)); default 0 0 0",
    )
    ws.add_argument("--payload", type=float, default=0.0, metavar="KG", help="payload at the platform COM [kg]")
    ws.add_argument("--nx", type=int, default=61, help="samples along x, 1 to 1024 (default 61)")
    ws.add_argument("--ny", type=int, default=45, help="samples along y, 1 to 1024 (default 45)")
    ws.add_argument(
        "--x-range",
        nargs=2,
        type=float,
        default=None,
        metavar=("X0", "X1"),
        help="grid x range [m] (default: the robot's pose limits)",
    )
    ws.add_argument(
        "--y-range",
        nargs=2,
        type=float,
        default=None,
        metavar=("Y0", "Y1"),
        help="grid y range [m] (default: the robot's pose limits)",
    )
    ws.add_argument(
        "--rated",
        action="store_true",
        help="use the rated tension limit (tension.rated_t_max_N), as the job service does, instead of t_max",
    )
    ws.add_argument("--plot", type=Path, default=None, help="write the workspace plot (PNG)")
    ws.add_argument("--json", action="store_true", help="print the grid and the summary as JSON")
    ws.set_defaults(func=cmd_workspace)


def _add_simulate_parser(sub: Any) -> None:
    from cspr.simulation import SCENARIOS, MotionLimits

    lim = MotionLimits()
    sim = sub.add_parser(
        "simulate",
        help="simulate a waypoint motion under the dual-space feedforward controller (log, summary, figures)",
        description=(
            "Simulate the robot following a waypoint motion under the dual-space feedforward controller (2 kHz "
            "ticks: trajectory, controller, elastic-cable plant, supervisor). Writes summary.json, log.csv "
            "(one row per logged tick, units in the header) and tensions.png, tracking_error.png, td_margin.png "
            "into --out. Exit code 0 if the motion finished without TD failure, 2 if not, 1 on invalid input "
            "(nothing is written then)."
        ),
    )
    src = sim.add_mutually_exclusive_group()
    src.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default="table1",
        help="built-in motion (default: table1, the reference paper's Table I waypoints)",
    )
    src.add_argument(
        "--waypoints",
        type=Path,
        default=None,
        metavar="FILE",
        help="JSON list of poses [x, y, z, rx, ry, rz]: x y z in m, rx ry rz in DEGREES (XYZ Euler angles), "
        "e.g. [[0, 0, 2, 0, 0, 0], [0.3, 0.2, 2.2, 0, 0, 5]]; 1 to 64 poses, the first is the start",
    )
    sim.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created)")
    sim.add_argument("--robot", default="cogiro", help="robot name in shared/robots or a path to a .toml file")
    sim.add_argument("--payload", type=float, default=0.0, metavar="KG", help="payload at the platform COM [kg]")
    sim.add_argument("--mass", type=float, default=None, metavar="KG", help="platform mass [kg] (default: robot file)")
    sim.add_argument("--tmin", type=float, default=None, metavar="N", help="minimum tension [N] (default: robot file)")
    sim.add_argument("--tmax", type=float, default=None, metavar="N", help="maximum tension [N] (default: robot file)")
    sim.add_argument(
        "--mismatch",
        default=None,
        metavar="K=V,...",
        help="plant vs model: factors mass, friction, inertia, stiffness (cable EA); geometry_mm (random frame-point "
        "error [mm]), seed; e.g. mass=1.1,friction=1.2",
    )
    sim.add_argument("--no-friction-ff", action="store_true", help="disable the dry-friction feedforward")
    sim.add_argument("--v-max", type=float, default=lim.v_max_lin, metavar="M_S", help="linear speed limit [m/s]")
    sim.add_argument(
        "--a-max", type=float, default=lim.a_max_lin, metavar="M_S2", help="linear acceleration limit [m/s^2]"
    )
    sim.add_argument(
        "--dwell", type=float, default=lim.dwell_s, metavar="S", help="pause at each intermediate waypoint [s]"
    )
    sim.add_argument("--log-every", type=int, default=10, metavar="N", help="log one tick in N (default: 10)")
    sim.add_argument(
        "--realtime",
        action="store_true",
        help="run in the C real-time loop thread at 2 kHz on absolute deadlines (takes the motion's duration)",
    )
    sim.add_argument(
        "--fifo-priority", type=int, default=0, metavar="P", help="SCHED_FIFO priority with --realtime (0: normal)"
    )
    sim.add_argument("--cpu", type=int, default=-1, metavar="K", help="pin the real-time thread to CPU K (-1: no)")
    sim.add_argument("--mlock", action="store_true", help="lock the process's memory (mlockall) with --realtime")
    sim.add_argument("--no-plots", action="store_true", help="write summary.json and log.csv only")
    sim.add_argument(
        "--drives",
        choices=["simulated", "simulated-can"],
        default="simulated",
        help="simulated: the in-C plant; simulated-can: simulated CiA 402 drives on virtual CAN buses moved by the "
        "plant, through the CAN bridge (implies --realtime; summary.json adds the CAN figures)",
    )
    sim.add_argument("--can-hz", type=float, default=None, metavar="HZ", help="CAN cycle [Hz] (default: [drives])")
    sim.add_argument(
        "--can-missing-limit",
        type=int,
        default=None,
        metavar="N",
        help="incomplete CAN cycles in a row that stop the robot (default: [drives]; more on a loaded machine)",
    )
    sim.set_defaults(func=cmd_simulate)

    core = sub.add_parser(
        "core",
        help="run one robot's control service on the Zenoh bus (simulated plant)",
        description="The real-time control loop of one robot (simulated CoGiRo by default) as a process on the Zenoh "
        "bus: telemetry on cspr/<robot-id>/telemetry, commands as queryables cspr/<robot-id>/cmd/<verb>, state on "
        "cspr/<robot-id>/state, events on cspr/<robot-id>/events, liveliness cspr/<robot-id>/alive. Peer-to-peer "
        "on 127.0.0.1 by default; see docs/bus.md.",
    )
    core.add_argument("--robot", default="cogiro", help="robot name in shared/robots or a path to a .toml file")
    core.add_argument("--robot-id", default="cogiro-1", help="this robot's id on the bus ([a-z0-9_-])")
    core.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; env CSPR_ZENOH_LISTEN)",
    )
    core.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (repeatable; env CSPR_ZENOH_CONNECT)",
    )
    core.add_argument(
        "--mode",
        choices=["peer", "client"],
        default=None,
        help="Zenoh mode (default peer; client against zenohd routers; env CSPR_ZENOH_MODE)",
    )
    core.add_argument("--rate", type=float, default=2000.0, help="control loop rate [Hz]")
    core.add_argument("--telemetry-hz", type=float, default=200.0, help="telemetry rate [Hz]")
    core.add_argument("--fifo-priority", type=int, default=0, help="SCHED_FIFO priority of the loop (0: normal)")
    core.add_argument("--cpu", type=int, default=-1, help="pin the loop thread to this CPU (-1: no affinity)")
    core.add_argument("--mlock", action="store_true", help="lock the process memory (mlockall)")
    core.add_argument("--mismatch", default=None, help="simulated robot vs model, e.g. mass=1.1,friction=1.2")
    core.add_argument(
        "--drives",
        choices=["simulated", "simulated-can", "can"],
        default="simulated",
        help="simulated: the in-C plant; simulated-can: simulated CiA 402 drives on virtual CAN buses moved by the "
        "plant; can: the robot file's [drives] buses (SocketCAN; not tested without hardware)",
    )
    core.add_argument(
        "--on-link-loss",
        choices=["finish", "stop"],
        default=None,
        help="when no router, peer or client has been connected for CSPR_CORE_LINK_TIMEOUT_S (2 s): finish the "
        "motion under way and hold, or stop it (a pause on its path); default CSPR_CORE_ON_LINK_LOSS or finish",
    )
    core.add_argument("--can-hz", type=float, default=None, metavar="HZ", help="CAN cycle [Hz] (default: [drives])")
    core.add_argument(
        "--can-missing-limit",
        type=int,
        default=None,
        metavar="N",
        help="incomplete CAN cycles in a row that stop the robot (default: [drives]; more on a loaded machine)",
    )
    core.set_defaults(func=cmd_core)

    bus = sub.add_parser("bus", help="talk to control services: robots, state, cmd, watch")
    bus.add_argument("action", choices=["robots", "state", "cmd", "watch"])
    bus.add_argument("robot_id", nargs="?", default=None)
    bus.add_argument("verb", nargs="?", default=None, help="for cmd: " + ", ".join(_core.names()["commands"]))
    bus.add_argument(
        "--body",
        default=None,
        help="""for cmd: the JSON request, e.g. '{"waypoints": [[0,0,2.2,0,0,0]]}' (angles in degrees unless """
        """"angle_unit": "rad")""",
    )
    bus.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint of a control service or router (repeatable; env CSPR_ZENOH_CONNECT; default tcp/127.0.0.1:7447)",
    )
    bus.add_argument("--mode", choices=["peer", "client"], default=None)
    bus.add_argument("--seconds", type=float, default=10.0, help="for watch: how long")
    bus.set_defaults(func=cmd_bus)
    _add_viz_parser(sub)


def _add_viz_parser(sub: Any) -> None:
    viz = sub.add_parser(
        "viz",
        help="the live 3D view of the robots on the bus (viser web page: cables by tension, feasible polygon, e-stop)",
        description="A viser web page fed by the Zenoh telemetry: the frame, the platform at its live pose and its "
        "desired pose, the cables coloured by tension, the feasible polygon of the tension distribution, the mode "
        "and faults, and an Emergency stop button that goes straight to the robot's cmd/estop. Needs the bus only. "
        "Settings CSPR_VIZ_* (docs/viewer.md); the arguments override them.",
    )
    viz.add_argument("--host", default=None, help="address to serve on (default CSPR_VIZ_HOST or 127.0.0.1)")
    viz.add_argument("--port", type=int, default=None, help="port of the page and its websocket (default 8080)")
    viz.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="Zenoh endpoint of a core or router (repeatable; default CSPR_VIZ_ZENOH_CONNECT or tcp/127.0.0.1:7447)",
    )
    viz.add_argument(
        "--robot-id",
        action="append",
        default=None,
        metavar="ID",
        help="robot to show (repeatable); default: every robot whose liveliness token appears",
    )
    viz.add_argument(
        "--robot",
        default=None,
        help="robot model for the geometry (shared/robots name or .toml); default: the name the robot's state gives",
    )
    viz.add_argument("--mode", choices=["peer", "client"], default=None, help="Zenoh mode (env CSPR_ZENOH_MODE)")
    viz.set_defaults(func=cmd_viz)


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
