"""/v1/fleets: every loop of a plant identified and tuned, in batches over the workers
(:mod:`pidpole.services.runs`): submit a long CSV (``text/csv``, the options as query
parameters) or JSON; list, status, result and cancel from :mod:`pidpole.api.resource`; a
result's loops in pages and as CSV."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Annotated, Any, cast

import numpy as np
from fastapi import HTTPException, Query, Request, Response, status
from fastapi.responses import PlainTextResponse
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from pidpole.services.models import Fleet, Run
from pidpole.services.queries import public_status
from pidpole.services.runs import cancel_run
from pidpole.services.schemas import FleetIn, FleetOptions
from pidpole.services.submission import submit_fleet
from pidpole_core.exceptions import DataError, OptionError
from pidpole_core.fleet import LoopData, read_long
from pidpole_core.fleet.tune import write_csv
from pidpole_core.plants.logs import decode

from ..answers import (
    MAX_OFFSET,
    body_file_lost,
    collapse,
    get_owned,
    read_json,
    require_succeeded,
    unprocessable,
)
from ..deps import DispatcherDep, OwnerDep, SessionDep, SettingsDep
from ..limits import body_source
from ..offload import Offload
from ..resource import SUBMIT_RESPONSES, JobKind, resource_router
from ..schemas import FleetLoopsPage, FleetOut, FleetPage, FleetResultOut, Progress


def _out(run: Run) -> FleetOut:
    return FleetOut(
        id=run.id,
        status=public_status(run.status),
        progress=Progress(done=run.units_done, total=run.units_total),
        created_at=run.created_at,
        started_at=run.started_at,
        finished_at=run.finished_at,
        error=run.error,
        request=run.request,
    )


FLEETS = JobKind(
    noun="fleet",
    plural="fleets",
    model=Fleet,
    request=FleetIn,
    out=FleetOut,
    page=FleetPage,
    result=FleetResultOut,
    to_out=_out,
    submit=lambda *_args: None,  # its own route below (a CSV body or JSON)
    cancel=cancel_run,
    docs={
        "submit": "",
        "list": "The caller's fleets, newest first.",
        "get": "Status and progress (loops tuned of all).",
        "result": "The fleet's document, the same as ``pidpole fleet --json``: every loop's "
        "model, controller, SIMC beside it or why it is not tuned; the summary and ranking.",
        "cancel": "Cancel a fleet; loops not tuned yet are not.",
    },
    submit_route=False,
)
router = resource_router(FLEETS)

_CSV_SCHEMA = {
    "type": "string",
    "description": "a long-format log: a header row, a row per sample, a loop-id column",
}


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=FleetOut,
    responses=SUBMIT_RESPONSES
    | {
        413: {"description": "more rows than the service takes (PIDPOLE_MAX_FLEET_ROWS)"},
        429: {"description": "too many active fleets for this key"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": FleetIn.model_json_schema()},
                "text/csv": {"schema": _CSV_SCHEMA},
            },
        }
    },
)
async def submit_fleet_route(
    request: Request,
    response: Response,
    session: SessionDep,
    settings: SettingsDep,
    owner: OwnerDep,
    dispatcher: DispatcherDep,
    loop: Annotated[str | None, Query(description="CSV: the loop-id column")] = None,
    time: Annotated[str, Query(description="CSV: the time column (name or number)")] = "t",
    input: Annotated[str, Query(description="CSV: the input column")] = "u",
    output: Annotated[str, Query(description="CSV: the output column")] = "y",
    delimiter: Annotated[
        str | None, Query(description="CSV: ',', ';', 'tab', 'whitespace'")
    ] = None,
    decimal: Annotated[str | None, Query(description="CSV: '.' or ','")] = None,
    time_unit: Annotated[str, Query(description="CSV: s, ms, min or h")] = "s",
    samples: Annotated[int, Query(ge=1, description="CSV: samples of each design")] = 20_000,
    seed: Annotated[int, Query(ge=0, le=2**63 - 1)] = 0,
    preset: Annotated[str, Query(description="CSV: stated or published")] = "published",
    box_scale: Annotated[str, Query(description="CSV: absolute or plant")] = "plant",
    max_ms: Annotated[float | None, Query(gt=1, le=1e6)] = None,
    structure: Annotated[str, Query(description="CSV: auto, foptd, overdamped, ...")] = "auto",
    max_nrmse: Annotated[float, Query(gt=0, le=1000)] = 30.0,
    certify: Annotated[bool, Query(description="CSV: certify each controller")] = False,
    batch: Annotated[int, Query(ge=1, le=1000, description="CSV: loops per piece")] = 20,
) -> FleetOut:
    """Queue a fleet: a long-format CSV (``text/csv``; its columns and the options as query
    parameters, named as ``pidpole fleet``'s flags) or JSON ``{"loops": [{"loop", "t", "u",
    "y"}], "current": {loop: [Kp, Ki, Kd]}, ...options}``; 202 with ``Location``."""
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    offload = cast(Offload, request.app.state.offload)
    current = None
    if kind == "text/csv":
        if loop is None:
            raise unprocessable(("query", "loop"), "a long CSV needs loop, its loop-id column")
        query = {"samples": samples, "seed": seed, "preset": preset, "box_scale": box_scale,
                 "max_ms": max_ms, "structure": structure, "max_nrmse": max_nrmse,
                 "certify": certify, "batch": batch}  # fmt: skip
        try:
            options = FleetOptions.model_validate(query)
        except ValidationError as exc:
            errors = [{**e, "loc": ("query", *e["loc"])} for e in exc.errors()]
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, collapse(errors)) from None
        columns = {"loop": loop, "time": time, "input": input, "output": output,
                   "delimiter": delimiter, "decimal": decimal, "time_unit": time_unit}  # fmt: skip
        # parsed in the fit pool's process (api.offload) from the file the body was written to
        # as it arrived (api.limits): a plant's long CSV would hold this process's interpreter
        # for seconds, and its memory
        source = await body_source(request)
        loops = await offload.run(_read_csv, source, columns, settings.max_fleet_loops)
        record: dict[str, Any] = {"format": "csv", **columns, **options.model_dump()}
    else:
        options, loops, current = await offload.run(
            _read_json, await request.body(), settings.max_fleet_rows, settings.max_fleet_loops
        )
        record = {"format": "json", **options.model_dump()}
    record["loops"] = len(loops)
    run = await run_in_threadpool(
        submit_fleet, session, settings, owner, dispatcher, loops, options, current, record
    )
    response.headers["Location"] = f"/v1/fleets/{run.id}"
    return _out(run)


def _read_json(
    raw: bytes, max_rows: int, max_loops: int
) -> tuple[FleetOptions, list[LoopData], dict[str, Any] | None]:
    """The options, loops and current controllers of a JSON body, or its 413/422 (the
    samples counted before any array is made of them)."""
    body = read_json(raw, FleetIn)
    rows = sum(len(d.t) for d in body.loops)
    if rows > max_rows:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"at most {max_rows} samples")
    if len(body.loops) > max_loops:
        raise unprocessable(("body", "loops"), f"at most {max_loops} loops")
    options = FleetOptions.model_validate(body.model_dump(exclude={"loops", "current"}))
    return options, [_loop_of(d) for d in body.loops], body.current


def _loop_of(d: Any) -> LoopData:
    t = np.asarray(d.t, dtype=float)
    interval = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    return LoopData(
        d.loop,
        t,
        np.asarray(d.u, dtype=float),
        np.asarray(d.y, dtype=float),
        initial_input=d.initial_input,
        sample_interval=interval,
    )


def _read_csv(source: bytes | str, columns: dict[str, Any], max_loops: int) -> list[LoopData]:
    """The loops of a CSV body (its bytes, or the path of the file that holds them), or the
    422 that names the query parameter at fault; the loops are counted (one scan) before any
    is parsed."""
    try:
        if isinstance(source, str):  # read line by line (with the same decoding rules)
            try:
                log = read_long(Path(source), **columns)
            except OSError:
                raise body_file_lost() from None
        else:
            log = read_long(io.StringIO(decode(source), newline=""), **columns)
        if len(log) > max_loops:
            log.close()
            raise unprocessable(("body",), f"{len(log)} loops: at most {max_loops} per fleet")
        return list(log)
    except OptionError as exc:
        raise unprocessable(("query", exc.option), exc.problem) from None
    except DataError as exc:  # a column the query names, or the loop ids in the body
        where = ("body",) if exc.column == "loop" else ("query", exc.column)
        raise unprocessable(where, exc.problem) from None
    except ValueError as exc:
        raise unprocessable(("body",), str(exc)) from None


@router.get(
    "/{fleet_id}/loops",
    response_model=FleetLoopsPage,
    responses={404: {"description": "no such fleet"}, 409: {"description": "not succeeded"}},
)
def get_fleet_loops(
    fleet_id: str,
    session: SessionDep,
    owner: OwnerDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> FleetLoopsPage:
    """The loops' documents, a page of ``limit`` from ``offset``, in the file's order."""
    doc = require_succeeded(get_owned(session, Fleet, fleet_id, owner, "fleet"), "fleet").document
    loops = doc["loops"]
    return FleetLoopsPage(
        items=loops[offset : offset + limit], total=len(loops), limit=limit, offset=offset
    )


@router.get(
    "/{fleet_id}/result.csv",
    response_class=PlainTextResponse,
    responses={
        200: {"content": {"text/csv": {}}, "description": "one row per loop"},
        404: {"description": "no such fleet"},
        409: {"description": "not succeeded"},
    },
)
def get_fleet_csv(fleet_id: str, session: SessionDep, owner: OwnerDep) -> PlainTextResponse:
    """One row per loop, as ``pidpole fleet --csv`` writes it."""
    doc = require_succeeded(get_owned(session, Fleet, fleet_id, owner, "fleet"), "fleet").document
    out = io.StringIO()
    write_csv(doc, out)
    return PlainTextResponse(
        out.getvalue(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="fleet-{fleet_id[:8]}.csv"'},
    )
