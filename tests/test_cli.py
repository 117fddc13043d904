"""The `cspr` command line, run as a new user would: a real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

FIG1 = [
    "td",
    "--robot",
    "cogiro",
    "--pose",
    "1",
    "3",
    "2.5",
    "15",
    "35",
    "25",
    "--deg",
    "--mass",
    "40.9",
    "--tmin",
    "10",
    "--tmax",
    "1000",
]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cspr", *args], capture_output=True, text=True, timeout=120)


def test_td_fig1_prints_status_tensions_and_polygon(tmp_path):
    png = tmp_path / "fig1.png"
    p = run(*FIG1, "--plot", str(png))
    assert p.returncode == 0, p.stderr
    assert "status ok" in p.stdout
    assert "tensions [N]:" in p.stdout
    assert "polygon: 6 vertices" in p.stdout
    assert png.stat().st_size > 20_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_td_json_is_consistent_with_the_statics(tmp_path):
    p = run(*FIG1, "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    t = np.array(out["tensions_N"])
    assert out["status"] == "ok" and t.shape == (8,)
    assert np.all((t >= 10) & (t <= 1000))
    # the platform's weight is carried: total vertical wrench = m g
    assert out["wrench"][2] == pytest.approx(40.9 * 9.81, rel=1e-12)


def test_td_degrees_and_radians_agree():
    a = json.loads(run(*FIG1, "--json").stdout)
    rad = [str(v) for v in np.radians([15, 35, 25])]
    args = [
        "td",
        "--pose",
        "1",
        "3",
        "2.5",
        *rad,
        "--mass",
        "40.9",
        "--tmin",
        "10",
        "--tmax",
        "1000",
        "--json",
    ]
    b = json.loads(run(*args).stdout)
    np.testing.assert_allclose(a["tensions_N"], b["tensions_N"], rtol=1e-9)


def test_td_infeasible_pose_exits_nonzero_with_status():
    p = run("td", "--pose", "6.5", "4.5", "0.5", "0", "0", "0")
    assert p.returncode == 2
    assert "status infeasible" in p.stdout


def test_unknown_robot_is_a_clear_error():
    p = run("td", "--robot", "nope", "--pose", "0", "0", "2", "0", "0", "0")
    assert p.returncode == 1
    assert "nope" in p.stderr and "cogiro" in p.stderr
