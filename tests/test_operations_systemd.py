"""The systemd units of a bare-metal control PC (deploy/systemd/): parsed, checked for the real-time limits, and
their ExecStart commands run briefly on loopback with test settings (free ports, a temporary data folder, SQLite),
each checked to come up: the router routes, the control service declares its liveliness token through it, the job
service answers /health, the 3D view serves its page, the backup writes a file.
"""

from __future__ import annotations

import configparser
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from cspr.bus.client import BusClient
from cspr.bus.zenoh_config import BusConfig
from cspr.settings import Settings
from net_helpers import free_port

ROOT = Path(__file__).resolve().parent.parent
UNITS = ROOT / "deploy" / "systemd"
VENV_BIN = "/opt/cspr/.venv/bin/"


def unit(name: str) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None, delimiters=("=",))
    cp.optionxform = str  # systemd keys are case-sensitive
    cp.read_string((UNITS / name).read_text())
    return cp


def exec_argv(name: str, ports: dict[int, int], instance: str = "") -> list[str]:
    """The unit's ExecStart as argv for this machine: the venv's cspr/python -> this interpreter, %i -> instance,
    the plant's fixed ports -> free ones."""
    cmd = unit(name)["Service"]["ExecStart"].replace("%i", instance)
    for fixed, free in ports.items():
        cmd = cmd.replace(f":{fixed}", f":{free}").replace(f"--port {fixed}", f"--port {free}")
    argv = shlex.split(cmd)
    if argv[0] == VENV_BIN + "cspr":
        return [sys.executable, "-m", "cspr", *argv[1:]]
    assert argv[0] == VENV_BIN + "python", argv
    return [sys.executable, *argv[1:]]


def env_file() -> dict[str, str]:
    out = {}
    for line in (UNITS / "cspr.env").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, v = line.split("=", 1)
            out[k] = v
    return out


def test_env_file_names_real_settings():
    fields = {f"CSPR_{k.upper()}" for k in Settings.model_fields}
    assert set(env_file()) <= fields, set(env_file()) - fields


def test_control_service_unit_has_real_time_limits():
    svc = unit("cspr-core@.service")["Service"]
    assert svc["LimitRTPRIO"] == "99" and svc["LimitMEMLOCK"] == "infinity"
    assert "CAP_SYS_NICE" in svc["AmbientCapabilities"] and "CAP_IPC_LOCK" in svc["AmbientCapabilities"]
    assert svc["CPUAffinity"]
    argv = shlex.split(svc["ExecStart"])
    assert "--fifo-priority" in argv and "--mlock" in argv and "--cpu" in argv
    assert svc["Restart"] == "always"
    for name in ("cspr-router.service", "cspr-api.service", "cspr-viz.service", "cspr-core@.service"):
        u = unit(name)
        assert u["Install"]["WantedBy"] == "multi-user.target", name
        assert u["Service"]["User"] == "cspr", name  # never root
    assert unit("cspr-db-backup.timer")["Timer"]["OnCalendar"]


@pytest.fixture
def procs():
    started: list[subprocess.Popen] = []
    yield started
    for p in reversed(started):
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def test_units_exec_start_commands_come_up(procs, tmp_path):
    ports = {7447: free_port(), 8000: free_port(), 8080: free_port()}
    base = {k: v for k, v in os.environ.items() if not k.startswith("CSPR_")}
    test_env = {
        **base,
        **env_file(),
        "PYTHONUNBUFFERED": "1",
        "CSPR_DATA_DIR": str(tmp_path / "data"),
        "CSPR_DATABASE_URL": "",  # SQLite in the data folder (the PostgreSQL case is the backup test's)
        "CSPR_API_PORT": str(ports[8000]),
        "CSPR_API_ZENOH_CONNECT": f"tcp/127.0.0.1:{ports[7447]}",
        "CSPR_VIZ_PORT": str(ports[8080]),
        "CSPR_VIZ_ZENOH_CONNECT": f"tcp/127.0.0.1:{ports[7447]}",
        "CSPR_VIZ_ROBOT_IDS": "cogiro-1",
    }
    logs = {}

    def run(name: str, instance: str = "") -> None:
        logs[name] = tmp_path / f"{name}.log"
        fh = logs[name].open("wb")
        procs.append(
            subprocess.Popen(exec_argv(name, ports, instance), env=test_env, stdout=fh, stderr=subprocess.STDOUT)
        )

    def tail(name: str) -> str:
        return logs[name].read_text(errors="replace")[-3000:]

    run("cspr-router.service")
    run("cspr-core@.service", "cogiro-1")
    bus = BusClient(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{ports[7447]}",), connect_timeout_ms=20_000))
    try:
        end = time.monotonic() + 40
        while "cogiro-1" not in bus.robots(timeout=0.5):  # through the router: both are up
            assert time.monotonic() < end and procs[1].poll() is None, tail("cspr-core@.service")
            time.sleep(0.2)
        assert bus.state("cogiro-1")["mode"] == "idle"
    finally:
        bus.close()
    core_log = tail("cspr-core@.service")
    assert "control loop:" in core_log  # it reports whether SCHED_FIFO / mlock / affinity were granted
    run("cspr-api.service")
    run("cspr-viz.service")
    for name, url in (
        ("cspr-api.service", f"http://127.0.0.1:{ports[8000]}/health"),
        ("cspr-viz.service", f"http://127.0.0.1:{ports[8080]}/"),
    ):
        end = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url, timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < end, tail(name)
            time.sleep(0.3)
    robots = httpx.get(f"http://127.0.0.1:{ports[8000]}/health", timeout=5)
    assert robots.status_code == 200
    # the backup unit: one dump of the SQLite database the job service just created
    cmd = exec_argv("cspr-db-backup.service", ports)
    cmd[cmd.index("--dir") + 1] = str(tmp_path / "backups")
    done = subprocess.run(cmd, env=test_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()).is_file() and Path(done.stdout.strip()).stat().st_size > 0
    for p, name in zip(procs, logs, strict=False):
        assert p.poll() is None, tail(name)
