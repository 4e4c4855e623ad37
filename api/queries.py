"""Query helpers shared by the resource routes: ownership, status and paged listings."""

from __future__ import annotations

from fastapi import HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.orm import Session


def public_status(internal: str) -> str:
    """A job's or study's status as clients see it: the reduction step reads as "running"."""
    return "running" if internal == "reducing" else internal


def get_owned(session: Session, model, row_id: str, owner: str | None, noun: str):
    """The row, or 404: other keys' rows do not exist for the caller."""
    row = session.get(model, row_id)
    if row is None or row.owner != owner:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no {noun} {row_id}")
    return row


def require_succeeded(row, noun: str) -> None:
    """409 naming the status (and the error) unless the job or study has succeeded."""
    if row.status != "succeeded":
        detail = f"{noun} is {public_status(row.status)}" + (f": {row.error}" if row.error else "")
        raise HTTPException(status.HTTP_409_CONFLICT, detail)


def owned_by(model, owner: str | None):
    """The condition "belongs to the caller" (``owner`` is None when the service has no keys)."""
    return model.owner.is_(None) if owner is None else model.owner == owner


def status_filter(model, status: str):
    """Rows that clients see with ``status``: "running" covers the internal reduction step."""
    internal = ("running", "reducing") if status == "running" else (status,)
    return model.status.in_(internal)


def page(session: Session, model, where: list, limit: int, offset: int) -> tuple[int, list]:
    """``(total, rows)``: the matching rows, newest first, one page of them."""
    total = session.execute(select(func.count()).select_from(model).where(*where)).scalar_one()
    rows = (
        session.execute(
            select(model)
            .where(*where)
            .order_by(model.created_at.desc(), model.id)
            .limit(limit)
            .offset(offset)
        )
        .scalars()
        .all()
    )
    return total, rows
