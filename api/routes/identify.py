"""/v1/identify: a model from logged data (JSON, or a log as text/csv), synchronously."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, cast

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, status

from pidpole_core.choices import STRUCTURES
from pidpole_core.exceptions import DataError, OptionError
from pidpole_core.plants.identification import identify
from pidpole_core.plants.logs import READER_OPTIONS, decode, parse_log
from pidpole_core.serialize import jsonable

from ..answers import body_file_lost, invalid, read_json, unprocessable
from ..deps import (
    AUTH_RESPONSES,
    BODY_RESPONSES,
    BUSY_RESPONSES,
    ComputeSlot,
    OwnerDep,
    SettingsDep,
)
from ..limits import body_source, line_ends
from ..offload import Offload
from ..schemas import IdentificationOut, IdentifyIn

router = APIRouter(prefix="/v1", tags=["identify"], responses=AUTH_RESPONSES | BUSY_RESPONSES)

_CSV_SCHEMA = {
    "type": "string",
    "description": "a log: a header row or none; ',' ';' tab or whitespace between cells",
}


@router.post(
    "/identify",
    dependencies=[ComputeSlot],
    response_model=IdentificationOut,
    responses={
        **BODY_RESPONSES,
        413: {"description": "more rows than the service takes (PIDPOLE_MAX_IDENTIFY_ROWS)"},
        422: {"description": "invalid data; the field (or CSV column and row) is named"},
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": IdentifyIn.model_json_schema()},
                "text/csv": {"schema": _CSV_SCHEMA},
            },
        }
    },
)
async def identify_model(
    request: Request,
    settings: SettingsDep,
    _owner: OwnerDep,
    time: Annotated[str, Query(description="CSV: the time column (name or 1-based number)")] = "t",
    input: Annotated[str, Query(description="CSV: the input column")] = "u",
    output: Annotated[str, Query(description="CSV: the output column")] = "y",
    structure: Annotated[
        str, Query(description="CSV: auto, foptd, overdamped or underdamped")
    ] = "auto",
    delimiter: Annotated[
        str | None, Query(description="CSV: ',', ';', 'tab' or 'whitespace' (detected)")
    ] = None,
    decimal: Annotated[str | None, Query(description="CSV: '.' or ',' (detected)")] = None,
    time_unit: Annotated[
        str, Query(description="CSV: s, ms, min or h, of a numeric time column")
    ] = "s",
    initial_input: Annotated[
        float | None, Query(description="CSV: the input before the record (a step not logged)")
    ] = None,
    curves: Annotated[
        bool, Query(description="add the data and the fitted output (at most 400 points)")
    ] = False,
) -> dict[str, Any]:
    """Fit a model with its true delay to ``{"t", "u", "y"}`` as JSON, or to a ``text/csv``
    body (a log as loggers write it) whose columns the query parameters name. Submit the
    document's ``plant``, with its ``sample_interval``, to ``/v1/jobs`` next."""
    # the body has arrived whole, within its size and row limits (RequestLimits); parsing and
    # fitting it run in a process of the fit pool (api.offload), so that a large log never
    # holds this process's interpreter: the other answers, /healthz among them, go on
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    options: dict[str, Any] | None = None
    source: bytes | str
    if kind != "text/csv":
        source = await request.body()
    else:  # the file the body was written to as it arrived (api.limits)
        source = await body_source(request)
        if structure not in STRUCTURES:
            raise unprocessable(("query", "structure"), f"choose one of {', '.join(STRUCTURES)}")
        values = (time, input, output, delimiter, decimal, time_unit)
        # the reader's options are this route's query parameters of the same names
        options = dict(zip(READER_OPTIONS, values, strict=True))
    offload = cast(Offload, request.app.state.offload)
    limit = settings.max_identify_rows
    out: dict[str, Any] = await offload.run(
        identify_body, source, options, limit, structure, initial_input, curves
    )
    return out


def identify_body(
    raw: bytes | str,
    options: dict[str, Any] | None,
    limit: int,
    structure: str,
    initial_input: float | None,
    curves: bool,
) -> dict[str, Any]:
    """The identification document of a request's body: a log (``options``: the reader's, as
    the query gave them) or JSON (``options`` None), or the HTTP error that says what is wrong
    with it; ``raw`` is the body's bytes or the path of the file that holds them. Module-level,
    so that a pool process can run it."""
    if isinstance(raw, str):
        try:
            raw = Path(raw).read_bytes()
        except OSError:
            raise body_file_lost() from None
    if options is not None:
        log = _read_log(raw, limit, options)
        t, u, y = log.t, log.u, log.y
        if initial_input is None:
            initial_input = log.initial_input
        where: tuple[str, ...] = ("query",)
        fields = {"t": ("time",), "u": ("input",), "y": ("output",)}
    else:
        body = read_json(raw, IdentifyIn)
        if max(len(body.t), len(body.u), len(body.y)) > limit:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"at most {limit} rows")
        structure, initial_input = body.structure, body.initial_input
        t, u, y = (np.asarray(v, dtype=float) for v in (body.t, body.u, body.y))
        where, fields = ("body",), {}
    try:
        result = identify(t, u, y, structure=structure, initial_input=initial_input)
    except ValueError as exc:
        raise invalid(exc, fields, where) from None
    doc: dict[str, Any] = result.to_dict()
    if curves:
        pick = np.unique(np.linspace(0, result.t.size - 1, min(400, result.t.size)).astype(int))
        doc["curves"] = {
            "t": result.t[pick],
            "u": result.u[pick],
            "y": result.y[pick],
            "fitted": result.fitted[pick],
        }
    out: dict[str, Any] = jsonable(doc)
    return out


def _read_log(raw: bytes, limit: int, options: dict[str, Any]) -> Any:
    """The log of a ``text/csv`` body, or the HTTP error that says what is wrong with it."""
    # rows however the lines end (the request's limits counted them as the body streamed in;
    # counted again here for a caller without them), in C over the bytes, not a splitlines()
    if line_ends(raw) > limit + 1:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"at most {limit} rows")
    text = decode(raw)
    try:
        return parse_log(text, **options)
    except OptionError as exc:
        raise unprocessable(("query", exc.option), str(exc)) from None
    except DataError as exc:
        raise unprocessable(("query", exc.column), exc.problem) from None
    except ValueError as exc:
        raise unprocessable(("body",), str(exc)) from None
