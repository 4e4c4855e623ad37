"""Dependencies: settings, database session, caller identity, dispatcher."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from services.db import get_sessionmaker
from services.settings import Settings

_bearer = HTTPBearer(auto_error=False, description="an API key, when the service has keys")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(settings: Settings = Depends(get_settings)) -> Iterator[Session]:
    session = get_sessionmaker(settings.database_url)()
    try:
        yield session
    finally:
        session.close()


def get_owner(
    settings: Settings = Depends(get_settings),
    credentials: HTTPAuthorizationCredentials | None = Depends(_bearer),
) -> str | None:
    """The caller's identity: a hash of its key (``None`` when the service has no keys)."""
    keys = settings.keys
    if not keys:
        return None
    if credentials is None or credentials.credentials not in keys:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a valid API key is required",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return hashlib.sha256(credentials.credentials.encode()).hexdigest()[:32]


def get_dispatcher(request: Request):
    return request.app.state.dispatcher


#: Documented on every /v1 route: with keys configured, a missing or wrong key is a 401.
AUTH_RESPONSES = {401: {"description": "missing or invalid API key (when the service has keys)"}}
