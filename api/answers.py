"""HTTP answers shared by the resource routes: 404 for rows of other keys, 409 before success,
422 naming a field."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar, overload

from fastapi import HTTPException, status
from pydantic import BaseModel, ValidationError
from sqlalchemy.orm import Session

from pidpole.services.models import Job, Result, Run, RunResult, Study, StudyResult
from pidpole.services.queries import public_status
from pidpole_core._text import short
from pidpole_core.exceptions import DataError, OptionError

_Row = TypeVar("_Row", Job, Study, Run)

#: the largest ``offset`` of a listing (the databases' integers end at 2**63 - 1)
MAX_OFFSET = 1_000_000_000
#: the ids the service makes (uuid4 hex): anything else cannot exist
_ID = re.compile(r"[0-9a-f]{32}")


def get_owned(
    session: Session, model: type[_Row], row_id: str, owner: str | None, noun: str
) -> _Row:
    """The row, or 404: other keys' rows, and ids the service never makes (a NUL, another
    length), do not exist for the caller."""
    if not _ID.fullmatch(row_id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no {noun} {short(row_id)}")
    row = session.get(model, row_id)
    if row is None or row.owner != owner:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no {noun} {row_id}")
    return row


@overload
def require_succeeded(row: Job, noun: str) -> Result: ...


@overload
def require_succeeded(row: Study, noun: str) -> StudyResult: ...


@overload
def require_succeeded(row: Run, noun: str) -> RunResult: ...


def require_succeeded(row: Job | Study | Run, noun: str) -> Result | StudyResult | RunResult:
    """The row's stored result, or 409 naming the status (and the error) unless the job or
    study has succeeded."""
    if row.status != "succeeded" or row.result is None:
        detail = f"{noun} is {public_status(row.status)}" + (f": {row.error}" if row.error else "")
        raise HTTPException(status.HTTP_409_CONFLICT, detail)
    return row.result


def body_file_lost() -> HTTPException:
    """The 503 of a spooled body's file that is gone (the server's, not the caller's fault)."""
    return HTTPException(503, "the body's file could not be read; try again",
                         headers={"Retry-After": "1"})  # fmt: skip


def unprocessable(loc: tuple[str | int, ...], message: str) -> HTTPException:
    """A 422 in FastAPI's own shape, ``loc`` naming the field."""
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT,
        [{"loc": list(loc), "msg": message, "type": "value_error"}],
    )


def invalid(
    exc: ValueError,
    fields: Mapping[str, tuple[str | int, ...]] | None = None,
    where: tuple[str | int, ...] = ("body",),
) -> HTTPException:
    """A 422 for the library's error: an :class:`~pidpole_core.exceptions.OptionError` or
    :class:`~pidpole_core.exceptions.DataError` names its field below ``where`` (the request's
    path of the library's parameter from ``fields``, else the parameter's own name); any other
    error names ``where``."""
    name = exc.option if isinstance(exc, OptionError) else None
    if isinstance(exc, DataError):
        name = exc.column
    if name is None:
        return unprocessable(where, str(exc))
    return unprocessable((*where, *(fields or {}).get(name, (name,))), str(exc))


#: the longest part of an error's location the answers repeat (a field name)
LOC_PART = 60


def collapse(errors: Sequence[Any], most: int = 20) -> list[dict[str, Any]]:
    """Validation errors, one per field rather than one per list item (a list of a million bad
    items is one error saying how many), at most ``most``, never echoing the input."""
    out: dict[tuple[Any, ...], dict[str, Any]] = {}
    counts: dict[tuple[Any, ...], int] = {}
    for e in errors:
        # an unknown field's name is part of its location: cut, never echoed whole
        loc = tuple(p if not isinstance(p, str) or len(p) <= LOC_PART else
                    p[: LOC_PART - 3] + "..." for p in e.get("loc", ()))  # fmt: skip
        # the items of a list are one field: the first one's error speaks for all of them
        group = tuple("[]" if isinstance(part, int) else part for part in loc)
        counts[group] = counts.get(group, 0) + 1
        if group not in out:
            out[group] = {"loc": list(loc), "msg": str(e.get("msg", ""))[:300],
                          "type": e.get("type", "")}  # fmt: skip
    detail = []
    for group, error in list(out.items())[:most]:
        if counts[group] > 1:
            error["msg"] += f" ({counts[group]} items of this list)"
        detail.append(error)
    return detail


_Model = TypeVar("_Model", bound=BaseModel)


def read_json(raw: bytes, model: type[_Model]) -> _Model:
    """A JSON body validated as ``model``, or the 422 that names the field (also for JSON
    nested too deeply to be read, or not JSON at all)."""
    try:
        return model.model_validate(json.loads(raw or b"null"))
    except ValidationError as exc:
        errors = [{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, collapse(errors)) from None
    except RecursionError:
        raise unprocessable(("body",), "the body is nested too deeply to be read as JSON") from None
    except (ValueError, UnicodeDecodeError):
        raise unprocessable(("body",), "the body is not valid JSON") from None
