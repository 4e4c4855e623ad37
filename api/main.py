"""The pidpole HTTP service (FastAPI)."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException

from pidpole_core import __version__
from services.dispatch import Dispatcher
from services.errors import InvalidRequest, QueueUnavailable, TooManyActive
from services.migrate import upgrade
from services.recovery import Sweeper
from services.settings import Settings, get_settings

from .routes import convert, evaluate, health, identify, jobs, plants, rules, studies

log = logging.getLogger(__name__)


def make_dispatcher(settings: Settings) -> Dispatcher:
    if settings.embedded:
        from services.dispatch import EmbeddedDispatcher

        return EmbeddedDispatcher(
            settings.database_url, settings.embedded_workers, settings.heartbeat_interval
        )
    from workers.dispatch import CeleryDispatcher

    return CeleryDispatcher(settings)


def database_problem(exc: BaseException) -> str:
    """What is wrong with the database, in one line for users (no internals)."""
    text = str(getattr(exc, "orig", None) or exc).lower()
    if "no such table" in text or ("relation" in text and "does not exist" in text):
        return "the database has no pidpole schema: run `pidpole migrate`"
    return "the database is unavailable; try again shortly"


def create_app(settings: Settings | None = None, *, migrate: bool | None = None) -> FastAPI:
    """Build the app. With no broker, jobs run in-process and the database is migrated at
    start-up, so that the first command just works."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if migrate if migrate is not None else settings.embedded:
            upgrade(settings.database_url)
        dispatcher = make_dispatcher(settings)
        app.state.dispatcher = dispatcher
        # the recovery sweep: at start-up it resumes what a previous process left unfinished
        sweeper = Sweeper(dispatcher, settings, lease=not settings.embedded).start()
        yield
        sweeper.stop()
        dispatcher.shutdown()

    app = FastAPI(
        title="pidpole",
        version=__version__,
        summary="Robust PID tuning for SOPTD processes by dominant pole placement",
        lifespan=lifespan,
        # operation ids are the route names: generated clients get readable functions
        generate_unique_id_function=lambda route: route.name,
    )
    app.state.settings = settings

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # the standard 422 body, without echoing large inputs back
        errors = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors()
        ]
        return JSONResponse(status_code=422, content={"detail": errors})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):
            # an undecodable body is malformed input like any other: 422 naming the body
            return JSONResponse(
                status_code=422,
                content={
                    "detail": [
                        {
                            "loc": ["body"],
                            "msg": "the body is not valid UTF-8 JSON",
                            "type": "json_invalid",
                        }
                    ]
                },
            )
        if exc.status_code == 405:
            # Starlette names only the first matching route's methods; list them all
            methods = set()
            for route in app.routes:
                regex = getattr(route, "path_regex", None)
                if regex is not None and regex.match(request.url.path):
                    methods |= set(getattr(route, "methods", None) or ())
            headers["Allow"] = ", ".join(sorted(methods))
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

    routers = (jobs, studies, plants, evaluate, identify, convert, rules, health)
    for router in (r.router for r in routers):
        app.include_router(router)
    return app
