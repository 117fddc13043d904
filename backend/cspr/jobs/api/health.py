"""The service routes: ``/health`` (liveness, no auth), ``/api/v1/whoami`` and ``/api/v1/session`` (the caller's
role and what it may do)."""

from __future__ import annotations

from fastapi import APIRouter

from cspr.jobs.api import API
from cspr.jobs.api.deps import Reader, Svc
from cspr.jobs.api.errors import responses
from cspr.jobs.schemas import PermissionPublic, SessionPublic, TokenInfo
from cspr.jobs.security import PERMISSIONS, ROBOT_COMMANDS, roles_doc

router = APIRouter(tags=["service"])


@router.get("/health", summary="Liveness of the job service (no auth)")
def health() -> dict[str, str]:
    return {"status": "ok"}


@router.get(
    f"{API}/whoami",
    responses=responses("read"),
    summary="The caller's token name and role",
    description=roles_doc("read"),
)
def whoami(p: Reader) -> TokenInfo:
    return TokenInfo(name=p.name, role=p.role)  # type: ignore[arg-type]


@router.get(
    f"{API}/session",
    responses=responses("read"),
    summary="The caller's role and, for every permission, whether it has it and, if not, the role needed",
    description="The operator console reads it to disable what the role may not do and say why. `robot_commands` "
    "maps each robot command verb to the permission it needs; `viewer_url` is the live 3D view to link to. "
    + roles_doc("read"),
)
def session(p: Reader, svc: Svc) -> SessionPublic:
    perms = [
        PermissionPublic(
            permission=key,
            covers=perm.covers,
            roles=list(perm.roles),  # type: ignore[arg-type]
            allowed=p.may(key),
            reason="" if p.may(key) else f"needs role {' or '.join(perm.roles)} (this token's role is {p.role})",
        )
        for key, perm in PERMISSIONS.items()
    ]
    s = svc.settings
    viewer = s.api_viewer_url or f"http://{s.viz_host}:{s.viz_port}/"
    return SessionPublic(  # type: ignore[arg-type]
        name=p.name, role=p.role, permissions=perms, robot_commands=dict(ROBOT_COMMANDS), viewer_url=viewer
    )
