"""/v1/studies: designs of several plants as jobs, reduced to rules, tests and a report."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.responses import HTMLResponse, JSONResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from services.jobs import JobError, fail_job
from services.models import ACTIVE, Study
from services.schemas import Progress, Status, StudyIn, StudyOut, StudyPage, StudyResultOut
from services.settings import Settings
from services.studies import cancel_study, create_study, fail_study

from ..deps import AUTH_RESPONSES, get_dispatcher, get_owner, get_session, get_settings
from ..queries import get_owned, owned_by, page, public_status, require_succeeded, status_filter
from .jobs import _unprocessable

router = APIRouter(prefix="/v1/studies", tags=["studies"], responses=AUTH_RESPONSES)


def _out(study: Study) -> StudyOut:
    done = sum(1 for j in study.jobs if j.status == "succeeded")
    return StudyOut(
        id=study.id,
        status=public_status(study.status),
        progress=Progress(done=done, total=study.n_jobs),
        jobs={j.study_plant: j.id for j in study.jobs},
        created_at=study.created_at,
        started_at=study.started_at,
        finished_at=study.finished_at,
        error=study.error,
        request=study.request,
    )


def _own_study(session: Session, study_id: str, owner: str | None) -> Study:
    return get_owned(session, Study, study_id, owner, "study")


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=StudyOut,
    responses={
        422: {"description": "invalid request, the field is named"},
        429: {"description": "too many active studies for this key"},
        503: {"description": "the broker is unreachable; nothing was queued"},
    },
)
def submit_study(
    study_in: StudyIn,
    response: Response,
    session: Session = Depends(get_session),
    settings: Settings = Depends(get_settings),
    owner: str | None = Depends(get_owner),
    dispatcher=Depends(get_dispatcher),
) -> StudyOut:
    """Queue a study: one design job per plant over the workers, then the study reduction
    (robustness, tuning rules, hypothesis tests, correlation, cost, report)."""
    if study_in.samples > settings.max_samples:
        raise _unprocessable(
            ("body", "samples"), f"samples must be <= {settings.max_samples} on this service"
        )
    if len(study_in.plants) > settings.max_study_plants:
        raise _unprocessable(
            ("body", "plants"),
            f"at most {settings.max_study_plants} plants per study on this service",
        )
    active = session.execute(
        select(func.count())
        .select_from(Study)
        .where(owned_by(Study, owner), Study.status.in_(ACTIVE))
    ).scalar_one()
    if active >= settings.max_active_jobs_per_key:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"{active} studies are active for this key; wait for one to finish",
            headers={"Retry-After": "30"},
        )
    try:
        study, jobs = create_study(session, study_in, owner, settings.shard_samples)
    except JobError as exc:
        raise _unprocessable(exc.field, str(exc)) from None
    session.commit()  # the study and its jobs exist before any task looks for them
    try:
        for job in jobs:
            ids = dispatcher.submit_shards(job.id, [sh.index for sh in job.shards])
            for sh in job.shards:
                sh.task_id = ids.get(sh.index)
    except Exception as exc:  # broker down: record why on the study and its jobs; tasks
        # already published find their job failed and do nothing
        session.rollback()
        why = f"broker unavailable at submission, nothing ran: {type(exc).__name__}"
        fail_study(settings.database_url, study.id, why)
        for job in jobs:
            fail_job(settings.database_url, job.id, why)
        return JSONResponse(
            status_code=503,
            headers={"Retry-After": "5"},
            content={
                "detail": "the job queue is unavailable; the study was not queued, submit again",
                "study_id": study.id,
            },
        )
    session.commit()
    session.refresh(study)
    response.headers["Location"] = f"/v1/studies/{study.id}"
    return _out(study)


@router.get("", response_model=StudyPage)
def list_studies(
    status_: Status | None = Query(None, alias="status"),
    limit: int = Query(50, ge=1, le=500),
    offset: int = Query(0, ge=0),
    session: Session = Depends(get_session),
    owner: str | None = Depends(get_owner),
) -> StudyPage:
    """The caller's studies, newest first."""
    where = [owned_by(Study, owner)]
    if status_ is not None:
        where.append(status_filter(Study, status_))
    total, rows = page(session, Study, where, limit, offset)
    return StudyPage(items=[_out(s) for s in rows], total=total, limit=limit, offset=offset)


@router.get(
    "/{study_id}", response_model=StudyOut, responses={404: {"description": "no such study"}}
)
def get_study(
    study_id: str, session: Session = Depends(get_session), owner: str | None = Depends(get_owner)
) -> StudyOut:
    """Status and progress over the study's design jobs."""
    return _out(_own_study(session, study_id, owner))


@router.get(
    "/{study_id}/result",
    response_model=StudyResultOut,
    responses={
        404: {"description": "no such study"},
        409: {"description": "the study has not succeeded (yet)"},
    },
)
def get_study_result(
    study_id: str, session: Session = Depends(get_session), owner: str | None = Depends(get_owner)
) -> dict:
    """The study document, the same as ``pidpole study --json``."""
    study = _own_study(session, study_id, owner)
    require_succeeded(study, "study")
    return study.result.document


@router.get(
    "/{study_id}/report",
    response_class=HTMLResponse,
    responses={
        200: {"content": {"text/html": {}}, "description": "the self-contained HTML report"},
        404: {"description": "no such study, or submitted with report=false"},
        409: {"description": "the study has not succeeded (yet)"},
    },
)
def get_study_report(
    study_id: str, session: Session = Depends(get_session), owner: str | None = Depends(get_owner)
) -> HTMLResponse:
    """The HTML report (tables and embedded figures), as ``pidpole study --report``."""
    study = _own_study(session, study_id, owner)
    require_succeeded(study, "study")
    if study.result.report is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the study was submitted with report=false")
    return HTMLResponse(study.result.report)


@router.delete(
    "/{study_id}", response_model=StudyOut, responses={404: {"description": "no such study"}}
)
def delete_study(
    study_id: str,
    session: Session = Depends(get_session),
    owner: str | None = Depends(get_owner),
    dispatcher=Depends(get_dispatcher),
) -> StudyOut:
    """Cancel a study and its unfinished design jobs; a finished study is left as it is."""
    study = _own_study(session, study_id, owner)
    revoke = cancel_study(session, study)
    session.commit()
    for job_id, task_ids in revoke:
        try:
            dispatcher.revoke(job_id, task_ids)
        except Exception:  # tasks also check the status before running
            pass
    session.refresh(study)
    return _out(study)
