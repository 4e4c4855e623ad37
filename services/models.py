"""Database models: jobs, their shards (with per-shard result blobs) and results; studies
(a design job per plant, reduced together) and their results; runs (computations as batches
of pieces, :mod:`pidpole_core.pieces`: certifications), their pieces and results."""

from __future__ import annotations

import uuid
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any, cast

from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    literal_column,
    update,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, relationship

if TYPE_CHECKING:
    from sqlalchemy.engine import CursorResult
    from sqlalchemy.sql.expression import Executable

FINISHED = ("succeeded", "failed", "cancelled")
ACTIVE = ("queued", "running", "reducing")


UTC = timezone.utc  # datetime.UTC needs Python 3.11


def is_active(status: Any) -> Any:
    """``status IN ('queued', 'running', 'reducing')``, the statuses written into the SQL: a
    list bound as parameters (SQLAlchemy's expanding IN) is rendered again at every execution,
    a quarter of an admission's statements' time."""
    return status.in_([literal_column(f"'{s}'") for s in ACTIVE])


def utcnow() -> datetime:
    return datetime.now(UTC)


def changed(session: Session, statement: Executable) -> int:
    """Execute an UPDATE; the number of rows it changed (its conditions make it a claim)."""
    result = cast("CursorResult[Any]", session.execute(statement))
    return int(result.rowcount)


def end_run(
    session: Session,
    model: type[Job] | type[Study] | type[Run],
    row_id: str,
    status: str,
    error: str | None = None,
) -> bool:
    """Move an active job or study (``model``) to the final ``status``.

    Conditional on the row still being active, so a concurrent cancellation, failure or
    success is never overwritten; True when this call ended it.
    """
    values: dict[str, Any] = {"status": status, "finished_at": utcnow()}
    if error is not None:
        values["error"] = error[:2000]
    statement = update(model).where(model.id == row_id, is_active(model.status)).values(**values)
    return changed(session, statement) == 1


def new_id() -> str:
    return uuid.uuid4().hex


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite stores them naive)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value

    def process_result_value(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value


class Base(DeclarativeBase):
    pass


class Job(Base):
    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    owner: Mapped[str | None] = mapped_column(String(64), index=True, nullable=True)
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    request: Mapped[dict] = mapped_column(JSON)  # the validated request, as submitted
    config: Mapped[dict] = mapped_column(JSON)  # everything that determines the result
    # the request's samples, for the admission (an index search, not a JSON read per job)
    samples: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    n_shards: Mapped[int] = mapped_column(Integer)
    shards_done: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    # the study this job designs one plant of (None for a job submitted on its own)
    study_id: Mapped[str | None] = mapped_column(
        ForeignKey("studies.id", ondelete="CASCADE"), index=True, nullable=True
    )
    study_plant: Mapped[str | None] = mapped_column(String(64), nullable=True)
    # the reduction: its plan (pidpole_core.tuning.pipeline.ReductionPlan.to_dict) once every shard
    # is done; stage "summarising" while the shards' summaries run, "final" once claimed
    plan: Mapped[dict | None] = mapped_column(JSON(none_as_null=True), nullable=True)
    reduce_stage: Mapped[str | None] = mapped_column(String(16), nullable=True)
    # recovery (pidpole.services.recovery): when work of this job was first found lost since
    # its last progress, and how many units of work were re-dispatched in all
    stalled_since: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    recoveries: Mapped[int] = mapped_column(Integer, default=0, server_default="0")

    __table_args__ = (Index("ix_jobs_admission", "owner", "status", "study_id", "samples"),)

    shards: Mapped[list[Shard]] = relationship(
        back_populates="job", order_by="Shard.index", cascade="all, delete-orphan"
    )
    result: Mapped[Result | None] = relationship(
        back_populates="job", uselist=False, cascade="all, delete-orphan"
    )


class Shard(Base):
    __tablename__ = "shards"
    __table_args__ = (UniqueConstraint("job_id", "index", name="uq_shard_job_index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    first_block: Mapped[int] = mapped_column(Integer)
    last_block: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16), default="queued")  # queued|done
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    # npz of the stable masks (the column kept its first name, "blob")
    masks: Mapped[bytes | None] = mapped_column("blob", LargeBinary, nullable=True)
    # npz of the per-block counts and gain sums (small: the plan reads only these)
    stats: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    # npz of the shard's part of the reduction (pidpole_core.tuning.pipeline.ShardSummary)
    summary: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)

    job: Mapped[Job] = relationship(back_populates="shards")


class Result(Base):
    __tablename__ = "results"

    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    document: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    job: Mapped[Job] = relationship(back_populates="result")


class Study(Base):
    __tablename__ = "studies"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    owner: Mapped[str | None] = mapped_column(String(64), index=True, nullable=True)
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    request: Mapped[dict] = mapped_column(JSON)
    config: Mapped[dict] = mapped_column(JSON)  # StudyConfig fields + plant parameters
    n_jobs: Mapped[int] = mapped_column(Integer)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    stalled_since: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    recoveries: Mapped[int] = mapped_column(Integer, default=0, server_default="0")

    jobs: Mapped[list[Job]] = relationship(order_by="Job.study_plant")
    result: Mapped[StudyResult | None] = relationship(
        back_populates="study", uselist=False, cascade="all, delete-orphan"
    )


class StudyResult(Base):
    __tablename__ = "study_results"

    study_id: Mapped[str] = mapped_column(
        ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True
    )
    document: Mapped[dict] = mapped_column(JSON)
    report: Mapped[str | None] = mapped_column(Text, nullable=True)  # self-contained HTML
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    study: Mapped[Study] = relationship(back_populates="result")


class Run(Base):
    """A computation as batches of pieces (:mod:`pidpole_core.pieces`), of a ``kind``: the
    driver (:mod:`pidpole.services.runs`) replays its steps with the stored results and stores
    the next batch's pieces, which run anywhere; each kind is a subclass (its rows only)."""

    __tablename__ = "runs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    kind: Mapped[str] = mapped_column(String(16), index=True)
    owner: Mapped[str | None] = mapped_column(String(64), index=True, nullable=True)
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    request: Mapped[dict] = mapped_column(JSON)  # the validated request, as submitted
    config: Mapped[dict] = mapped_column(JSON)  # the arguments of the kind's steps
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    # the driver's progress: the batches whose pieces are stored, and the last batch whose
    # completion a piece claimed (that piece dispatches the driver: exactly one does)
    batches: Mapped[int] = mapped_column(Integer, default=0)
    advanced: Mapped[int] = mapped_column(Integer, default=-1)
    pieces_total: Mapped[int] = mapped_column(Integer, default=0)
    pieces_done: Mapped[int] = mapped_column(Integer, default=0)
    # what the pieces hold, in the kind's units (a fleet's loops), of those stored and done
    units_total: Mapped[int] = mapped_column(Integer, default=0)
    units_done: Mapped[int] = mapped_column(Integer, default=0)
    stalled_since: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    recoveries: Mapped[int] = mapped_column(Integer, default=0, server_default="0")

    pieces: Mapped[list[Piece]] = relationship(
        back_populates="run", order_by="Piece.number", cascade="all, delete-orphan"
    )
    result: Mapped[RunResult | None] = relationship(
        back_populates="run", uselist=False, cascade="all, delete-orphan"
    )

    __mapper_args__ = {  # noqa: RUF012 (SQLAlchemy's declarative attribute)
        "polymorphic_on": "kind",
        "polymorphic_identity": "run",
    }


class Certification(Run):
    """A certified design over a region of plants (:func:`pidpole_core.certify.certify`)."""

    __mapper_args__ = {"polymorphic_identity": "certification"}  # noqa: RUF012


class Fleet(Run):
    """A plant's loops identified and tuned (:func:`pidpole_core.fleet.fleet`)."""

    __mapper_args__ = {"polymorphic_identity": "fleet"}  # noqa: RUF012


class Piece(Base):
    """One piece of a run's batch: its function's name, arguments and (once run) result, as
    :func:`pidpole_core.pieces.encode` writes them."""

    __tablename__ = "pieces"
    __table_args__ = (UniqueConstraint("run_id", "number", name="uq_piece_run_number"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    number: Mapped[int] = mapped_column(Integer)  # in the run, over its batches
    batch: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(32))
    args: Mapped[str] = mapped_column(Text)
    result: Mapped[str | None] = mapped_column(Text, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    units: Mapped[int] = mapped_column(Integer, default=1)  # e.g. a fleet's loops in it

    run: Mapped[Run] = relationship(back_populates="pieces")


class RunResult(Base):
    __tablename__ = "run_results"

    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    document: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    run: Mapped[Run] = relationship(back_populates="result")


class Task(Base):
    """The last dispatch of one unit of work (a shard's sampling or summary, a job's or a
    study's reduction, a run's piece or driver) and the heartbeat of whoever runs it: what the
    recovery sweep compares with the broker's contents. ``key`` names the unit
    (:class:`pidpole.services.units.Unit`)."""

    __tablename__ = "tasks"

    key: Mapped[str] = mapped_column(String(96), primary_key=True)
    job_id: Mapped[str | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="CASCADE"), index=True, nullable=True
    )
    study_id: Mapped[str | None] = mapped_column(
        ForeignKey("studies.id", ondelete="CASCADE"), index=True, nullable=True
    )
    run_id: Mapped[str | None] = mapped_column(
        ForeignKey("runs.id", ondelete="CASCADE"), index=True, nullable=True
    )
    task_id: Mapped[str] = mapped_column(String(64))
    dispatched_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    heartbeat_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)


class Admission(Base):
    """One row per API key (``""`` without keys): submissions of a key lock it while they
    count the key's active work and insert theirs, so limits hold under concurrency."""

    __tablename__ = "admissions"

    owner: Mapped[str] = mapped_column(String(64), primary_key=True)
    touched_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
