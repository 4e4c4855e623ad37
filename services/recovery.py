"""The recovery sweep: the database says what is unfinished, the executor says what is queued
or running, and whatever is neither is dispatched again.

Every unit of work is idempotent (:mod:`pidpole.services.steps`), so dispatching one twice costs
time, never a wrong or duplicated result. A sweep:

1. takes the executor's :class:`~pidpole.services.dispatch.Census` (the task ids in the
   broker's queues and those delivered to workers; ``None`` when the broker does not answer:
   then it does nothing);
2. lists the units each active job and study still needs, from the database alone: shards not
   sampled, summaries not stored, a reduction whose result is not stored;
3. keeps those alive: queued; delivered and heartbeating (or delivered less than
   ``heartbeat_timeout`` ago); heartbeating anywhere; or sent less than ``heartbeat_timeout``
   ago (the message may be on its way). In the embedded mode the census is complete: alive is
   exactly "in the census";
4. dispatches the rest again, and marks the job (or study) stalled since then; progress clears
   the mark. A job or study still losing work ``stall_timeout`` seconds after it first stalled
   fails with the reason.

The lost cases it covers: a broker that restarted without persistence (queues and delivered
messages gone), steps whose retries were exhausted during a database outage, a worker killed
while it held a message (found by its missing heartbeat within ``heartbeat_timeout`` plus one
sweep, instead of the broker's visibility timeout), a process that stopped between two steps.

Sweeps run in the API process (a thread) and in every worker's main process (a timer of
Celery's), at most one at a time per database: a lease row in ``tasks`` (key ``sweep``).
"""

from __future__ import annotations

import logging
import os
import socket
import uuid
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timedelta

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from .db import insert_for, session_scope
from .dispatch import Census, Dispatcher
from .jobs import fail_job
from .models import (
    FINISHED,
    Job,
    Result,
    Run,
    Shard,
    Study,
    StudyResult,
    Task,
    changed,
    is_active,
    utcnow,
)
from .periodic import Periodic
from .runs import due_units, fail_run
from .settings import Settings
from .studies import fail_study
from .units import RUN_KINDS, Unit, task_rows

log = logging.getLogger(__name__)

LEASE_KEY = "sweep"


@dataclass
class SweepReport:
    """What one sweep did: units dispatched again (``key -> why``), runs failed."""

    redispatched: dict[str, str] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Due:
    unit: Unit
    since: datetime  # when the need for the unit arose, if it has no dispatch row


def _job_units(s: Session, jobs: list[Job]) -> list[_Due]:
    """The units the active ``jobs`` still need (read without the shards' blobs)."""
    if not jobs:
        return []
    by_id = {j.id: j for j in jobs}
    shards: dict[str, list[tuple[int, bool, bool]]] = defaultdict(list)
    stored: set[str] = set()
    ids = list(by_id)
    for start in range(0, len(ids), 500):  # bounded IN lists, every active job
        chunk = ids[start : start + 500]
        rows = s.execute(
            select(Shard.job_id, Shard.index, Shard.status, Shard.summary.is_not(None)).where(
                Shard.job_id.in_(chunk)
            )
        )
        for job_id, index, status, summarised in rows:
            shards[job_id].append((index, status == "done", bool(summarised)))
        stored.update(s.execute(select(Result.job_id).where(Result.job_id.in_(chunk))).scalars())
    out = []
    for job in jobs:
        since = job.created_at
        todo = [i for i, done, _ in shards[job.id] if not done]
        if todo:
            out += [_Due(Unit("shard", job.id, i), since) for i in todo]
            continue
        if job.id in stored:
            continue  # finished a moment ago
        if job.plan is not None:
            missing = [i for i, _, summarised in shards[job.id] if not summarised]
            if missing:
                out += [_Due(Unit("summary", job.id, i), since) for i in missing]
                continue
        out.append(_Due(Unit("reduce", job.id), since))
    return out


def _study_units(s: Session, studies: list[Study], now: datetime, grace: timedelta) -> list[_Due]:
    """Studies due for their reduction: claimed without a result, or every job succeeded a
    while ago and nobody claimed it (the process stopped in between: claim it here)."""
    out = []
    for study in studies:
        if study.status != "reducing":
            jobs = s.execute(
                select(Job.status, Job.finished_at).where(Job.study_id == study.id)
            ).all()
            if not jobs or any(st != "succeeded" for st, _ in jobs):
                continue
            last = max((f for _, f in jobs if f is not None), default=study.created_at)
            if now - last < grace:
                continue  # the job that finished last is claiming it right now
            claim = (
                update(Study)
                .where(Study.id == study.id, Study.status.in_(("queued", "running")))
                .values(status="reducing")
            )
            if changed(s, claim) != 1:
                continue
        elif s.get(StudyResult, study.id) is not None:
            continue
        out.append(_Due(Unit("study", study.id), study.created_at))
    return out


def _why_lost(
    row: Task | None, due: _Due, census: Census, now: datetime, timeout: timedelta
) -> str | None:
    """``None`` when the unit is alive, else why it is considered lost."""
    if census.complete:  # the embedded executor: it knows everything that runs
        if row is not None and (row.task_id in census.queued or row.task_id in census.delivered):
            return None
        return "not queued or running in this process"
    if row is None:
        return None if now - due.since < timeout else "never dispatched"
    if row.heartbeat_at is not None and now - row.heartbeat_at < timeout:
        return None
    if row.task_id in census.queued:
        return None
    delivered = census.delivered.get(row.task_id)
    if delivered is not None:
        if now.timestamp() - delivered < timeout.total_seconds():
            return None
        return "its worker stopped (no heartbeat)"
    if now - row.dispatched_at < timeout:
        return None
    return "not in the broker"


def sweep(dispatcher: Dispatcher, settings: Settings, now: datetime | None = None) -> SweepReport:
    """One sweep (see the module's documentation); what it did."""
    report = SweepReport()
    census = dispatcher.census()  # before the database: a unit sent meanwhile looks recent
    if census is None:
        log.info("recovery sweep skipped: the broker does not answer")
        return report
    url = dispatcher.url
    now = now or utcnow()
    timeout = timedelta(seconds=settings.heartbeat_timeout)
    stall = timedelta(seconds=settings.stall_timeout)
    with session_scope(url) as s:
        jobs = list(s.execute(select(Job).where(is_active(Job.status))).scalars())
        studies = list(s.execute(select(Study).where(is_active(Study.status))).scalars())
        runs = list(s.execute(select(Run).where(is_active(Run.status))).scalars())
        # the embedded executor's census is complete: no grace for a claim in progress (a
        # duplicate study reduction is only a waste)
        grace = timedelta(0) if census.complete else timeout
        dues = _job_units(s, jobs) + _study_units(s, studies, now, grace)
        dues += [_Due(unit, since) for unit, since in due_units(s, runs)]
        rows = task_rows(s, [d.unit.key for d in dues])
        lost: dict[str, list[tuple[Unit, str]]] = defaultdict(list)
        for due in dues:
            why = _why_lost(rows.get(due.unit.key), due, census, now, timeout)
            if why is not None:
                lost[due.unit.owner_id].append((due.unit, why))
        stalled = {j.id: j.stalled_since for j in jobs} | {t.id: t.stalled_since for t in studies}
        stalled |= {r.id: r.stalled_since for r in runs}
    for owner_id, units in lost.items():
        kind = units[0][0].kind
        model: type[Job] | type[Study] | type[Run] = (
            Study if kind == "study" else Run if kind in RUN_KINDS else Job
        )
        noun = {Study: "study", Run: "run", Job: "job"}[model]
        since = stalled.get(owner_id)
        if since is not None and now - since >= stall:
            what, why = units[0][0].describe(), units[0][1]
            message = (
                f"no progress for {int((now - since).total_seconds())} s: {what} was lost "
                f"again ({why}) after being dispatched anew; giving up (stall_timeout "
                f"{settings.stall_timeout} s)"
            )
            {Study: fail_study, Run: fail_run, Job: fail_job}[model](url, owner_id, message)
            log.warning("%s %s failed: %s", noun, owner_id, message)
            report.failed.append(owner_id)
            continue
        try:
            dispatcher.submit([u for u, _ in units])
        except Exception as exc:  # the broker or database failed meanwhile: next sweep
            log.warning("recovery of %s deferred: %s", owner_id, type(exc).__name__)
            continue
        with session_scope(url) as s:
            s.execute(
                update(model)
                .where(model.id == owner_id)
                .values(
                    stalled_since=func.coalesce(model.stalled_since, now),
                    recoveries=model.recoveries + len(units),
                )
            )
        for unit, why in units:
            report.redispatched[unit.key] = why
        log.warning(
            "recovered %d unit(s) of %s: %s",
            len(units),
            owner_id,
            ", ".join(f"{u.describe()} ({why})" for u, why in units[:5]),
        )
    _forget_finished(url)
    return report


def _forget_finished(url: str) -> None:
    """Drop the rows of finished jobs', studies' and runs' units (nothing needs them again)."""
    with session_scope(url) as s:
        done_jobs = select(Job.id).where(Job.status.in_(FINISHED))
        done_studies = select(Study.id).where(Study.status.in_(FINISHED))
        done_runs = select(Run.id).where(Run.status.in_(FINISHED))
        s.execute(delete(Task).where(Task.job_id.in_(done_jobs)))
        s.execute(delete(Task).where(Task.study_id.in_(done_studies)))
        s.execute(delete(Task).where(Task.run_id.in_(done_runs)))


def claim_lease(url: str, holder: str, ttl: float, now: datetime | None = None) -> bool:
    """Take (or keep) the sweep lease for ``ttl`` seconds; False while another holds it."""
    now = now or utcnow()
    with session_scope(url) as s:
        insert = insert_for(s)
        s.execute(
            insert(Task)
            .values(key=LEASE_KEY, task_id=holder, dispatched_at=now, heartbeat_at=None)
            .on_conflict_do_nothing(index_elements=[Task.key])
        )
        expired = now - timedelta(seconds=ttl)
        claim = (
            update(Task)
            .where(
                Task.key == LEASE_KEY,
                (Task.task_id == holder)
                | Task.heartbeat_at.is_(None)
                | (Task.heartbeat_at < expired),
            )
            .values(task_id=holder, heartbeat_at=now)
        )
        return changed(s, claim) == 1


def holder_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


class Sweeper:
    """Sweeps at once, then every ``settings.sweep_interval`` seconds, in a daemon thread.

    ``lease``: sweep only while this process holds the database's sweep lease (Celery mode,
    where the API process and every worker run a sweeper). The embedded mode has one process
    per database and sweeps without it, also at start-up, when it resumes what the previous
    process left unfinished."""

    def __init__(self, dispatcher: Dispatcher, settings: Settings, lease: bool = True):
        self.dispatcher, self.settings = dispatcher, settings
        self.holder = holder_name()
        self.lease = lease
        self._periodic = Periodic("pidpole-sweeper", settings.sweep_interval, self.sweep_once, True)

    def sweep_once(self) -> SweepReport | None:
        """Sweep if this process may (see ``lease``); never raises."""
        try:
            ttl = 2 * self.settings.sweep_interval + 5
            if self.lease and not claim_lease(self.dispatcher.url, self.holder, ttl):
                return None
            return sweep(self.dispatcher, self.settings)
        except Exception as exc:  # a database fault: the next sweep tries again
            log.warning("recovery sweep failed: %s: %s", type(exc).__name__, str(exc)[:200])
            return None

    def start(self) -> Sweeper:
        self._periodic.start()
        return self

    def stop(self) -> None:
        self._periodic.stop()
