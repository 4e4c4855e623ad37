"""Dependencies: settings, database session, caller identity, dispatcher (``Annotated``
aliases, as the routes take them)."""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import AsyncIterator
from typing import Annotated, Any, cast

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from pidpole.services.db import get_sessionmaker
from pidpole.services.dispatch import Dispatcher
from pidpole.services.settings import Settings

from .limits import valid_key

_bearer = HTTPBearer(auto_error=False, description="an API key, when the service has keys")


# Dependencies that do no I/O are coroutines: FastAPI runs a plain function in a worker
# thread, and each such hop costs a request more than the work (a submission took seven).


async def get_settings(request: Request) -> Settings:
    return cast(Settings, request.app.state.settings)


SettingsDep = Annotated[Settings, Depends(get_settings)]


async def get_session(settings: SettingsDep) -> AsyncIterator[Session]:
    # a session connects only when the route uses it (in the route's thread); closing it
    # returns the connection to the pool, a round trip on PostgreSQL: in a thread
    session = get_sessionmaker(settings.database_url)()
    try:
        yield session
    finally:
        if session.in_transaction():  # holds a connection: its return is I/O
            await run_in_threadpool(session.close)
        else:  # committed or never used: nothing to return, no thread hop
            session.close()


async def get_owner(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> str | None:
    """The caller's identity: a hash of its key (``None`` when the service has no keys)."""
    # the settings read here, not as a dependency: every /v1 request solves this one
    settings = cast(Settings, request.app.state.settings)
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


async def get_dispatcher(request: Request) -> Dispatcher:
    return cast(Dispatcher, request.app.state.dispatcher)


class ComputeSlots:
    """``PIDPOLE_COMPUTE_SLOTS`` synchronous computations at once. A request waits for a slot
    on the event loop (an asyncio semaphore), never in a worker thread: a burst of
    computations waiting cannot take the threads that status reads and health checks need."""

    def __init__(self, n: int):
        self.n = n
        self._loop: asyncio.AbstractEventLoop | None = None
        self._semaphore = asyncio.Semaphore(n)

    def _of_this_loop(self) -> asyncio.Semaphore:
        # a semaphore belongs to one event loop; a test client may start a new one
        loop = asyncio.get_running_loop()
        if self._loop is not loop:
            self._loop, self._semaphore = loop, asyncio.Semaphore(self.n)
        return self._semaphore

    async def acquire(self, timeout: float) -> bool:
        """Take a slot within ``timeout`` seconds (at once when one is free)."""
        slots = self._of_this_loop()
        if not slots.locked():
            await slots.acquire()  # free: returns without waiting
            return True
        try:
            await asyncio.wait_for(slots.acquire(), max(timeout, 1e-3))
        except asyncio.TimeoutError:
            return False
        return True

    def release(self) -> None:
        self._semaphore.release()


async def compute_slot(request: Request, settings: SettingsDep) -> AsyncIterator[None]:
    """A slot of the synchronous computations: a request waits ``PIDPOLE_COMPUTE_WAIT``
    seconds for one, then gets 503 with ``Retry-After``, so a burst of heavy requests queues
    neither the process nor its health checks. The body has arrived whole before this runs
    (:class:`~pidpole.api.limits.RequestLimits`)."""
    slots = cast(ComputeSlots, request.app.state.compute_slots)
    if not await slots.acquire(settings.compute_wait):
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
    408: {"description": "the body stopped arriving for PIDPOLE_BODY_TIMEOUT seconds"},
    413: {"description": "the body is larger than this service takes"},
    415: {"description": "the body is not application/json (text/csv where a route reads it)"},
}
OwnerDep = Annotated[str | None, Depends(get_owner)]
DispatcherDep = Annotated[Dispatcher, Depends(get_dispatcher)]

#: Documented on every /v1 route: with keys configured, a missing or wrong key is a 401.
AUTH_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"description": "missing or invalid API key (when the service has keys)"}
}
