"""Dependencies: settings, database session, caller identity, dispatcher (``Annotated``
aliases, as the routes take them)."""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Iterator
from typing import Annotated, Any, cast

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from pidpole.services.db import get_sessionmaker
from pidpole.services.dispatch import Dispatcher
from pidpole.services.settings import Settings

from .limits import valid_key

_bearer = HTTPBearer(auto_error=False, description="an API key, when the service has keys")


def get_settings(request: Request) -> Settings:
    return cast(Settings, request.app.state.settings)


SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_session(settings: SettingsDep) -> Iterator[Session]:
    session = get_sessionmaker(settings.database_url)()
    try:
        yield session
    finally:
        session.close()


def get_owner(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> str | None:
    """The caller's identity: a hash of its key (``None`` when the service has no keys)."""
    if not settings.keys:
        return None
    key = None if credentials is None else valid_key(settings, f"Bearer {credentials.credentials}")
    if key is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a valid API key is required",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return hashlib.sha256(key.encode()).hexdigest()[:32]


def get_dispatcher(request: Request) -> Dispatcher:
    return cast(Dispatcher, request.app.state.dispatcher)


def compute_slot(request: Request, settings: SettingsDep) -> Iterator[None]:
    """A slot of the synchronous computations (``PIDPOLE_COMPUTE_SLOTS`` at once): a request
    waits ``PIDPOLE_COMPUTE_WAIT`` seconds for one, then gets 503 with ``Retry-After``, so a
    burst of heavy requests queues neither the process nor its health checks."""
    slots = cast(threading.BoundedSemaphore, request.app.state.compute_slots)
    if not slots.acquire(timeout=settings.compute_wait):
        raise HTTPException(
            status.HTTP_503_SERVICE_UNAVAILABLE,
            "the service is busy with other computations; try again shortly",
            headers={"Retry-After": "1"},
        )
    try:
        yield
    finally:
        slots.release()


SessionDep = Annotated[Session, Depends(get_session)]
#: taken by a route whose computation is synchronous (evaluate, identify, convert, ...)
ComputeSlot = Depends(compute_slot)
BUSY_RESPONSES: dict[int | str, dict[str, Any]] = {
    503: {"description": "every computation slot is busy (Retry-After)"}
}
#: taken by a route with a request body: the body-size limit (PIDPOLE_MAX_BODY_BYTES) answers
#: before any of it is parsed
BODY_RESPONSES: dict[int | str, dict[str, Any]] = {
    413: {"description": "the body is larger than this service takes"}
}
OwnerDep = Annotated[str | None, Depends(get_owner)]
DispatcherDep = Annotated[Dispatcher, Depends(get_dispatcher)]

#: Documented on every /v1 route: with keys configured, a missing or wrong key is a 401.
AUTH_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"description": "missing or invalid API key (when the service has keys)"}
}
