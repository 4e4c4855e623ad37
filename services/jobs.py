"""A job's lifecycle in the database: create (with its shards), start, fail, cancel.

The steps that compute are in :mod:`pidpole.services.steps`; how shard data is stored in
:mod:`pidpole.services.storage`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

from sqlalchemy import Table, insert, update
from sqlalchemy.orm import Session

from pidpole_core.exceptions import OptionError
from pidpole_core.tuning.pipeline import DesignConfig, design_config
from pidpole_core.tuning.sampling import BLOCK_SIZE, DesignSpace, n_blocks

from .db import session_scope
from .errors import InvalidRequest
from .models import Job, Shard, Study, end_run, new_id, utcnow
from .schemas import JobIn
from .units import job_task_ids


def build_config(job_in: JobIn) -> DesignConfig:
    """The design configuration of a request (raises :class:`InvalidRequest` naming the
    field)."""
    try:
        plant = job_in.plant.to_plant()
    except OptionError as exc:
        raise InvalidRequest(("body", "plant", exc.option), str(exc)) from None
    except ValueError as exc:
        raise InvalidRequest(("body", "plant"), str(exc)) from None
    try:
        space = DesignSpace.preset(job_in.preset)
        if job_in.design_space is not None:
            space = job_in.design_space.override(space)
        return design_config(
            plant, job_in.samples, job_in.seed, space=space, **job_in.method_options()
        )
    except ValueError as exc:
        raise InvalidRequest(("body",), str(exc)) from None


def shard_plan(samples: int, shard_samples: int) -> list[tuple[int, int]]:
    """Contiguous block ranges of about ``shard_samples`` samples each."""
    per = max(1, int(shard_samples) // BLOCK_SIZE)
    total = n_blocks(samples)
    return [(a, min(a + per, total)) for a in range(0, total, per)]


def new_job(
    job_in: JobIn,
    owner: str | None,
    shard_samples: int,
    study: tuple[str, str] | None = None,
) -> tuple[Job, list[dict[str, Any]]]:
    """A queued job (transient) and its shards' rows, nothing written (:func:`insert_jobs`
    writes them); ``study`` is ``(study id, plant name)`` for a study's job. The shards are
    numbered ``0 .. n_shards - 1`` and not loaded on the job (building them and their
    relationship cost a tenth of a submission)."""
    cfg = build_config(job_in)
    notes = job_in.plant.with_notes()[1]  # what the delay floor changed: into the result
    plan = shard_plan(cfg.samples, shard_samples)
    job = Job(
        id=new_id(),
        owner=owner,
        status="queued",
        request=job_in.model_dump(mode="json"),
        config=cfg.to_record() | ({"notes": notes} if notes else {}),
        samples=job_in.samples,
        n_shards=len(plan),
        shards_done=0,
        created_at=utcnow(),
        recoveries=0,
        study_id=None if study is None else study[0],
        study_plant=None if study is None else study[1],
    )
    rows = [
        {"job_id": job.id, "index": i, "first_block": a, "last_block": b, "status": "queued",
         "attempts": 0}
        for i, (a, b) in enumerate(plan)
    ]  # fmt: skip
    return job, rows


_JOB_COLUMNS = ("id", "owner", "status", "request", "config", "samples", "n_shards",
                "shards_done", "created_at", "recoveries", "study_id", "study_plant")  # fmt: skip


def insert_jobs(session: Session, jobs: Sequence[tuple[Job, list[dict[str, Any]]]]) -> None:
    """Write jobs made by :func:`new_job` and their shards, two INSERTs for all of them (the
    caller commits). By the connection, with statements built once: the ORM's bulk path and
    a statement built per call were most of a submission's time."""
    if not jobs:
        return
    connection = session.connection()
    connection.execute(_JOB_INSERT, [{c: getattr(job, c) for c in _JOB_COLUMNS} for job, _ in jobs])
    connection.execute(_SHARD_INSERT, [row for _, rows in jobs for row in rows])


def create_job(
    session: Session,
    job_in: JobIn,
    owner: str | None,
    shard_samples: int,
    study: tuple[str, str] | None = None,
) -> Job:
    """Insert a queued job and its shards (the caller commits, then dispatches): :func:`new_job`
    and :func:`insert_jobs`. The returned job is transient, what the caller answers with."""
    made = new_job(job_in, owner, shard_samples, study)
    insert_jobs(session, [made])
    return made[0]


_JOB_INSERT = insert(cast(Table, Job.__table__))
_SHARD_INSERT = insert(cast(Table, Shard.__table__))


def start_job(s: Session, job: Job) -> None:
    """The job (and its study) run from their first shard on."""
    # conditional transitions: a concurrent cancellation is never overwritten
    s.execute(
        update(Job)
        .where(Job.id == job.id, Job.status == "queued")
        .values(status="running", started_at=utcnow())
    )
    if job.study_id is not None:
        s.execute(
            update(Study)
            .where(Study.id == job.study_id, Study.status == "queued")
            .values(status="running", started_at=utcnow())
        )


def _fail_study_of(s: Session, job: Job, why: str) -> None:
    # a study cannot succeed without every one of its designs
    if job.study_id is not None:
        end_run(s, Study, job.study_id, "failed", f"plant {job.study_plant}: {why}")


def fail_job(url: str, job_id: str, message: str) -> None:
    """Record the job (and its study) as failed with ``message`` unless it has ended."""
    with session_scope(url) as s:
        if end_run(s, Job, job_id, "failed", message):
            job = s.get(Job, job_id)
            assert job is not None
            _fail_study_of(s, job, message)


def cancel_job(s: Session, job: Job) -> list[str]:
    """Mark the job cancelled; return the task ids last sent for its units (to revoke)."""
    ended = end_run(s, Job, job.id, "cancelled")
    s.refresh(job)
    if not ended:
        return []
    _fail_study_of(s, job, "its design job was cancelled")
    return job_task_ids(s, job.id)
