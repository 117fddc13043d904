"""The operator console (a single-page app built in frontend/, ``npm run build`` → frontend/dist), served at ``/``
from ``CSPR_API_CONSOLE_DIR``.

- ``/assets/...``: the bundler's content-hashed files, cached for a year (``immutable``); a missing one is 404;
- another file of the folder (``/favicon.svg``): served, revalidated at every use (``no-cache``);
- any other GET path (the console's own routes, ``/jobs/abc``): ``index.html``, ``no-cache``, so a new build is
  picked up at the next load (SPA fallback);
- no index.html in the folder: a short page saying the console is not built and how to build it (200), never a
  500.

The API (``/api/...``), ``/docs``, ``/redoc``, ``/openapi.json`` and ``/health`` are not console paths: the route's
path pattern excludes them, so their unknown paths keep their JSON 404 and 405.
"""

from __future__ import annotations

import html
import logging
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse, Response
from starlette.convertors import Convertor, register_url_convertor

from cspr.jobs.api.deps import Svc
from cspr.jobs.api.errors import ApiError, err

log = logging.getLogger(__name__)

#: Cache-Control of the bundler's hashed assets (their name changes with their content) and of everything else.
IMMUTABLE = "public, max-age=31536000, immutable"
NO_CACHE = "no-cache"


class _ConsolePath(Convertor):
    """A path that is not the API's nor the service's own (``api``, ``docs``, ``redoc``, ``openapi.json``,
    ``health``, ``docs/oauth2-redirect``...)."""

    regex = r"(?!(?:api|docs|redoc|openapi\.json|health)(?:/|$)).*"

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("console", _ConsolePath())

router = APIRouter(include_in_schema=False)


def _not_built(folder: Path) -> HTMLResponse:
    where = html.escape(str(folder))
    return HTMLResponse(
        "<!doctype html><html><head><meta charset=utf-8><title>cspr: console not built</title></head><body>"
        "<h1>The operator console is not built</h1>"
        f"<p>The job service serves it from <code>{where}</code>, which holds no <code>index.html</code>.</p>"
        "<p>Build it with <code>cd frontend &amp;&amp; npm ci &amp;&amp; npm run build</code> (output "
        "<code>frontend/dist</code>), or point <code>CSPR_API_CONSOLE_DIR</code> at a built console, then reload.</p>"
        '<p>The API is up: <a href="/docs">/docs</a>, <a href="/openapi.json">/openapi.json</a>.</p>'
        "</body></html>",
        headers={"Cache-Control": NO_CACHE},
    )


def _inside(folder: Path, rel: str) -> Path | None:
    """folder/rel if it is a file inside folder (no ``..`` or symlink out of it), else None."""
    try:
        root = folder.resolve()
        target = (root / rel).resolve()
    except (OSError, ValueError):
        return None
    if target != root and root in target.parents and target.is_file():
        return target
    return None


@router.api_route("/{path:console}", methods=["GET", "HEAD"])
def console(path: str, svc: Svc) -> Response:
    folder = svc.settings.api_console_dir
    index = folder / "index.html"
    if path.startswith("assets/"):
        found = _inside(folder, path)
        if found is None:
            raise ApiError(404, f"no console asset {path}", [err("not_found", f"no file {path!r} in the console")])
        return FileResponse(found, headers={"Cache-Control": IMMUTABLE})
    if path and (found := _inside(folder, path)) is not None:
        return FileResponse(found, headers={"Cache-Control": NO_CACHE})
    if not index.is_file():
        return _not_built(folder)
    return FileResponse(index, media_type="text/html", headers={"Cache-Control": NO_CACHE})
