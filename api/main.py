"""The pidpole HTTP service (FastAPI)."""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import signal
import threading
import time
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.staticfiles import StaticFiles

from pidpole.services.db import Checkpointer
from pidpole.services.dispatch import Dispatcher
from pidpole.services.errors import InvalidRequest, QueueUnavailable, TooManyActive
from pidpole.services.migrate import upgrade
from pidpole.services.recovery import Sweeper
from pidpole.services.settings import Settings, get_settings
from pidpole_core import __version__
from pidpole_core.tuning.pipeline.compiled import warm_up

from .answers import collapse
from .deps import ComputeSlots
from .limits import HttpDetails, RequestLimits
from .offload import Offload
from .routes import (
    certifications,
    convert,
    docs,
    evaluate,
    fleets,
    health,
    identify,
    jobs,
    plants,
    rules,
    studies,
    ui,
)

log = logging.getLogger(__name__)

#: threads that run the submissions of jobs, studies and certifications (a fleet's, which
#: encodes its loops' data first, runs in AnyIO's)
SUBMITTERS = 8


def make_dispatcher(settings: Settings) -> Dispatcher:
    if settings.embedded:
        from pidpole.services.dispatch import EmbeddedDispatcher

        return EmbeddedDispatcher(
            settings.database_url,
            settings.embedded_workers,
            settings.heartbeat_interval,
            settings.embedded_threads,
        )
    from pidpole.workers.dispatch import CeleryDispatcher

    return CeleryDispatcher(settings)


def allowed_methods(app: FastAPI, scope: dict[str, Any] | Any) -> list[str]:
    """The methods some route answers at ``scope``'s path (HEAD wherever GET is)."""
    found = set()
    for method in ("GET", "POST", "PUT", "PATCH", "DELETE"):
        probe = {**scope, "method": method}
        if any(route.matches(probe)[0] == Match.FULL for route in app.router.routes):
            found.add(method)
    if "GET" in found:
        found.add("HEAD")
    return sorted(found)


def parse_problem(cause: BaseException | None) -> str:
    """Why a body could not be read as JSON, in the user's terms."""
    if isinstance(cause, RecursionError):
        return "the body is nested too deeply to be read as JSON"
    if isinstance(cause, UnicodeDecodeError):
        return "the body is not valid UTF-8"
    if type(cause) is ValueError:
        # json.loads raises JSONDecodeError for bad syntax (FastAPI answers that itself); a
        # plain ValueError is int()'s limit on the digits of a number
        return "a number in the body has too many digits (at most 4300)"
    return "the body could not be read as JSON"


def database_problem(exc: BaseException) -> str:
    """What is wrong with the database, in one line for users (no internals)."""
    orig = getattr(exc, "orig", None) or exc
    # PostgreSQL says which error by its SQLSTATE (42P01: undefined table); SQLite's driver
    # has no code for it, only its message
    undefined = getattr(orig, "sqlstate", None) == "42P01"
    if undefined or "no such table" in str(orig).lower():
        return "the database has no pidpole schema: run `pidpole migrate`"
    return "the database is unavailable; try again shortly"


def app_from_environment() -> FastAPI:
    """The app of one process of ``pidpole serve --workers N`` (uvicorn's factory, called in
    each process it starts): :func:`create_app` with the settings of the environment. The
    process stops itself (SIGTERM: its app shuts down) when the supervising process is gone,
    killed say; a process that cannot build the app ends with uvicorn's start-up failure, which
    stops the supervisor (any other status, it starts the process again, for ever)."""
    from uvicorn.config import STARTUP_FAILURE

    try:
        app = create_app(get_settings())
    except Exception:
        log.exception("the app could not be built")
        raise SystemExit(STARTUP_FAILURE) from None
    threading.Thread(target=_stop_when_orphaned, args=(os.getppid(),), daemon=True,
                     name="pidpole-parent-watch").start()  # fmt: skip
    return app


def _stop_when_orphaned(parent: int, interval: float = 1.0) -> None:
    # uvicorn's processes do not watch their supervisor: killed, it left them serving the port
    while os.getppid() == parent:
        time.sleep(interval)
    log.warning("the supervising process %d is gone: stopping", parent)
    os.kill(os.getpid(), signal.SIGTERM)


def create_app(settings: Settings | None = None, *, migrate: bool | None = None) -> FastAPI:
    """Build the app. With no broker, jobs run in-process and the database is migrated at
    start-up, so that the first command just works."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if migrate if migrate is not None else settings.embedded:
            upgrade(settings.database_url)
        # the compiled kernels loaded before the first request: loading them holds the
        # interpreter, and a request that did it would stall /healthz meanwhile
        await asyncio.to_thread(warm_up)
        dispatcher = make_dispatcher(settings)
        app.state.dispatcher = dispatcher
        # the submissions' threads: a burst of them waits here, never in the threads status
        # reads need (one key's admissions run one at a time anyway); a hop to this pool
        # costs two thirds of one to AnyIO's
        submitters = ThreadPoolExecutor(SUBMITTERS, thread_name_prefix="pidpole-submit")
        app.state.submitters = submitters
        # the recovery sweep: at start-up it resumes what a previous process left unfinished
        sweeper = Sweeper(dispatcher, settings, lease=not settings.embedded).start()
        checkpointer = Checkpointer(settings.database_url).start()
        # what start-up made lives as long as the process: out of the collector's full passes,
        # which then scan only what requests allocate (a full pass holds the interpreter).
        # Garbage is collected first: frozen, an earlier app's cycles (its engines, their
        # SQLite files) would stay for good in a process that makes many apps (the tests)
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            submitters.shutdown(wait=True)  # the submissions in progress end first
            sweeper.stop()
            checkpointer.stop()
            dispatcher.shutdown()
            app.state.offload.shutdown()
            gc.unfreeze()  # this app, once unreachable, is the collector's again

    app = FastAPI(
        title="pidpole",
        version=__version__,
        summary="Robust PID tuning for SOPTD processes by dominant pole placement",
        lifespan=lifespan,
        # operation ids are the route names: generated clients get readable functions
        generate_unique_id_function=lambda route: route.name,
        # /docs and /redoc are ours (routes/docs.py): served from the package, no CDN
        docs_url=None,
        redoc_url=None,
        swagger_ui_oauth2_redirect_url=None,
    )
    app.state.settings = settings
    app.state.compute_slots = ComputeSlots(settings.compute_slots)
    app.state.offload = Offload(settings.fit_processes)
    app.add_middleware(RequestLimits, settings=settings)
    app.add_middleware(HttpDetails)  # outermost: its headers are on every answer

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception) -> JSONResponse:
        # a bug, never the client's input (the tests hold hostile inputs to 4xx): logged
        # with its traceback here, and a clean answer without it there
        log.error("unhandled %s on %s %s", type(exc).__name__, request.method,
                  request.url.path, exc_info=exc)  # fmt: skip
        return JSONResponse(
            status_code=500,
            content={"detail": "internal error (logged by the service); please report it"},
        )

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": collapse(exc.errors())})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 400 and exc.__cause__ is not None:
            # FastAPI's "error parsing the body" (raised from the parser's error; ours are raised
            # from None): malformed input like any other, 422 naming the body
            detail = [
                {"loc": ["body"], "msg": parse_problem(exc.__cause__), "type": "json_invalid"}
            ]
            return JSONResponse(status_code=422, content={"detail": detail})
        if exc.status_code == 405:
            # Starlette names only the first matching route's methods; list every route's
            headers["Allow"] = ", ".join(allowed_methods(app, request.scope))
        return JSONResponse(
            status_code=exc.status_code, content={"detail": exc.detail}, headers=headers
        )

    # the service layer's typed errors, one answer each
    @app.exception_handler(InvalidRequest)
    async def _invalid(_request: Request, exc: InvalidRequest) -> JSONResponse:
        detail = [{"loc": list(exc.field), "msg": str(exc), "type": "value_error"}]
        return JSONResponse(status_code=422, content={"detail": detail})

    @app.exception_handler(TooManyActive)
    async def _busy(_request: Request, exc: TooManyActive) -> JSONResponse:
        return JSONResponse(
            status_code=429,
            content={"detail": str(exc)},
            headers={"Retry-After": str(exc.retry_after)},
        )

    @app.exception_handler(QueueUnavailable)
    async def _unavailable(_request: Request, exc: QueueUnavailable) -> JSONResponse:
        return JSONResponse(
            status_code=503,
            content={"detail": str(exc), **exc.record},
            headers={"Retry-After": "5"},
        )

    @app.exception_handler(sa_exc.ProgrammingError)
    @app.exception_handler(sa_exc.OperationalError)
    @app.exception_handler(sa_exc.InterfaceError)
    @app.exception_handler(sa_exc.TimeoutError)
    async def _database(_request: Request, exc: Exception) -> JSONResponse:
        # the database is down or has no schema: say which, never a traceback
        log.warning("database error: %s", str(exc).splitlines()[0][:300])
        return JSONResponse(
            status_code=503,
            content={"detail": database_problem(exc)},
            headers={"Retry-After": "5"},
        )

    routers = [jobs, studies, certifications, fleets, plants, evaluate, identify, convert, rules]
    routers += [health, docs]
    for router in (r.router for r in [*routers, ui]):
        app.include_router(router)
    app.mount("/ui/static", StaticFiles(directory=ui.STATIC), name="ui-static")
    app.mount(docs.STATIC_URL, StaticFiles(directory=docs.STATIC), name="static-offline-docs")
    return app
