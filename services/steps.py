"""The steps of a job, shared by the embedded executor and the Celery workers.

A job is split into shards of whole sample blocks, so its result does not depend on the split.
Every step takes IDs and reads what it needs from the database:

* :func:`sample_shard` samples one shard and stores its stable masks and block statistics.
* When every shard is done, :func:`reduce_job` plans the reduction from the shards' small
  statistics (selection, centres) and dispatches one :func:`summarise_shard` per shard: these
  regenerate the selected stable points of their own shard and summarise them, in parallel on
  the sampling workers. When the last summary is stored, :func:`reduce_job` runs again and
  finishes (medians, modality, measures).
* Every step is idempotent (conditional updates; the shard key and the result's key are
  unique), and a step that finds its work already done sends the next step again, so a
  redelivered or retried task never leaves a job waiting for a message that was lost.

:func:`run_unit` is what a queue runs: the step under its heartbeat, its deterministic error
recorded on the job, and the next step dispatched.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from sqlalchemy import case, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from pidpole_core.serialize import jsonable
from pidpole_core.tuning.pipeline import (
    DesignConfig,
    ReductionPlan,
    ShardSummary,
    finish_reduction,
    merge_shards,
    reduction_plan,
    stable_points,
)
from pidpole_core.tuning.pipeline import sample_shard as sample_blocks
from pidpole_core.tuning.pipeline import summarise_shard as summarise_blocks

from . import runs, studies
from .db import session_scope
from .errors import TRANSIENT, Transient, run_step
from .jobs import fail_job, start_job
from .models import FINISHED, Job, Result, Shard, changed, end_run, is_active, utcnow
from .storage import job_shards, load_design, load_shards, pack, shard_result, unpack
from .units import RUN_KINDS, Unit, heartbeat

if TYPE_CHECKING:
    from .dispatch import Dispatcher

log = logging.getLogger(__name__)


def sample_shard(url: str, job_id: str, index: int, threads: int = 1) -> bool:
    """Sample shard ``index`` of ``job_id`` unless it is done or the job has ended.

    Returns True when the caller should dispatch the reduction: this shard completed the job,
    or it had been done already and the job still waits for its plan (the earlier delivery
    may have died before dispatching; a duplicate reduction is harmless).
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED:
            return False
        shard = s.execute(
            select(Shard).where(Shard.job_id == job_id, Shard.index == index)
        ).scalar_one()
        already = shard.status == "done"
        if not already:
            start_job(s, job)
            shard.attempts += 1
            cfg = DesignConfig.from_dict(job.config)
            first, last = shard.first_block, shard.last_block
    if not already:
        t0 = time.perf_counter()
        result = sample_blocks(cfg, first, last, threads=threads)
        masks, stats = pack(result.mask_arrays(cfg.samples)), pack(result.stats_arrays())
        with session_scope(url) as s:
            # conditional update: a concurrent duplicate of this task cannot store twice
            s.execute(
                update(Shard)
                .where(Shard.job_id == job_id, Shard.index == index, Shard.status != "done")
                .values(status="done", masks=masks, stats=stats, seconds=time.perf_counter() - t0)
            )
    with session_scope(url) as s:
        if record_progress(s, job_id):
            return True
        job = s.get(Job, job_id)
        return already and job is not None and job.status == "reducing" and job.plan is None


def record_progress(s: Session, job_id: str) -> bool:
    """Store the job's count of done shards (whatever the recovery sweep found stalled is
    moving again); True when this call moved the job, all its shards done, to reducing.

    The count is taken by the UPDATE itself and never lowers the stored one: counted apart
    (before), a shard finishing between another's count and its write let that write put
    the older, lower count over the newer (a succeeded job read 3 of 4 shards done)."""
    done = (
        select(func.count())
        .select_from(Shard)
        .where(Shard.job_id == job_id, Shard.status == "done")
        .scalar_subquery()
    )
    progress = case((done > Job.shards_done, done), else_=Job.shards_done)
    s.execute(update(Job).where(Job.id == job_id).values(shards_done=progress, stalled_since=None))
    claim = (
        update(Job)
        .where(Job.id == job_id, Job.status.in_(("queued", "running")), Job.n_shards == done)
        .values(status="reducing")
    )
    return changed(s, claim) == 1


def summarise_shard(url: str, job_id: str, index: int) -> bool:
    """Compute shard ``index``'s part of the reduction unless it is stored.

    Returns True when the caller should dispatch the final reduction (this summary was the
    last, or it was stored already and the final step has not stored the result).
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED or job.plan is None:
            return False
        shard = s.execute(
            select(Shard).where(Shard.job_id == job_id, Shard.index == index)
        ).scalar_one()
        already = shard.summary is not None
        if not already:
            cfg = DesignConfig.from_dict(job.config)
            plan = ReductionPlan.from_dict(job.plan)
            result = shard_result(shard, cfg.samples, designs=plan.designs)
    if not already:
        masks = {pt: result.masks[pt, kf] for pt, kf in plan.designs.items()}
        part = summarise_blocks(cfg, plan, masks, result.first_block, result.last_block)
        blob = pack(part.to_arrays())
        with session_scope(url) as s:
            s.execute(
                update(Shard)
                .where(Shard.job_id == job_id, Shard.index == index, Shard.summary.is_(None))
                .values(summary=blob)
            )
            s.execute(update(Job).where(Job.id == job_id).values(stalled_since=None))
    with session_scope(url) as s:
        done = s.execute(
            select(func.count())
            .select_from(Shard)
            .where(Shard.job_id == job_id, Shard.summary.is_not(None))
        ).scalar_one()
        claim = (
            update(Job)
            .where(
                Job.id == job_id,
                Job.status == "reducing",
                Job.reduce_stage == "summarising",
                Job.n_shards == done,
            )
            .values(reduce_stage="final")
        )
        if changed(s, claim) == 1:
            return True
        if not already:
            return False
        stage = s.execute(select(Job.reduce_stage).where(Job.id == job_id)).scalar_one_or_none()
        stored = s.execute(select(Result.job_id).where(Result.job_id == job_id)).first()
        return stage == "final" and stored is None


def reduce_job(url: str, job_id: str, dispatch_summaries: Callable[[str, list[int]], None]) -> bool:
    """Advance the reduction of a job whose shards are done (idempotent).

    Without a plan: plan it and dispatch every shard's summary. With missing summaries:
    dispatch those. With all of them: finish, store the result and the job's success.
    Returns True when the job has its result.
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.result is not None:
            return job is not None
        if job.status in FINISHED:
            return False
        cfg = DesignConfig.from_dict(job.config)
        started = job.started_at or job.created_at
        if job.plan is None:
            _, parts = load_shards(s, job, masks=False)
            plan = reduction_plan(cfg, merge_shards(cfg, parts))
            # a concurrent duplicate computes the same plan: writing it twice is harmless
            s.execute(
                update(Job)
                .where(Job.id == job_id, is_active(Job.status))
                .values(
                    status="reducing",
                    plan=jsonable(plan.to_dict()),
                    reduce_stage="summarising",
                    stalled_since=None,
                )
            )
            todo = list(range(job.n_shards))
        else:
            todo = list(
                s.execute(
                    select(Shard.index).where(Shard.job_id == job_id, Shard.summary.is_(None))
                )
                .scalars()
                .all()
            )
    if todo:
        dispatch_summaries(job_id, todo)
        return False
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        assert job is not None and job.plan is not None
        notes = list(job.config.get("notes", []))  # what the delay floor changed
        plan = ReductionPlan.from_dict(job.plan)
        shards = job_shards(s, job_id)
        stats = merge_shards(cfg, [shard_result(sh, cfg.samples, masks=False) for sh in shards])
        summaries = [ShardSummary.from_arrays(unpack(sh.summary)) for sh in shards if sh.summary]

    @functools.cache
    def masks() -> dict[tuple[str, str], list[np.ndarray]]:
        # read once, and only for a multimodal stable set
        with session_scope(url) as s:
            job = s.get(Job, job_id)
            assert job is not None
            return load_design(s, job)[1].masks

    def points_of(pt: str) -> np.ndarray:
        kf = plan.designs[pt]
        return stable_points(cfg, masks()[pt, kf], pt, kf)

    def elapsed() -> float:  # the job's wall time: from its first shard's start
        return (utcnow() - started).total_seconds()

    result = finish_reduction(cfg, plan, stats, summaries, points_of, elapsed=elapsed)
    body = result.to_dict()
    doc = jsonable(body | {"notes": [*notes, *body["notes"]]})
    try:
        with session_scope(url) as s:
            job = s.get(Job, job_id)
            if job is None or job.status in FINISHED:
                return job is not None and job.result is not None
            if not end_run(s, Job, job_id, "succeeded"):  # cancelled or failed meanwhile
                return False
            s.add(Result(job_id=job_id, document=doc))
    except IntegrityError:  # a duplicate reduction got there first
        log.info("job %s: result already stored", job_id)
    return True


def _job_step(
    step: Callable[[], bool], what: str, url: str, job_id: str, transient: Transient
) -> bool:
    return run_step(step, what, f"job {job_id}", lambda m: fail_job(url, job_id, m), transient)


def run_unit(unit: Unit, dispatcher: Dispatcher, transient: Transient = TRANSIENT) -> None:
    """Run one unit of work under its heartbeat, then dispatch what it made due.

    Exceptions of the ``transient`` types propagate untouched (the caller retries, and the
    recovery sweep re-dispatches what is given up); any other error is recorded on the job or
    study, which fails with the reason, and re-raised. A failure to dispatch the next step is
    not the job's failure either: the job stays active and the sweep finds the step due.
    """
    url = dispatcher.url
    with heartbeat(url, unit, dispatcher.heartbeat_interval):
        if unit.kind == "study":
            studies.reduce_study_task(url, unit.owner_id, transient)
            return
        if unit.kind in RUN_KINDS:
            runs.run_unit(unit, dispatcher, transient)
            return
        job_id, index = unit.owner_id, unit.index
        if unit.kind == "shard":
            assert index is not None
            step = functools.partial(sample_shard, url, job_id, index, dispatcher.threads)
        elif unit.kind == "summary":
            assert index is not None
            step = functools.partial(summarise_shard, url, job_id, index)
        else:
            step = functools.partial(reduce_job, url, job_id, dispatcher.submit_summaries)
        due = _job_step(step, unit.describe(), url, job_id, transient)
    if not due:
        return
    if unit.kind != "reduce":
        dispatcher.submit_reduce(job_id)
        return
    # the result is stored (also on a redelivery that finds it stored): the study reduction
    # when this was the study's last job
    study_id = studies.after_job(url, job_id)
    if study_id is not None:
        dispatcher.submit_study_reduce(study_id)
