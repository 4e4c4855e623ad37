"""Units of work and their bookkeeping: what was sent for each, and who is running it.

A unit is one idempotent step of a job, a study or a run: a shard's sampling (``shard``), a
shard's part of the reduction (``summary``), a job's reduction (``reduce``, planning or
finishing), a study's reduction (``study``), a run's piece (``piece``) or its driver
(``advance``, :mod:`pidpole.services.runs`). Before a message is sent for a unit,
:func:`record_dispatch` stores its task id in the ``tasks`` table; while a unit runs,
:func:`heartbeat` refreshes its ``heartbeat_at``. The recovery sweep
(:mod:`pidpole.services.recovery`) compares these rows with what the broker holds to find work
that is neither queued nor running.
"""

from __future__ import annotations

import functools
import logging
import threading
import uuid
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from .db import dialect_insert, session_scope
from .models import Task, utcnow

log = logging.getLogger(__name__)

Kind = Literal["shard", "summary", "reduce", "study", "piece", "advance"]
#: the kinds of a run's units
RUN_KINDS = frozenset({"piece", "advance"})


@dataclass(frozen=True)
class Unit:
    """One step of a job (``shard``/``summary`` of shard ``index``, ``reduce``), a study, or a
    run (``piece`` number ``index``, ``advance``)."""

    kind: Kind
    owner_id: str  # the job's id, the study's for kind "study", the run's for a run's
    index: int | None = None

    @property
    def key(self) -> str:
        tail = "" if self.index is None else f":{self.index}"
        return f"{self.kind}:{self.owner_id}{tail}"

    @property
    def job_id(self) -> str | None:
        return None if self.kind == "study" or self.kind in RUN_KINDS else self.owner_id

    @property
    def study_id(self) -> str | None:
        return self.owner_id if self.kind == "study" else None

    @property
    def run_id(self) -> str | None:
        return self.owner_id if self.kind in RUN_KINDS else None

    def describe(self) -> str:
        if self.kind == "shard":
            return f"shard {self.index}"
        if self.kind == "summary":
            return f"summary of shard {self.index}"
        if self.kind == "piece":
            return f"piece {self.index}"
        if self.kind == "advance":
            return "driver"
        return "study reduce" if self.kind == "study" else "reduce"


def new_task_id() -> str:
    return str(uuid.uuid4())


def record_dispatch(url: str, ids: Mapping[Unit, str]) -> None:
    """Store each unit's new task id (replacing its previous dispatch) and commit, before
    anything is sent: a message never runs without its row."""
    if not ids:
        return
    with session_scope(url) as s:
        add_dispatch_rows(s, ids)


def add_dispatch_rows(s: Session, ids: Mapping[Unit, str]) -> None:
    """:func:`record_dispatch` inside the caller's transaction (the caller commits)."""
    if not ids:
        return
    now = utcnow()
    rows = [
        {
            "key": u.key,
            "job_id": u.job_id,
            "study_id": u.study_id,
            "run_id": u.run_id,
            "task_id": tid,
            "dispatched_at": now,
        }
        for u, tid in ids.items()
    ]
    # one statement executed for all rows by the connection (no ORM bulk bookkeeping)
    s.connection().execute(_task_upsert(s.get_bind().dialect.name), rows)


@functools.cache
def _task_upsert(dialect: str) -> Any:
    """The tasks' upsert, built once per dialect (building it, ``excluded`` above all, cost
    more than running it): a unit dispatched again keeps its heartbeat, so a running copy
    stays visible."""
    stmt = dialect_insert(dialect)(Task)
    return stmt.on_conflict_do_update(
        index_elements=[Task.key],
        set_={"task_id": stmt.excluded.task_id, "dispatched_at": stmt.excluded.dispatched_at},
    )


def task_rows(s: Session, keys: Sequence[str]) -> dict[str, Task]:
    """The ``tasks`` rows of these unit keys."""
    rows: dict[str, Task] = {}
    for start in range(0, len(keys), 500):  # bounded IN lists
        chunk = keys[start : start + 500]
        rows.update(
            {t.key: t for t in s.execute(select(Task).where(Task.key.in_(chunk))).scalars()}
        )
    return rows


def job_task_ids(s: Session, job_id: str) -> list[str]:
    """The task ids last sent for the job's units (for revoking them)."""
    return list(s.execute(select(Task.task_id).where(Task.job_id == job_id)).scalars())


def run_task_ids(s: Session, run_id: str) -> list[str]:
    """The task ids last sent for the run's units (for revoking them)."""
    return list(s.execute(select(Task.task_id).where(Task.run_id == run_id)).scalars())


def _beat(url: str, key: str) -> None:
    with session_scope(url) as s:
        s.execute(update(Task).where(Task.key == key).values(heartbeat_at=utcnow()))


@contextmanager
def heartbeat(url: str, unit: Unit, interval: float) -> Iterator[None]:
    """Refresh the unit's heartbeat now and every ``interval`` seconds while the block runs
    (from a daemon thread; a failed beat is only logged: the step itself reports errors)."""
    try:
        _beat(url, unit.key)
    except Exception:  # the step will meet the same fault and report it
        log.debug("heartbeat of %s failed", unit.key, exc_info=True)
    stop = threading.Event()

    def run() -> None:
        while not stop.wait(interval):
            try:
                _beat(url, unit.key)
            except Exception:
                log.debug("heartbeat of %s failed", unit.key, exc_info=True)

    thread = threading.Thread(target=run, name=f"heartbeat {unit.key}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=interval + 5)
