"""/healthz and /readyz."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from pidpole.services.migrate import schema_state

from ..deps import DispatcherDep, SettingsDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz() -> dict[str, str]:
    """The process is up (answered on the event loop: it never waits for a computation)."""
    return {"status": "ok"}


@router.get(
    "/readyz",
    responses={503: {"description": "database, schema or broker not ready (which is named)"}},
)
def readyz(settings: SettingsDep, dispatcher: DispatcherDep) -> JSONResponse:
    """The database answers and has the newest schema, and the broker answers."""
    checks = {}
    try:
        checks["database"] = schema_state(settings.database_url)
    except Exception:  # unreachable, or refusing us: no internals to the caller
        checks["database"] = "unreachable"
    ok, message = dispatcher.ready()
    checks["broker"] = "ok" if ok else message
    ready = all(v == "ok" for v in checks.values())
    return JSONResponse(
        status_code=200 if ready else 503,
        content={
            "status": "ready" if ready else "not ready",
            "checks": checks,
            "mode": dispatcher.kind,
        },
        headers={} if ready else {"Retry-After": "5"},
    )
