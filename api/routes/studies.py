"""/v1/studies: designs of several plants as jobs, reduced to rules, tests and a report (submit,
list, status, result and cancel from :mod:`pidpole.api.resource`), and a study's report."""

from __future__ import annotations

from fastapi import HTTPException, status
from fastapi.responses import HTMLResponse
from sqlalchemy.orm import Session

from pidpole.services.models import Study
from pidpole.services.queries import public_status
from pidpole.services.schemas import StudyIn
from pidpole.services.studies import cancel_study
from pidpole.services.submission import submit_study as submit

from ..answers import get_owned, require_succeeded
from ..deps import OwnerDep, SessionDep
from ..resource import JobKind, resource_router
from ..schemas import Progress, StudyOut, StudyPage, StudyResultOut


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


STUDIES = JobKind(
    noun="study",
    plural="studies",
    model=Study,
    request=StudyIn,
    out=StudyOut,
    page=StudyPage,
    result=StudyResultOut,
    to_out=_out,
    submit=submit,
    cancel=cancel_study,
    docs={
        "submit": "Queue a study: one design job per plant over the workers, then the study "
        "reduction\n(robustness, tuning rules, hypothesis tests, correlation, cost, report).",
        "list": "The caller's studies, newest first.",
        "get": "Status and progress over the study's design jobs.",
        "result": "The study document, the same as ``pidpole study --json``.",
        "cancel": "Cancel a study and its unfinished design jobs; a finished study is left as "
        "it is.",
    },
)
router = resource_router(STUDIES)


def _own_study(session: Session, study_id: str, owner: str | None) -> Study:
    return get_owned(session, Study, study_id, owner, "study")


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
