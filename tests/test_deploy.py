"""The plant install (docker-compose.yml, deploy/): valid against the compose specification, and consistent with
the project: every command parses with cspr's own CLI, every CSPR_* variable is a setting the code reads, services
depend only on defined services, host ports bind 127.0.0.1, images are pinned, mounted files exist.

No Docker engine here: the file is checked offline (check-jsonschema's vendored compose-spec schema + these rules).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from cspr.cli import build_parser
from cspr.ops.backup import build_parser as backup_parser
from cspr.settings import Settings

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "docker-compose.yml"
#: CSPR_* variables read outside Settings (cspr.bus.zenoh_config).
BUS_ENV = {"CSPR_ZENOH_MODE", "CSPR_ZENOH_LISTEN", "CSPR_ZENOH_CONNECT", "CSPR_ZENOH_MULTICAST"}


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def test_valid_against_the_compose_specification():
    exe = Path(sys.executable).with_name("check-jsonschema")
    p = subprocess.run(
        [str(exe), "--builtin-schema", "vendor.compose-spec", str(COMPOSE)], capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0, p.stdout + p.stderr


def test_the_rules_can_fail(tmp_path):
    bad = tmp_path / "docker-compose.yml"
    bad.write_text("services:\n  a:\n    image: x\n    ports: 7\n")
    exe = Path(sys.executable).with_name("check-jsonschema")
    p = subprocess.run([str(exe), "--builtin-schema", "vendor.compose-spec", str(bad)], capture_output=True, text=True)
    assert p.returncode != 0


def test_services_of_a_plant(compose):
    services = compose["services"]
    assert {"postgres", "zenoh", "cspr-core", "cspr-api", "cspr-api-2", "cspr-viz", "cspr-backup"} <= set(services)
    for name, svc in services.items():
        deps = svc.get("depends_on", [])
        for dep in deps if isinstance(deps, list) else deps.keys():
            assert dep in services, f"{name} depends on undefined service {dep}"


def test_commands_parse_with_the_cli(compose):
    parser = build_parser()
    for name, svc in compose["services"].items():
        if not svc.get("image", "").startswith("cspr/"):
            continue
        if svc.get("entrypoint") == ["python", "-m", "cspr.ops.backup"]:
            assert backup_parser().parse_args(svc["command"]).cmd == "dump", name
            continue
        assert "entrypoint" not in svc, f"{name}: an entrypoint this test does not know"
        args = parser.parse_args(svc["command"])  # SystemExit (a failure) on an unknown option
        assert callable(args.func), name


def test_dockerfile_builds_the_console_and_serves_it():
    text = (ROOT / "deploy" / "Dockerfile").read_text()
    stages = re.findall(r"^FROM (\S+)(?: AS (\w+))?", text, re.M)
    assert stages[0] == ("node:20.20.2-bookworm-slim", "console"), stages  # pinned, the Node the Makefile uses
    assert "RUN npm ci" in text and "RUN npm run build" in text
    assert "COPY --from=console /console/dist ./frontend/dist" in text
    assert "CSPR_API_CONSOLE_DIR=/opt/cspr/frontend/dist" in text
    assert "CSPR_API_CONSOLE_DIR".lower().removeprefix("cspr_") in Settings.model_fields
    for src in re.findall(r"^COPY (?!--from)(.+) \S+$", text, re.M):
        for path in src.split():
            assert (ROOT / path).exists(), f"Dockerfile copies missing {path}"
    pkg = (ROOT / "frontend" / "package.json").read_text()
    assert '"build"' in pkg


def test_environment_names_real_settings(compose):
    fields = {f"CSPR_{k.upper()}" for k in Settings.model_fields}
    for name, svc in compose["services"].items():
        for var in svc.get("environment", {}) or {}:
            if var.startswith("CSPR_"):
                assert var in fields | BUS_ENV, f"{name}: {var} is not a cspr setting"
    # both API instances share one PostgreSQL database, the only way two instances may run
    apis = [compose["services"][n]["environment"] for n in ("cspr-api", "cspr-api-2")]
    assert apis[0]["CSPR_DATABASE_URL"] == apis[1]["CSPR_DATABASE_URL"]
    assert apis[0]["CSPR_DATABASE_URL"].startswith("postgresql+psycopg://")


def test_host_ports_bind_loopback_and_images_are_pinned(compose):
    for name, svc in compose["services"].items():
        for port in svc.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name} publishes {port} beyond loopback"
        image = svc.get("image", "")
        assert re.fullmatch(r"[\w./-]+:[\w.-]+", image) and not image.endswith(":latest"), f"{name}: {image!r}"


def test_mounted_files_exist(compose):
    for name, svc in compose["services"].items():
        for vol in svc.get("volumes", []):
            src = vol.split(":")[0]
            if src.startswith("./"):
                assert (ROOT / src).is_file(), f"{name} mounts missing {src}"
    assert (ROOT / "deploy" / "Dockerfile").is_file()
