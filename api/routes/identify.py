"""/v1/identify: an SOPTD model from logged data (JSON or CSV), synchronously."""

from __future__ import annotations

import json
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, status
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from pidpole_core.choices import STRUCTURES
from pidpole_core.plants.identification import identify, parse_csv
from pidpole_core.serialize import jsonable

from ..answers import invalid, unprocessable
from ..deps import AUTH_RESPONSES, BUSY_RESPONSES, ComputeSlot, OwnerDep, SettingsDep
from ..schemas import IdentificationOut, IdentifyIn

router = APIRouter(prefix="/v1", tags=["identify"], responses=AUTH_RESPONSES | BUSY_RESPONSES)

_CSV_SCHEMA = {"type": "string", "description": "CSV with a header row naming the columns"}


@router.post(
    "/identify",
    dependencies=[ComputeSlot],
    response_model=IdentificationOut,
    responses={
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
    time: Annotated[str, Query(description="CSV: the time column")] = "t",
    input: Annotated[str, Query(description="CSV: the input column")] = "u",
    output: Annotated[str, Query(description="CSV: the output column")] = "y",
    structure: Annotated[str, Query(description="CSV: auto, overdamped or underdamped")] = "auto",
) -> dict[str, Any]:
    """Fit K, L, T and zeta (true delay) to ``{"t", "u", "y"}`` as JSON, or to a ``text/csv``
    body whose columns the query parameters name. Submit the plant to ``/v1/jobs`` next."""
    raw = await request.body()
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    limit = settings.max_identify_rows
    if kind == "text/csv":
        text = raw.decode("utf-8-sig", errors="replace")
        if text.count("\n") > limit + 1:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"at most {limit} rows")
        if structure not in STRUCTURES:
            raise unprocessable(("query", "structure"), f"choose one of {', '.join(STRUCTURES)}")
        try:
            t, u, y = parse_csv(text, time=time, input=input, output=output)
        except ValueError as exc:
            raise unprocessable(("body",), str(exc)) from None
    else:
        try:
            body = IdentifyIn.model_validate(json.loads(raw or b"null"))
        except (ValueError, UnicodeDecodeError) as exc:
            if isinstance(exc, ValidationError):
                errors = [
                    {"loc": ["body", *e["loc"]], "msg": e["msg"], "type": e["type"]}
                    for e in exc.errors()[:20]
                ]
                raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, errors) from None
            raise unprocessable(("body",), "the body is not valid JSON") from None
        if max(len(body.t), len(body.u), len(body.y)) > limit:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, f"at most {limit} rows")
        structure = body.structure
        t, u, y = (np.asarray(v, dtype=float) for v in (body.t, body.u, body.y))
    try:
        result = await run_in_threadpool(identify, t, u, y, structure=structure)
    except ValueError as exc:
        raise invalid(exc) from None
    doc: dict[str, Any] = jsonable(result.to_dict())
    return doc
