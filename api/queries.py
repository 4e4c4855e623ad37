"""Query helpers shared by the resource routes: ownership and paged listings."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session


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
