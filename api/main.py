"""The pidpole HTTP service (FastAPI)."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from pidpole_core import __version__
from services.migrate import upgrade
from services.settings import Settings, get_settings

from .routes import evaluate, health, jobs, plants

log = logging.getLogger("pidpole.api")


def make_dispatcher(settings: Settings):
    if settings.embedded:
        from services.dispatch import EmbeddedDispatcher

        return EmbeddedDispatcher(settings.database_url, settings.embedded_workers)
    from workers.dispatch import CeleryDispatcher

    return CeleryDispatcher(settings)


def create_app(settings: Settings | None = None, *, migrate: bool | None = None) -> FastAPI:
    """Build the app. With no broker, jobs run in-process and the database is migrated at
    start-up, so that the first command just works."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if migrate if migrate is not None else settings.embedded:
            upgrade(settings.database_url)
        app.state.dispatcher = make_dispatcher(settings)
        app.state.dispatcher.resume()
        yield
        app.state.dispatcher.shutdown()

    app = FastAPI(
        title="pidpole",
        version=__version__,
        summary="Robust PID tuning for SOPTD processes by dominant pole placement",
        lifespan=lifespan,
    )
    app.state.settings = settings

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError):
        # the standard 422 body, without echoing large inputs back
        errors = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors()
        ]
        return JSONResponse(status_code=422, content={"detail": errors})

    for router in (jobs.router, plants.router, evaluate.router, health.router):
        app.include_router(router)
    return app
