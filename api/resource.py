"""One resource implementation for every kind of job the service runs: submit (202 with
``Location``), list, status, result and cancel, parameterised by a :class:`JobKind`.

Design jobs (``/v1/jobs``) and studies (``/v1/studies``) are two kinds; a new kind declares its
nouns, models and service functions once and gets the five routes, with the same status codes,
limits and answers as the others. A kind's own routes (a job's points, a study's report) are
added to the router this returns.
"""

from __future__ import annotations

import asyncio
import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response, status
from pydantic import BaseModel
from sqlalchemy.orm import Session

from pidpole.services.db import get_sessionmaker
from pidpole.services.dispatch import Dispatcher
from pidpole.services.queries import owned_by, page, status_filter
from pidpole.services.settings import Settings

from .answers import MAX_OFFSET, get_owned, require_succeeded
from .deps import AUTH_RESPONSES, BODY_RESPONSES, DispatcherDep, OwnerDep, SessionDep
from .schemas import Status

__all__ = ["JobKind", "parameter", "resource_router"]

#: a kind's submission: ``(session, settings, owner, dispatcher, request) -> row``
Submit = Callable[[Session, Settings, "str | None", Dispatcher, Any], Any]


@dataclass(frozen=True)
class JobKind:
    """What the routes of one kind of job need to know."""

    noun: str  # "job": in messages, the path parameter (``job_id``) and operation ids
    plural: str  # "jobs": the path (/v1/jobs) and the listing's operation id
    model: Any  # the ORM class of the rows: Job, Study
    request: type[BaseModel]
    out: type[BaseModel]
    page: type[BaseModel]
    result: type[BaseModel]
    to_out: Callable[[Any], BaseModel]
    submit: Submit
    #: cancel the row (not committed): ``(owner id, task ids)`` of what to revoke
    cancel: Callable[[Session, Any], list[tuple[str, list[str]]]]
    docs: dict[str, str]  # operation -> its description (submit, list, get, result, cancel)
    #: the result route's operation id (``get_result`` for jobs, as published before)
    result_name: str = ""
    #: extra query parameters of the listing and the conditions they make
    filters: Sequence[inspect.Parameter] = ()
    #: False when the kind's module declares its own submit route (a body of another type)
    submit_route: bool = True
    where: Callable[[dict[str, Any]], list[Any]] = lambda _values: []

    @property
    def id_param(self) -> str:
        return f"{self.noun}_id"


def _endpoint(
    body: Callable[..., Any], name: str, params: Sequence[inspect.Parameter], returns: Any
) -> Callable[..., Any]:
    """``body(**values)`` as a route function named ``name`` whose signature FastAPI reads
    (the kind's names and types in the parameters)."""
    body.__name__ = body.__qualname__ = name
    signature = inspect.Signature(list(params), return_annotation=returns)
    setattr(body, "__signature__", signature)  # noqa: B010 (a function type has no such field)
    return body


def parameter(
    name: str, annotation: Any, default: Any = inspect.Parameter.empty
) -> inspect.Parameter:
    """A route function's parameter (keyword-only: FastAPI passes every value by name)."""
    kind = inspect.Parameter.KEYWORD_ONLY
    return inspect.Parameter(name, kind, annotation=annotation, default=default)


#: the answers of a submission besides its 202
SUBMIT_RESPONSES: dict[int | str, dict[str, Any]] = {
    **BODY_RESPONSES,
    422: {"description": "invalid request, the field is named"},
    503: {"description": "the broker is unreachable; nothing was queued"},
}


def resource_router(kind: JobKind) -> APIRouter:
    """``/v1/<plural>``: submit, list, get, result and cancel for ``kind``."""
    prefix = f"/v1/{kind.plural}"
    router = APIRouter(prefix=prefix, tags=[kind.plural], responses=AUTH_RESPONSES)
    noun, id_param = kind.noun, kind.id_param
    missing: dict[int | str, dict[str, Any]] = {404: {"description": f"no such {noun}"}}
    session, owner = parameter("session", SessionDep), parameter("owner", OwnerDep)

    def own(values: dict[str, Any]) -> Any:
        return get_owned(values["session"], kind.model, values[id_param], values["owner"], noun)

    async def submit(**v: Any) -> Response:
        # the settings and the dispatcher from the app's state, not as dependencies: FastAPI
        # solving them was a fifth of the event loop's share of a submission
        state = v["http"].app.state
        settings: Settings = state.settings

        # the whole submission in one thread of the submitters' pool, its session opened and
        # closed there: a session dependency and a plain function would hop three times
        def work() -> tuple[str, BaseModel]:
            with get_sessionmaker(settings.database_url)() as session:
                row = kind.submit(session, settings, v["owner"], state.dispatcher, v["request"])
                return row.id, kind.to_out(row)

        row_id, out = await asyncio.get_running_loop().run_in_executor(state.submitters, work)
        # the document as the response model writes it, without FastAPI validating the model
        # it was built as once more (a submission's answer is on every client's path)
        return Response(
            out.model_dump_json(),
            status.HTTP_202_ACCEPTED,
            {"Location": f"{prefix}/{row_id}"},
            media_type="application/json",
        )

    if kind.submit_route:
        router.add_api_route(
            "",
            _endpoint(
                submit,
                f"submit_{noun}",
                [parameter("request", kind.request), parameter("http", Request), owner],
                kind.out,
            ),
            methods=["POST"],
            status_code=status.HTTP_202_ACCEPTED,
            response_model=kind.out,
            description=kind.docs["submit"],
            responses=SUBMIT_RESPONSES
            | {429: {"description": f"too many active {kind.plural} for this key"}},
        )

    def list_rows(**v: Any) -> BaseModel:
        where = [owned_by(kind.model, v["owner"])]
        if v["status_"] is not None:
            where.append(status_filter(kind.model, v["status_"]))
        where += kind.where(v)
        total, rows = page(v["session"], kind.model, where, v["limit"], v["offset"])
        return kind.page(
            items=[kind.to_out(r) for r in rows], total=total, limit=v["limit"], offset=v["offset"]
        )

    router.add_api_route(
        "",
        _endpoint(
            list_rows,
            f"list_{kind.plural}",
            [
                session,
                owner,
                parameter("status_", Annotated[Status | None, Query(alias="status")], None),
                *kind.filters,
                parameter("limit", Annotated[int, Query(ge=1, le=500)], 50),
                parameter("offset", Annotated[int, Query(ge=0, le=MAX_OFFSET)], 0),
            ],
            kind.page,
        ),
        methods=["GET"],
        response_model=kind.page,
        description=kind.docs["list"],
    )

    router.add_api_route(
        f"/{{{id_param}}}",
        _endpoint(
            lambda **v: kind.to_out(own(v)),
            f"get_{noun}",
            [parameter(id_param, str), session, owner],
            kind.out,
        ),
        methods=["GET"],
        response_model=kind.out,
        description=kind.docs["get"],
        responses=missing,
    )

    router.add_api_route(
        f"/{{{id_param}}}/result",
        _endpoint(
            lambda **v: require_succeeded(own(v), noun).document,
            kind.result_name or f"get_{noun}_result",
            [parameter(id_param, str), session, owner],
            dict[str, Any],
        ),
        methods=["GET"],
        response_model=kind.result,
        description=kind.docs["result"],
        responses={**missing, 409: {"description": f"the {noun} has not succeeded (yet)"}},
    )

    def cancel(**v: Any) -> BaseModel:
        row = own(v)
        revoke = kind.cancel(v["session"], row)
        v["session"].commit()
        for owner_id, task_ids in revoke:
            try:
                v["dispatcher"].revoke(owner_id, task_ids)
            except Exception:  # tasks also check the status before running
                pass
        v["session"].refresh(row)
        return kind.to_out(row)

    router.add_api_route(
        f"/{{{id_param}}}",
        _endpoint(
            cancel,
            f"delete_{noun}",
            [parameter(id_param, str), session, owner, parameter("dispatcher", DispatcherDep)],
            kind.out,
        ),
        methods=["DELETE"],
        response_model=kind.out,
        description=kind.docs["cancel"],
        responses=missing,
    )
    return router
