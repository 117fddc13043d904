"""The job service with the built console at ``/``, for the browser tests and the console benchmark.

``cspr api`` serves ``frontend/dist`` itself once the job service has that route (issue #10, the routes work).
Until then this runs the same app (``create_app`` with the settings from the environment, as ``cspr api`` does)
and mounts the built console at ``/`` when the app has no route there, so the page and the API share one origin,
as in production. Usage: ``python serve_console.py PORT`` (host 127.0.0.1).
"""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn
from cspr.jobs.app import create_app
from cspr.settings import get_settings
from starlette.staticfiles import StaticFiles

DIST = Path(__file__).resolve().parents[2] / "frontend" / "dist"


def main() -> int:
    port = int(sys.argv[1])
    settings = get_settings().model_copy(update={"api_port": port})
    app = create_app(settings)
    if not any(getattr(r, "path", None) == "/" for r in app.routes):
        app.mount("/", StaticFiles(directory=DIST, html=True), name="console")
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning", server_header=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
