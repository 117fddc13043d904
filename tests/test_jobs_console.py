"""The operator console served by the job service, the session endpoint a console reads, and what jobs/ imports.

On a real server (uvicorn on 127.0.0.1): the built console (a temporary folder holding a fake index.html and a hashed
asset) at ``/`` with the SPA fallback and the cache headers; the page saying the console is not built when the
folder has no index.html (never a 500); the API, ``/docs``, ``/openapi.json`` and ``/health`` unaffected; and
``GET /api/v1/session`` giving the role of the token and, per permission, whether it has it and the role needed.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import httpx
import pytest
from cspr.jobs.app import create_app
from cspr.jobs.db import Database
from cspr.jobs.security import PERMISSIONS, ROBOT_COMMANDS, create_token
from cspr.settings import Settings
from fake_bus import FakeBus
from net_helpers import serve_in_thread

INDEX = "<!doctype html><title>cspr console (test build)</title><div id=root></div>"
ASSET = "console.log('hashed asset');"
ASSET_NAME = "index-3f2a9c1b.js"


def _serve(console_dir: Path):
    tmp = Path(tempfile.mkdtemp(prefix="cspr-jobs-console-"))
    settings = Settings(data_dir=tmp, api_console_dir=console_dir)
    app = create_app(settings, bus=FakeBus(), start_scheduler=False)
    return tmp, serve_in_thread(app)


@pytest.fixture(scope="module")
def built():
    dist = Path(tempfile.mkdtemp(prefix="cspr-dist-"))
    (dist / "assets").mkdir()
    (dist / "index.html").write_text(INDEX)
    (dist / "assets" / ASSET_NAME).write_text(ASSET)
    (dist / "favicon.svg").write_text("<svg xmlns='http://www.w3.org/2000/svg'/>")
    (dist.parent / "secret.txt").write_text("outside the console folder")
    tmp, ctx = _serve(dist)
    with ctx as port:
        db = Database(f"sqlite:///{tmp / 'cspr-jobs.sqlite'}")
        tokens = {r: create_token(db, r, f"t-{r}") for r in ("viewer", "integrator", "operator")}
        db.close()
        yield {"base": f"http://127.0.0.1:{port}", "tokens": tokens}


def test_index_and_spa_fallback_are_not_cached(built):
    for path in ("/", "/jobs", "/robots/cogiro-1/queue", "/some/deep/console/route?x=1"):
        r = httpx.get(built["base"] + path)
        assert r.status_code == 200, (path, r.status_code)
        assert r.text == INDEX, path
        assert r.headers["content-type"].startswith("text/html")
        assert r.headers["cache-control"] == "no-cache"


def test_hashed_assets_are_immutable_and_a_missing_one_is_404(built):
    r = httpx.get(f"{built['base']}/assets/{ASSET_NAME}")
    assert r.status_code == 200 and r.text == ASSET
    assert "immutable" in r.headers["cache-control"] and "max-age=31536000" in r.headers["cache-control"]
    assert "javascript" in r.headers["content-type"]
    r = httpx.get(f"{built['base']}/assets/index-00000000.js")
    assert r.status_code == 404  # never index.html for a missing script: the browser would run HTML as JS
    assert r.json()["errors"][0]["error_type"] == "not_found"
    r = httpx.get(f"{built['base']}/favicon.svg")
    assert r.status_code == 200 and r.headers["cache-control"] == "no-cache" and "svg" in r.text


def test_no_file_outside_the_console_folder(built):
    for path in ("/../secret.txt", "/%2e%2e/secret.txt", "/assets/..%2f..%2fsecret.txt"):
        r = httpx.get(built["base"] + path)
        assert "outside the console folder" not in r.text, path


def test_api_docs_and_health_are_unaffected(built):
    base = built["base"]
    assert httpx.get(f"{base}/health").json() == {"status": "ok"}
    assert httpx.get(f"{base}/openapi.json").json()["info"]["title"] == "cspr job service"
    assert "swagger" in httpx.get(f"{base}/docs").text.lower()
    r = httpx.get(f"{base}/api/v1/no-such-route")
    assert r.status_code == 404 and r.headers["content-type"] == "application/json"
    assert httpx.post(f"{base}/api/v1/no-such-route").status_code == 404
    assert httpx.get(f"{base}/api/v1/jobs").status_code == 401  # still the API's auth, not the console
    paths = httpx.get(f"{base}/openapi.json").json()["paths"]
    assert not any("console" in p or p.startswith("/{") for p in paths)


def test_console_not_built_page():
    empty = Path(tempfile.mkdtemp(prefix="cspr-dist-empty-"))
    _tmp, ctx = _serve(empty / "dist")  # a folder that does not even exist
    with ctx as port:
        for path in ("/", "/jobs/abc"):
            r = httpx.get(f"http://127.0.0.1:{port}{path}")
            assert r.status_code == 200
            assert "not built" in r.text and "npm run build" in r.text and "CSPR_API_CONSOLE_DIR" in r.text
        assert httpx.get(f"http://127.0.0.1:{port}/health").status_code == 200


@pytest.mark.parametrize("role", ["viewer", "integrator", "operator"])
def test_session_tells_the_role_and_its_permissions(built, role):
    r = httpx.get(f"{built['base']}/api/v1/session", headers={"Authorization": f"Bearer {built['tokens'][role]}"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["role"] == role and body["name"] == f"t-{role}"
    perms = {p["permission"]: p for p in body["permissions"]}
    assert set(perms) == set(PERMISSIONS)
    for key, perm in PERMISSIONS.items():
        assert perms[key]["allowed"] == (role in perm.roles), key
        assert perms[key]["roles"] == list(perm.roles)
        if perms[key]["allowed"]:
            assert perms[key]["reason"] == ""
        else:  # the role needed, so a console can say why a button is disabled
            assert f"needs role {perm.lowest}" in perms[key]["reason"]
    assert body["robot_commands"] == ROBOT_COMMANDS
    expected = {"viewer": {"read"}, "integrator": {"read", "jobs", "queue", "robot_stop"}}.get(role, set(PERMISSIONS))
    assert {k for k, p in perms.items() if p["allowed"]} == expected


def test_session_anonymous_and_bad_token(built):
    r = httpx.get(f"{built['base']}/api/v1/session")
    assert r.status_code == 401  # the anonymous role is "none": a console asks for a token
    r = httpx.get(f"{built['base']}/api/v1/session", headers={"Authorization": "Bearer cspr_nope"})
    assert r.status_code == 401


def test_jobs_imports_no_control_service_and_alembic_stays_quiet(tmp_path):
    """The job service (create_app and a start with migrations) loads no control-service code, and alembic's
    plugin registry logs nothing at INFO."""
    code = (
        "import logging, sys, json\n"
        "logging.basicConfig(level=logging.INFO, stream=sys.stderr)\n"
        "from cspr.settings import Settings\n"
        "from cspr.jobs.app import create_app\n"
        "from cspr.jobs.db import Database\n"
        f"Database('sqlite:///{tmp_path}/x.sqlite').close()\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('cspr'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    mods = json.loads(out.stdout)
    assert "cspr.jobs.app" in mods
    assert not [m for m in mods if m.startswith(("cspr.core_service", "cspr.cli"))], mods
    assert "alembic.runtime.plugins" not in out.stderr and "setup plugin" not in out.stderr, out.stderr
    direct = [
        str(p)
        for p in Path(__file__).resolve().parents[1].joinpath("backend", "cspr", "jobs").rglob("*.py")
        if "cspr._core" in p.read_text() or "from cspr import _core" in p.read_text()
    ]
    assert direct == []
