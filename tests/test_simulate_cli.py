"""`cspr simulate`, run as a new user would: a real subprocess, short motions only (the Table I scenario is covered
elsewhere; it is too long for a CLI test)."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SHORT_MOTION = [[0, 0, 2, 0, 0, 0], [0.3, 0.2, 2.2, 0, 0, 5]]  # m, deg
SUMMARY_KEYS = {
    "duration_s",
    "steps",
    "wall_s",
    "realtime_factor",
    "td_failures",
    "min_tension_N",
    "max_tension_N",
    "max_tension_step_N",
    "tracking_error_max_mm",
    "tracking_error_rms_mm",
    "orientation_error_max_deg",
    "tick_us_p50",
    "tick_us_p99",
}
POSE = ["x[m]", "y[m]", "z[m]", "rx[rad]", "ry[rad]", "rz[rad]"]
WRENCH = ["fx[N]", "fy[N]", "fz[N]", "mx[Nm]", "my[Nm]", "mz[Nm]"]
RATE = ["x[m/s]", "y[m/s]", "z[m/s]", "rx[rad/s]", "ry[rad/s]", "rz[rad/s]"]
ACC = ["x[m/s^2]", "y[m/s^2]", "z[m/s^2]", "rx[rad/s^2]", "ry[rad/s^2]", "rz[rad/s^2]"]
M = 8
EXPECTED_HEADER = [
    "t[s]",
    "sigma[s]",
    "phase",
    *[f"x_d_{c}" for c in POSE],
    *[f"xd_d_{c}" for c in RATE],
    *[f"xdd_d_{c}" for c in ACC],
    *[f"x_{c}" for c in POSE],
    *[f"x_eval_{c}" for c in POSE],
    *[f"f_{c}" for c in WRENCH],
    *[f"f_ff_{c}" for c in WRENCH],
    *[f"t_cmd_{i}[N]" for i in range(1, M + 1)],
    *[f"t_sim_{i}[N]" for i in range(1, M + 1)],
    *[f"torque_{i}[Nm]" for i in range(1, M + 1)],
    *[f"q_d_{i}[rad]" for i in range(1, M + 1)],
    *[f"q_meas_{i}[rad]" for i in range(1, M + 1)],
    "td_status",
    "faults",
    "margin_lambda[N]",
    "margin_tension[N]",
    "err_pos[mm]",
    "err_ori[deg]",
    "ctrl[us]",
]


def simulate(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cspr", "simulate", *args], capture_output=True, text=True, timeout=timeout
    )


def waypoints_file(tmp_path: Path, poses: object, name: str = "waypoints.json") -> Path:
    path = tmp_path / name
    path.write_text(poses if isinstance(poses, str) else json.dumps(poses))
    return path


def error_lines(p: subprocess.CompletedProcess) -> list[str]:
    return [line for line in p.stderr.splitlines() if line.startswith("ERROR")]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    tmp = tmp_path_factory.mktemp("short")
    out = tmp / "out"
    p = simulate("--waypoints", str(waypoints_file(tmp, SHORT_MOTION)), "--dwell", "0.2", "--out", str(out))
    return p, out


def test_short_motion_exits_0_and_prints_the_summary(short_run):
    p, _ = short_run
    assert p.returncode == 0, p.stderr
    for text in ("TD failures: 0", "tracking error: max", "controller tick: p50", "result: finished", "summary.json"):
        assert text in p.stdout
    assert not error_lines(p)


def test_short_motion_summary_json(short_run):
    p, out = short_run
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s), SUMMARY_KEYS - set(s)
    for key in SUMMARY_KEYS:
        assert isinstance(s[key], (int, float)) and math.isfinite(s[key]), key
    assert s["finished"] is True and s["td_failures"] == 0
    assert s["duration_s"] > 0 and s["steps"] > 0
    assert s["min_tension_N"] >= 100.0 and s["max_tension_N"] <= 5000.0
    inputs = s["inputs"]
    assert inputs["robot"] == "cogiro" and inputs["waypoints_file"].endswith("waypoints.json")
    np.testing.assert_allclose(inputs["waypoints_m_deg"], SHORT_MOTION, atol=1e-12)
    assert inputs["waypoints_m_rad"][1][5] == pytest.approx(math.radians(5))
    assert inputs["limits"]["dwell_s"] == 0.2
    assert inputs["t_min_N"] == [100.0] * M and inputs["t_max_N"] == [5000.0] * M
    assert "cspr_version" in inputs and "gains" in inputs and "mismatch" in inputs


def test_short_motion_log_csv(short_run):
    p, out = short_run
    assert p.returncode == 0, p.stderr
    with (out / "log.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header == EXPECTED_HEADER
    assert sum(name.startswith("t_cmd_") for name in header) == M
    data = np.array(body, dtype=float)
    assert data.shape[1] == len(header) and len(data) > 100
    assert np.all(np.isfinite(data))
    assert np.all(np.diff(data[:, header.index("t[s]")]) > 0)
    t_cmd = data[:, [header.index(f"t_cmd_{i}[N]") for i in range(1, M + 1)]]
    assert np.all(t_cmd >= 100.0 - 1e-9) and np.all(t_cmd <= 5000.0 + 1e-9)
    # the sidecar: columns, tension bounds and the control period, for a referee without the robot's config
    side = json.loads((out / "log.csv.json").read_text())
    assert side["columns"] == header and side["m"] == M
    assert side["t_min_N"] == [100.0] * M and side["t_max_N"] == [5000.0] * M and side["dt_s"] == 5e-4
    # the desired velocity is the derivative of the desired pose (logged every log_every ticks)
    t = data[:, header.index("t[s]")]
    z_d = data[:, header.index("x_d_z[m]")]
    zd_d = data[:, header.index("xd_d_z[m/s]")]
    mid = 0.5 * (zd_d[1:] + zd_d[:-1])
    np.testing.assert_allclose(np.diff(z_d) / np.diff(t), mid, atol=2e-3)
    # the desired pose reaches the last waypoint (angles in radians)
    x_d_end = data[-1, [header.index(f"x_d_{c}") for c in POSE]]
    assert x_d_end == pytest.approx([0.3, 0.2, 2.2, 0, 0, math.radians(5)], abs=1e-6)


@pytest.mark.parametrize("name", ["tensions.png", "tracking_error.png", "td_margin.png"])
def test_short_motion_figures(short_run, name):
    p, out = short_run
    assert p.returncode == 0, p.stderr
    path = out / name
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    assert path.stat().st_size > 10_000


def test_unreachable_waypoint_exits_1_names_it_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    wp = waypoints_file(tmp_path, [[0, 0, 2, 0, 0, 0], [0.5, 0.5, 2, 0, 0, 0], [6.9, 4.9, 5.0, 0, 0, 0]])
    p = simulate("--waypoints", str(wp), "--out", str(out))
    assert p.returncode == 1
    errors = error_lines(p)
    assert len(errors) == 1 and "waypoint 3" in errors[0], p.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('{"waypoints": []}', "expected a JSON list"),
        ("[]", "empty list"),
        ("[[0, 0, 2, 0, 0, 0], [1, 2", "not valid JSON"),
        ("[[0, 0, 2, 0, 0, 0], 3]", "waypoint 2"),
        ("[[0, 0, 2, 0, 0, 0], [0.1, 0, 2, 0, 0]]", "waypoint 2"),
        ('[[0, 0, 2, 0, 0, 0], [0.1, 0, 2, "5", 0, 0]]', "waypoint 2"),
        ("[[0, 0, 2, 0, 0, 0], [0.1, 0, 2, true, 0, 0]]", "waypoint 2"),
        ("[[0, 0, 2, 0, 0, 0], [0.1, 0, 2, 0, 0, 0], [0, 0, NaN, 0, 0, 0]]", "waypoint 3"),
        ("[[0, 0, 2, 0, 0, Infinity]]", "waypoint 1"),
    ],
)
def test_malformed_waypoints_file_exits_1(tmp_path, content, message):
    out = tmp_path / "out"
    p = simulate("--waypoints", str(waypoints_file(tmp_path, content)), "--out", str(out))
    assert p.returncode == 1
    errors = error_lines(p)
    assert len(errors) == 1 and message in errors[0], p.stderr
    assert not out.exists()


def test_missing_waypoints_file_exits_1(tmp_path):
    p = simulate("--waypoints", str(tmp_path / "nope.json"), "--out", str(tmp_path / "out"))
    assert p.returncode == 1 and "cannot read" in p.stderr


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--mismatch", "mass=abc", "--mismatch"),
        ("--mismatch", "mass=100", "--mismatch"),
        ("--mismatch", "colour=1", "--mismatch"),
        ("--v-max", "100", "v_max_lin"),
        ("--log-every", "0", "--log-every"),
        ("--mass", "-3", "mass"),
    ],
)
def test_bad_options_exit_1_with_one_line(tmp_path, option, value, message):
    out = tmp_path / "out"
    wp = waypoints_file(tmp_path, SHORT_MOTION)
    p = simulate("--waypoints", str(wp), "--out", str(out), option, value)
    assert p.returncode == 1
    errors = error_lines(p)
    assert len(errors) == 1 and message in errors[0], p.stderr
    assert not out.exists()


def test_realtime_short_motion_reports_the_loop(tmp_path):
    out = tmp_path / "out"
    wp = waypoints_file(tmp_path, [[0, 0, 2, 0, 0, 0], [0.1, 0, 2, 0, 0, 0]])  # ~1 s of motion, ~3 s in all
    p = simulate("--waypoints", str(wp), "--dwell", "0", "--realtime", "--no-plots", "--out", str(out), timeout=40)
    assert p.returncode == 0, p.stderr  # missed deadlines delay ticks, they do not change the simulated motion
    s = json.loads((out / "summary.json").read_text())
    for key in ("rt_overruns", "rt_jitter_us_p50", "rt_jitter_us_p99", "rt_jitter_us_max"):
        assert isinstance(s[key], (int, float)) and math.isfinite(s[key]), key
    for key in ("rt_fifo", "rt_mlock", "rt_affinity"):
        assert isinstance(s[key], str) and s[key]
        assert s[key] in p.stdout
    assert "real-time loop:" in p.stdout
    assert s["inputs"]["realtime"] is True
    assert not (out / "tensions.png").exists()


def test_td_still_works():
    p = subprocess.run(
        [sys.executable, "-m", "cspr", "td", "--pose", "0", "0", "2", "0", "0", "0", "--json"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["status"] == "ok"


def test_simulate_through_simulated_can(tmp_path):
    """`cspr simulate --drives simulated-can`: the loop in real time through the CAN bridge and the simulated
    drives (CoGiRo's [drives]: 2 buses x 4 drives), holding one pose (real-time motions through simulated CAN fail
    on a heavily loaded machine: docs/drives.md); summary.json adds the CAN figures."""
    wp = waypoints_file(tmp_path, [[0, 0, 2, 0, 0, 0]])
    out = tmp_path / "can"
    # eased like tests/test_drives_loop.py for a loaded 2-core machine: 250 Hz, 100 incomplete cycles (0.4 s)
    p = simulate(
        *("--waypoints", str(wp), "--out", str(out), "--no-plots", "--drives", "simulated-can"),
        *("--can-hz", "250", "--can-missing-limit", "100"),
        timeout=120,
    )
    summary = json.loads((out / "summary.json").read_text())
    can = summary.get("can", {})
    print(f"\nsimulate --drives simulated-can: exit {p.returncode}, stop reasons {summary['stop_reasons']}, CAN {can}")
    assert summary["drives"] == "simulated-can"
    assert p.returncode == 0, p.stderr[-2000:]
    assert summary["stop_reasons"] == [] and summary["finished"]
    assert can["cycle_hz"] == 250.0 and can["cycles"] > 500 and can["complete_cycles_pct"] > 50.0
    assert set(can) >= {"complete_cycles_pct", "missing_tpdos", "late_tpdos", "bus_load_pct", "cycle_thread_cpu_us"}
    assert can["bus_load_pct"] == {"can0": 33.9, "can1": 33.9}
    assert summary["final_position_error_mm"] < 5.0  # the plant's platform where the motion ends
    assert can["torque_commands"] > 100  # the loop's torques reached the drives
