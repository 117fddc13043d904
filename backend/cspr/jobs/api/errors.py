"""The job service's one error body (:class:`~cspr.jobs.schemas.ErrorResponse`): the exception that carries it,
the handlers that answer it, and the OpenAPI ``responses`` a route declares."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from cspr.jobs.schemas import ErrorItem, ErrorReference, ErrorResponse
from cspr.jobs.security import PERMISSIONS, ROLES


class ApiError(Exception):
    """An error answered as ErrorResponse with a status code."""

    def __init__(self, status: int, message: str, errors: list[ErrorItem] | None = None, headers: dict | None = None):
        self.status = status
        self.message = message
        self.errors = errors or []
        self.headers = headers
        super().__init__(message)


def err(error_type: str, description: str, hint: str = "", **refs: object) -> ErrorItem:
    """One item of an error body: its type, description, hint and references (``key=value``)."""
    return ErrorItem(
        error_type=error_type,
        error_description=description,
        error_references=[ErrorReference(reference_key=k, reference_value=str(v)) for k, v in refs.items()],
        hint=hint,
    )


_STATUS_TEXT = {
    400: "Malformed request: the body could not be read (e.g. not UTF-8)",
    401: "Missing, malformed, unknown or revoked token",
    403: "The token's role may not do this",
    404: "No such job or robot",
    409: "Conflict: the job's state does not allow it, or the client_ref was used for another request",
    413: "Request body too large (with a Content-Length or chunked)",
    422: "Invalid request: the field, path segment, pose and reason in `errors`",
    429: "Too many requests (the token's read or write rate limit): retry after the Retry-After header's seconds",
    503: "The robot's control service does not answer",
}


def responses(
    *permissions: str, codes: tuple[int, ...] = (), body: bool = False, text: dict[int, str] | None = None
) -> dict[int | str, dict[str, Any]]:
    """The error responses a route can really give (OpenAPI ``responses``).

    From the permissions the route checks: 401 always (a malformed, unknown or revoked token is refused whatever
    the anonymous role), 403 if some role lacks one of them, 429 if one is rate-limited. From ``body``: 400, 413 and
    422. Then the route's own ``codes`` (404, 409, 422 of a path or query, 503); ``text`` overrides descriptions."""
    out = {401, *codes}
    if any(set(ROLES) - set(PERMISSIONS[k].roles) for k in permissions):
        out.add(403)
    if any(PERMISSIONS[k].rate_limited for k in permissions):
        out.add(429)
    if body:
        out |= {400, 413, 422}
    desc = dict(_STATUS_TEXT)
    if len(permissions) == 1:
        desc[403] = f"The token's role may not do this: it needs {' or '.join(PERMISSIONS[permissions[0]].roles)}"
    desc.update(text or {})
    return {c: {"model": ErrorResponse, "description": desc[c]} for c in sorted(out)}


async def _api_error(_req: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ApiError)
    body = ErrorResponse(message=exc.message, errors=exc.errors)
    return JSONResponse(body.model_dump(mode="json"), status_code=exc.status, headers=exc.headers)


async def _validation_error(_req: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    items = []
    for e in exc.errors():
        loc = [str(p) for p in e.get("loc", ())]
        where = ".".join(loc[1:] if loc and loc[0] in ("body", "query", "path", "header") else loc)
        kind = e.get("type", "value_error")
        hint = {
            "missing": "add the field",
            "extra_forbidden": "remove the field (see the OpenAPI schema for the allowed ones)",
            "json_invalid": "send valid JSON",
        }.get(kind, "see the OpenAPI schema for the field's type, range and unit")
        items.append(
            err(
                "validation_error",
                f"{where or 'request'}: {e.get('msg', 'invalid')}",
                hint,
                field=where,
                location=loc[0] if loc else "",
                kind=kind,
            )
        )
    body = ErrorResponse(message="invalid request", errors=items)
    return JSONResponse(body.model_dump(mode="json"), status_code=422)


async def _http_error(_req: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    body = ErrorResponse(message=str(exc.detail), errors=[err("http_error", str(exc.detail))])
    return JSONResponse(body.model_dump(mode="json"), status_code=exc.status_code, headers=exc.headers)


def install_error_handlers(app: FastAPI) -> None:
    """Every error the app answers has the ErrorResponse body: ours, pydantic's (422) and Starlette's (404, 405)."""
    app.add_exception_handler(ApiError, _api_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
