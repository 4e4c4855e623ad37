"""/v1/jobs: submit, list, inspect, fetch results and stable points, cancel."""

from __future__ import annotations

import csv
import io
from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.responses import JSONResponse, PlainTextResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from pidpole_core.pipeline import POINT_COLUMNS
from services.jobs import JobError, cancel_job, create_job, fail_job, job_points
from services.models import ACTIVE, Job
from services.schemas import (
    JobIn,
    JobOut,
    JobPage,
    PointsPage,
    PoleType,
    Progress,
    ResultOut,
    Status,
)
from services.settings import Settings

from ..deps import AUTH_RESPONSES, get_dispatcher, get_owner, get_session, get_settings
from ..queries import get_owned, owned_by, page, public_status, require_succeeded, status_filter

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], responses=AUTH_RESPONSES)


def _out(job: Job) -> JobOut:
    return JobOut(
        id=job.id,
        status=public_status(job.status),
        progress=Progress(done=job.shards_done, total=job.n_shards),
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
        error=job.error,
        request=job.request,
    )


def _unprocessable(loc: tuple, message: str) -> HTTPException:
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT,
        [{"loc": list(loc), "msg": message, "type": "value_error"}],
    )


def _own_job(session: Session, job_id: str, owner: str | None) -> Job:
    return get_owned(session, Job, job_id, owner, "job")


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobOut,
    responses={
        422: {"description": "invalid request, the field is named"},
        429: {"description": "too many active jobs for this key"},
        503: {"description": "the broker is unreachable; nothing was queued"},
    },
)
def submit_job(
    job_in: JobIn,
    response: Response,
    session: Session = Depends(get_session),
    settings: Settings = Depends(get_settings),
    owner: str | None = Depends(get_owner),
    dispatcher=Depends(get_dispatcher),
) -> JobOut:
    """Queue a robust-design job; poll ``Location`` for its status."""
    if job_in.samples > settings.max_samples:
        raise _unprocessable(
            ("body", "samples"), f"samples must be <= {settings.max_samples} on this service"
        )
    active = session.execute(
        select(func.count())
        .select_from(Job)
        .where(
            owned_by(Job, owner),
            Job.status.in_(ACTIVE),
            Job.study_id.is_(None),  # a study's jobs count against the study limit
        )
    ).scalar_one()
    if active >= settings.max_active_jobs_per_key:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"{active} jobs are active for this key; wait for one to finish",
            headers={"Retry-After": "10"},
        )
    try:
        job = create_job(session, job_in, owner, settings.shard_samples)
    except JobError as exc:
        raise _unprocessable(exc.field, str(exc)) from None
    session.commit()  # the job exists before any task can look for it
    try:
        task_ids = dispatcher.submit_shards(job.id, [sh.index for sh in job.shards])
    except Exception as exc:  # broker down: say so, keep the record, run nothing
        fail_job(
            settings.database_url,
            job.id,
            f"broker unavailable at submission, nothing ran: {type(exc).__name__}",
        )
        return JSONResponse(
            status_code=503,
            headers={"Retry-After": "5"},
            content={
                "detail": "the job queue is unavailable; the job was not queued, submit again",
                "job_id": job.id,
            },
        )
    for sh in job.shards:
        sh.task_id = task_ids.get(sh.index)
    session.commit()
    session.refresh(job)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return _out(job)


@router.get("", response_model=JobPage)
def list_jobs(
    status_: Status | None = Query(None, alias="status"),
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0),
    session: Session = Depends(get_session),
    owner: str | None = Depends(get_owner),
) -> JobPage:
    """The caller's jobs, newest first."""
    where = [owned_by(Job, owner)]
    if status_ is not None:
        where.append(status_filter(Job, status_))
    total, jobs = page(session, Job, where, limit, offset)
    return JobPage(items=[_out(j) for j in jobs], total=total, limit=limit, offset=offset)


@router.get("/{job_id}", response_model=JobOut, responses={404: {"description": "no such job"}})
def get_job(
    job_id: str, session: Session = Depends(get_session), owner: str | None = Depends(get_owner)
) -> JobOut:
    return _out(_own_job(session, job_id, owner))


@router.get(
    "/{job_id}/result",
    response_model=ResultOut,
    responses={
        404: {"description": "no such job"},
        409: {"description": "the job has not succeeded (yet)"},
    },
)
def get_result(
    job_id: str, session: Session = Depends(get_session), owner: str | None = Depends(get_owner)
) -> dict:
    """The design document, identical to ``pidpole design --json``."""
    job = _own_job(session, job_id, owner)
    require_succeeded(job, "job")
    return job.result.document


@router.get(
    "/{job_id}/points",
    response_model=PointsPage,
    responses={
        200: {"content": {"text/csv": {}}},
        404: {"description": "no such job or pole type"},
        409: {"description": "the job has not succeeded (yet)"},
    },
)
def get_points(
    job_id: str,
    pole_type: PoleType = "real",
    kp_from: str | None = None,
    format: Literal["json", "csv"] = "json",
    limit: int = Query(1000, ge=1, le=100_000),
    offset: int = Query(0, ge=0),
    session: Session = Depends(get_session),
    owner: str | None = Depends(get_owner),
):
    """Stable points ``(m, zeta_cl, omega_cl, Kp, Ki, Kd)`` of one design, in sample order.

    ``kp_from`` defaults to the expression selected for the pole type."""
    job = _own_job(session, job_id, owner)
    require_succeeded(job, "job")
    doc = job.result.document
    if pole_type not in doc["counts"]:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"the job has no pole type {pole_type}")
    kp_from = kp_from or doc["selected"].get(pole_type)
    if kp_from is not None and kp_from not in doc["counts"][pole_type]:
        raise _unprocessable(
            ("query", "kp_from"), f"choose one of {', '.join(doc['counts'][pole_type])}"
        )
    pts = job_points(session, job, pole_type, kp_from) if kp_from else []
    page = [[float(x) for x in row] for row in pts[offset : offset + limit]]
    if format == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(POINT_COLUMNS)
        writer.writerows([[repr(x) for x in row] for row in page])
        return PlainTextResponse(
            buf.getvalue(), media_type="text/csv", headers={"X-Total-Count": str(len(pts))}
        )
    return PointsPage(
        pole_type=pole_type,
        kp_from=kp_from,
        columns=list(POINT_COLUMNS),
        items=page,
        total=len(pts),
        limit=limit,
        offset=offset,
    )


@router.delete("/{job_id}", response_model=JobOut, responses={404: {"description": "no job"}})
def delete_job(
    job_id: str,
    session: Session = Depends(get_session),
    owner: str | None = Depends(get_owner),
    dispatcher=Depends(get_dispatcher),
):
    """Cancel a job: shards not yet run are revoked; a finished job is left as it is."""
    job = _own_job(session, job_id, owner)
    task_ids = cancel_job(session, job)
    session.commit()
    if task_ids or job.status == "cancelled":
        try:
            dispatcher.revoke(job.id, task_ids)
        except Exception:  # tasks also check the status before running
            pass
    return _out(job)
