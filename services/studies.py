"""Study orchestration: one design job per plant, then a study-level reduction.

A study is stored with its design jobs (``jobs.study_id``); the jobs run exactly like jobs
submitted on their own (same shards, same reducer). When the reduction of a study's job
finishes, :func:`after_job` checks whether every job of the study has succeeded and claims the
study reduction with a conditional update, so exactly one caller dispatches it.
:func:`reduce_study` rebuilds each plant's design from its stored result and shard masks and
runs :func:`pidpole_core.studies.runner.analyse` (and the report) — the same code as the in-process
study, hence the same document.
"""

from __future__ import annotations

import logging

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from pidpole_core import SOPTD, DesignResult
from pidpole_core.studies.runner import StudyConfig, analyse

from .db import session_scope
from .errors import InvalidRequest, Transient, run_step
from .jobs import cancel_job, create_job
from .models import FINISHED, Job, Study, StudyResult, changed, end_run
from .schemas import JobIn, StudyIn
from .storage import load_design

log = logging.getLogger(__name__)


def _config(study: Study) -> StudyConfig:
    c = study.config
    return StudyConfig(
        plants=tuple((name, SOPTD.from_dict(p)) for name, p in c["plants"]),
        samples=c["samples"],
        seed=c["seed"],
        preset=c["preset"],
        pole_types=tuple(c["pole_types"]),
        kp_from=tuple(c["kp_from"]),
        formulas=c["formulas"],
        pade_order=c["pade_order"],
        robustness_plants=c["robustness_plants"],
        cost=c["cost"],
        rule_scaling=c.get("rule_scaling", "K"),  # studies stored before the scalings: K
        box_scale=c.get("box_scale", "absolute"),  # stored before the box scales: absolute
    )


def create_study(session: Session, study_in: StudyIn, owner: str | None, shard_samples: int):
    """Insert a queued study and one queued design job per plant (the caller commits)."""
    named = study_in.named_plants()
    plants = []
    for i, (name, p) in enumerate(named):
        try:
            plants.append((name, p.to_plant()))
        except ValueError as exc:
            raise InvalidRequest(("body", "plants", i), str(exc)) from None
    try:
        cfg = StudyConfig(
            plants=tuple(plants),
            samples=study_in.samples,
            seed=study_in.seed,
            preset=study_in.preset,
            pole_types=tuple(study_in.pole_types),
            kp_from=tuple(study_in.kp_from),
            formulas=study_in.formulas,
            pade_order=study_in.pade_order,
            robustness_plants=study_in.robustness_plants,
            cost=study_in.cost,
            rule_scaling=study_in.rule_scaling,
            box_scale=study_in.box_scale,
        )
    except ValueError as exc:
        raise InvalidRequest(("body",), str(exc)) from None
    study = Study(
        owner=owner,
        status="queued",
        request=study_in.model_dump(mode="json"),
        config=cfg.to_dict()
        | {
            "plants": [
                [name, plant.to_dict() | {"label": plant.label}] for name, plant in cfg.plants
            ],
            "report": study_in.report,
        },
        n_jobs=len(plants),
    )
    session.add(study)
    session.flush()
    jobs = []
    for name, p in named:
        job_in = JobIn(
            plant=p,
            samples=study_in.samples,
            seed=study_in.seed,
            preset=study_in.preset,
            **study_in.method_options(),
        )
        jobs.append(create_job(session, job_in, owner, shard_samples, study=(study.id, name)))
    return study, jobs


def after_job(url: str, job_id: str) -> str | None:
    """After a job of a study finished: return the study id when the caller must dispatch
    the study reduction — every job succeeded and this call claimed it, or it was claimed but
    has stored no result (a retried or redelivered call whose dispatch may have been lost:
    dispatching twice only costs time, :func:`reduce_study` is idempotent)."""
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.study_id is None:
            return None
        study_id = job.study_id
        statuses = s.execute(select(Job.status).where(Job.study_id == study_id)).scalars().all()
        if any(st != "succeeded" for st in statuses):
            return None
        claim = (
            update(Study)
            .where(Study.id == study_id, Study.status.in_(("queued", "running")))
            .values(status="reducing")
        )
        if changed(s, claim) == 1:
            return study_id
        study = s.get(Study, study_id)
        if study is not None and study.status == "reducing" and study.result is None:
            return study_id
        return None


def fail_study(url: str, study_id: str, message: str) -> None:
    with session_scope(url) as s:
        end_run(s, Study, study_id, "failed", message)


def _designs(s: Session, study: Study, config: StudyConfig) -> dict[str, DesignResult]:
    out = {}
    for job in study.jobs:
        cfg, merged = load_design(s, job)
        assert job.result is not None and job.study_plant is not None  # every job succeeded
        doc = job.result.document
        out[job.study_plant] = DesignResult(
            config=cfg,
            counts=merged.counts,
            selected=doc["selected"],
            robust=doc["robust"],
            timing=doc["timing"],
            masks=merged.masks,
            classical=doc.get("classical", {}),
            recommended=doc.get("recommended", {}),
            notes=doc.get("notes", []),
        )
    return {name: out[name] for name, _ in config.plants}


def reduce_study(url: str, study_id: str) -> None:
    """Analyse the finished designs, render the report, store (idempotent)."""
    with session_scope(url) as s:
        study = s.get(Study, study_id)
        if study is None or study.status in FINISHED or study.result is not None:
            return
        config = _config(study)
        want_report = bool(study.config.get("report", True))
        designs = _designs(s, study, config)
    result = analyse(config, designs)
    report = None
    if want_report:
        from pidpole_core.studies.report import render_report

        report = render_report(result)
    try:
        with session_scope(url) as s:
            if not end_run(s, Study, study_id, "succeeded"):  # cancelled or failed meanwhile
                return
            s.add(StudyResult(study_id=study_id, document=result.document, report=report))
    except IntegrityError:
        log.info("study %s: result already stored", study_id)


def cancel_study(s: Session, study: Study) -> list[tuple[str, list[str]]]:
    """Cancel the study and its unfinished jobs; ``(job id, task ids to revoke)`` pairs."""
    ended = end_run(s, Study, study.id, "cancelled")
    s.refresh(study)
    if not ended:
        return []
    return [(job.id, cancel_job(s, job)) for job in study.jobs]


def reduce_study_task(url: str, study_id: str, transient: Transient = ()) -> None:
    """Run the study reduction; a deterministic error fails the study with the reason."""
    step = lambda: reduce_study(url, study_id)  # noqa: E731
    fail = lambda message: fail_study(url, study_id, message)  # noqa: E731
    run_step(step, "study reduce", f"study {study_id}", fail, transient)
