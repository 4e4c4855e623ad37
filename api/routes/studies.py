"""/v1/studies: designs of several plants as jobs, reduced to rules, tests and a report."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import HTMLResponse
from sqlalchemy.orm import Session

from pidpole.services.models import Study
from pidpole.services.queries import owned_by, page, public_status, status_filter
from pidpole.services.schemas import Progress, Status, StudyIn, StudyOut, StudyPage, StudyResultOut
from pidpole.services.studies import cancel_study
from pidpole.services.submission import submit_study as submit

from ..deps import AUTH_RESPONSES, DispatcherDep, OwnerDep, SessionDep, SettingsDep
from ..queries import MAX_OFFSET, get_owned, require_succeeded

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
    session: SessionDep,
    settings: SettingsDep,
    owner: OwnerDep,
    dispatcher: DispatcherDep,
) -> StudyOut:
    """Queue a study: one design job per plant over the workers, then the study reduction
    (robustness, tuning rules, hypothesis tests, correlation, cost, report)."""
    study = submit(session, settings, owner, dispatcher, study_in)
    response.headers["Location"] = f"/v1/studies/{study.id}"
    return _out(study)


@router.get("", response_model=StudyPage)
def list_studies(
    session: SessionDep,
    owner: OwnerDep,
    status_: Annotated[Status | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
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
def get_study(study_id: str, session: SessionDep, owner: OwnerDep) -> StudyOut:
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
def get_study_result(study_id: str, session: SessionDep, owner: OwnerDep) -> dict[str, Any]:
    """The study document, the same as ``pidpole study --json``."""
    study = _own_study(session, study_id, owner)
    return require_succeeded(study, "study").document


@router.get(
    "/{study_id}/report",
    response_class=HTMLResponse,
    responses={
        200: {"content": {"text/html": {}}, "description": "the self-contained HTML report"},
        404: {"description": "no such study, or submitted with report=false"},
        409: {"description": "the study has not succeeded (yet)"},
    },
)
def get_study_report(study_id: str, session: SessionDep, owner: OwnerDep) -> HTMLResponse:
    """The HTML report (tables and embedded figures), as ``pidpole study --report``."""
    result = require_succeeded(_own_study(session, study_id, owner), "study")
    if result.report is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the study was submitted with report=false")
    return HTMLResponse(result.report)


@router.delete(
    "/{study_id}", response_model=StudyOut, responses={404: {"description": "no such study"}}
)
def delete_study(
    study_id: str,
    session: SessionDep,
    owner: OwnerDep,
    dispatcher: DispatcherDep,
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
