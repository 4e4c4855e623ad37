"""/v1/jobs: submit, list, inspect, fetch results and stable points, cancel."""

from __future__ import annotations

import csv
import io
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import PlainTextResponse
from sqlalchemy.orm import Session

from pidpole.services.jobs import cancel_job
from pidpole.services.models import Job
from pidpole.services.queries import owned_by, page, public_status, status_filter
from pidpole.services.schemas import (
    JobIn,
    JobOut,
    JobPage,
    PointsPage,
    PoleType,
    Progress,
    ResultOut,
    Status,
)
from pidpole.services.storage import job_points_page
from pidpole.services.submission import submit_job as submit
from pidpole_core.serialize import jsonable
from pidpole_core.tuning.pipeline import POINT_COLUMNS

from ..deps import (
    AUTH_RESPONSES,
    BUSY_RESPONSES,
    ComputeSlot,
    DispatcherDep,
    OwnerDep,
    SessionDep,
    SettingsDep,
)
from ..queries import MAX_OFFSET, get_owned, require_succeeded, unprocessable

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
        study_id=job.study_id,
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
    session: SessionDep,
    settings: SettingsDep,
    owner: OwnerDep,
    dispatcher: DispatcherDep,
) -> JobOut:
    """Queue a robust-design job; poll ``Location`` for its status."""
    job = submit(session, settings, owner, dispatcher, job_in)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return _out(job)


@router.get("", response_model=JobPage)
def list_jobs(
    session: SessionDep,
    owner: OwnerDep,
    status_: Annotated[Status | None, Query(alias="status")] = None,
    standalone: Annotated[
        bool | None,
        Query(description="true: only jobs submitted on their own; false: only studies' jobs"),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> JobPage:
    """The caller's jobs, newest first; a study's design jobs carry its ``study_id``."""
    where = [owned_by(Job, owner)]
    if status_ is not None:
        where.append(status_filter(Job, status_))
    if standalone is not None:
        where.append(Job.study_id.is_(None) if standalone else Job.study_id.is_not(None))
    total, jobs = page(session, Job, where, limit, offset)
    return JobPage(items=[_out(j) for j in jobs], total=total, limit=limit, offset=offset)


@router.get("/{job_id}", response_model=JobOut, responses={404: {"description": "no such job"}})
def get_job(job_id: str, session: SessionDep, owner: OwnerDep) -> JobOut:
    return _out(_own_job(session, job_id, owner))


@router.get(
    "/{job_id}/result",
    response_model=ResultOut,
    responses={
        404: {"description": "no such job"},
        409: {"description": "the job has not succeeded (yet)"},
    },
)
def get_result(job_id: str, session: SessionDep, owner: OwnerDep) -> dict[str, Any]:
    """The design document, identical to ``pidpole design --json``."""
    return require_succeeded(_own_job(session, job_id, owner), "job").document


@router.get(
    "/{job_id}/points",
    dependencies=[ComputeSlot],
    response_model=PointsPage,
    responses={
        200: {"content": {"text/csv": {}}},
        404: {"description": "no such job or pole type"},
        409: {"description": "the job has not succeeded (yet)"},
        **BUSY_RESPONSES,
    },
)
def get_points(
    job_id: str,
    session: SessionDep,
    owner: OwnerDep,
    pole_type: PoleType = "real",
    kp_from: str | None = None,
    format: Literal["json", "csv"] = "json",
    limit: Annotated[int, Query(ge=1, le=100_000)] = 1000,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
):
    """Stable points ``(m, zeta_cl, omega_cl, Kp, Ki, Kd)`` of one design, in sample order.

    ``kp_from`` defaults to the expression selected for the pole type."""
    job = _own_job(session, job_id, owner)
    doc = require_succeeded(job, "job").document
    if pole_type not in doc["counts"]:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"the job has no pole type {pole_type}")
    kp_from = kp_from or doc["selected"].get(pole_type)
    if kp_from is not None and kp_from not in doc["counts"][pole_type]:
        raise unprocessable(
            ("query", "kp_from"), f"choose one of {', '.join(doc['counts'][pole_type])}"
        )
    total, pts = (
        job_points_page(session, job, pole_type, kp_from, offset, limit)
        if kp_from
        else (0, np.empty((0, 6)))
    )
    page = [[float(x) for x in row] for row in pts]
    if format == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf)
        writer.writerow(POINT_COLUMNS)
        writer.writerows([[repr(x) for x in row] for row in page])
        return PlainTextResponse(
            buf.getvalue(), media_type="text/csv", headers={"X-Total-Count": str(total)}
        )
    return PointsPage(
        pole_type=pole_type,
        kp_from=kp_from,
        columns=list(POINT_COLUMNS),
        items=page,
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get(
    "/{job_id}/responses",
    dependencies=[ComputeSlot],
    response_model=dict[str, Any],
    responses={
        404: {"description": "no such job or pole type"},
        409: {"description": "the job has not succeeded (yet)"},
        **BUSY_RESPONSES,
    },
)
def get_responses(
    job_id: str,
    session: SessionDep,
    owner: OwnerDep,
    pole_type: PoleType = "real",
    points: Annotated[int, Query(ge=10, le=5000)] = 400,
) -> dict[str, Any]:
    """Set-point and load-disturbance step responses (true delay) of the job's robust
    controller of ``pole_type`` beside the SIMC, AMIGO and IMC tunings of the same plant, on
    one time grid of ``points`` samples (what ``pidpole plot responses --baselines`` draws)."""
    from pidpole_core import SOPTD
    from pidpole_core.analysis.timeresp import default_horizon, responses
    from pidpole_core.tuning.baselines import baseline_gains

    doc = require_succeeded(_own_job(session, job_id, owner), "job").document
    robust = doc["robust"].get(pole_type)
    if robust is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"the job has no {pole_type} controller")
    plant = SOPTD.from_dict(doc["plant"])
    gains = (robust["Kp"], robust["Ki"], robust["Kd"])
    controllers = {f"robust ({pole_type})": gains, **baseline_gains(plant)}
    horizon = default_horizon(plant, gains)
    out: dict[str, Any] = {"t_end": horizon, "controllers": {}}
    for name, g in controllers.items():
        r = responses(plant, g, t_end=horizon)
        pick = np.linspace(0, len(r.t) - 1, min(points, len(r.t))).round().astype(int)
        out["t"] = r.t[pick].tolist()
        out["controllers"][name] = {
            "gains": list(g),
            **{k: getattr(r, k)[pick].tolist() for k in
               ("setpoint_y", "setpoint_u", "disturbance_y", "disturbance_u")},
        }  # fmt: skip
    return jsonable(out)


@router.delete("/{job_id}", response_model=JobOut, responses={404: {"description": "no job"}})
def delete_job(
    job_id: str,
    session: SessionDep,
    owner: OwnerDep,
    dispatcher: DispatcherDep,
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
