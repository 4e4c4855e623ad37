"""HTTP answers shared by the resource routes: 404 for rows of other keys, 409 before success,
422 naming a field."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TypeVar, overload

from fastapi import HTTPException, status
from sqlalchemy.orm import Session

from pidpole.services.models import Job, Result, Study, StudyResult
from pidpole.services.queries import public_status
from pidpole_core._text import short
from pidpole_core.exceptions import DataError, OptionError

_Row = TypeVar("_Row", Job, Study)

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


def require_succeeded(row: Job | Study, noun: str) -> Result | StudyResult:
    """The row's stored result, or 409 naming the status (and the error) unless the job or
    study has succeeded."""
    if row.status != "succeeded" or row.result is None:
        detail = f"{noun} is {public_status(row.status)}" + (f": {row.error}" if row.error else "")
        raise HTTPException(status.HTTP_409_CONFLICT, detail)
    return row.result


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
