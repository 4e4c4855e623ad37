"""One submission path for jobs, studies and runs: limits, insert, commit, dispatch.

Errors are typed (:mod:`pidpole.services.errors`): the API maps them to 422, 429 and 503.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import os
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import bindparam, func, select
from sqlalchemy.orm import Session

from pidpole_core.exceptions import DataError, OptionError
from pidpole_core.fleet import LoopData, fleet_steps

from .db import dialect_insert, sqlite_file
from .dispatch import Dispatcher
from .errors import InvalidRequest, QueueUnavailable, TooManyActive
from .jobs import fail_job, insert_jobs, new_job
from .models import Admission, Job, Run, Study, is_active, utcnow
from .runs import certification_config, create_run, fail_run, first_units
from .schemas import CertificationIn, FleetOptions, JobIn, StudyIn
from .settings import Settings
from .studies import create_study, fail_study
from .units import Unit, add_dispatch_rows

try:
    import fcntl
except ImportError:  # not POSIX: SQLite's own busy wait between processes
    fcntl = None  # type: ignore[assignment]


def _check_samples(samples: int, settings: Settings) -> None:
    if samples > settings.max_samples:
        raise InvalidRequest(
            ("body", "samples"), f"samples must be <= {settings.max_samples} on this service"
        )


_ADMISSIONS: dict[str, threading.Lock] = defaultdict(threading.Lock)
#: seconds an admission waits for another process's before it goes on without (SQLite's
#: own busy wait then decides, as long: the engine's timeout)
LOCK_WAIT = 30.0


@contextlib.contextmanager
def _admission(url: str, owner: str | None) -> Iterator[None]:
    """A key's admissions one at a time: this process's lock of the key and, on a SQLite
    file, the processes' lock of it (``flock`` of a file beside the database). The database's
    lock (:func:`_admit`) makes the limits hold across processes; these make submitters wait
    in turn, at most a few milliseconds late, instead of in SQLite's busy-wait sleeps (which
    gave a 2 s p99 in a burst of 20 in one process, 0.7 s across two ``--workers``)."""
    key = owner or ""
    with _ADMISSIONS[key]:
        fd = _lock_file(url, key)
        try:
            if fd is not None:
                _lock(fd, LOCK_WAIT)  # or, not taken, SQLite's own wait
            yield
        finally:
            if fd is not None:
                os.close(fd)  # which unlocks it too


def _lock_file(url: str, key: str) -> int | None:
    """A new descriptor of ``key``'s lock file beside the SQLite database of ``url``
    (``None`` for other databases or where no such file can be made: then SQLite's own
    wait). Opened for each admission: a file removed meanwhile is made again, and no
    descriptor outlives its admission (in a forked child, say)."""
    database = sqlite_file(url) if fcntl is not None else None
    if database is None:
        return None
    # one file per key (its hash: a key may be anything), as SQLite's -wal and -shm are
    name = f"{database}-admission-{hashlib.sha256(key.encode()).hexdigest()[:16]}"
    try:
        return os.open(name, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    except OSError:
        return None


def _lock(fd: int, wait: float) -> bool:
    """``flock`` ``fd`` within ``wait`` seconds, polling (a blocking ``flock`` cannot time
    out: a stopped holder would hold every other process's submissions for ever); False when
    it could not (busy that long, or a file system without locks), then go on without."""
    deadline, pause = time.monotonic() + wait, 2e-4
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(pause)
            pause = min(2 * pause, 2e-3)  # the lock is held for a transaction: milliseconds
        except OSError:  # no locks on this file system (some network ones)
            return False


@functools.cache
def _admission_statements(
    dialect: str, model: type[Job] | type[Study] | type[Run], keyless: bool
) -> tuple[Any, Any]:
    """The two statements of an admission, built once (a submission spent more of its time
    building SQL than running it): the upsert that takes the key's lock (a row lock on
    PostgreSQL, the write lock on SQLite) and the query of the key's active count and the
    samples it has to go, summed by the database from the index ``ix_jobs_admission`` (a
    key's queued jobs are never loaded), a run's budget (a certification's nominal design, a
    fleet's loops x samples; runs are few) from its JSON with them."""
    values: dict[str, Any] = {"owner": bindparam("owner"), "touched_at": bindparam("now")}
    stmt = dialect_insert(dialect)(Admission).values(values)
    lock = stmt.on_conflict_do_update(
        index_elements=[Admission.owner], set_={"touched_at": stmt.excluded.touched_at}
    )

    def mine(m: Any) -> Any:
        return m.owner.is_(None) if keyless else m.owner == bindparam("owner")

    where = [mine(model), is_active(model.status)]
    if model is Job:
        where.append(Job.study_id.is_(None))  # a study's jobs count as the study
    active = select(func.count()).select_from(model).where(*where).scalar_subquery()
    jobs = (
        select(func.coalesce(func.sum(Job.samples), 0))
        .where(mine(Job), is_active(Job.status))
        .scalar_subquery()
    )
    runs = (
        select(func.coalesce(func.sum(Run.config["budget"].as_integer()), 0))
        .where(mine(Run), is_active(Run.status))
        .scalar_subquery()
    )
    return lock, select(active, jobs, runs)


def _usage(
    session: Session, model: type[Job] | type[Study] | type[Run], owner: str | None
) -> tuple[int, int]:
    """Take the key's admission lock, held until the caller commits (a row lock on
    PostgreSQL, the database's write lock on SQLite), and read what the key has active: the
    number of its ``model`` rows (jobs, studies or runs) and the samples they have to go."""
    lock, counts = _admission_statements(session.get_bind().dialect.name, model, owner is None)
    connection = session.connection()  # Core statements: the ORM's execution path is slower
    connection.execute(lock, {"owner": owner or "", "now": utcnow()})
    active, jobs_running, runs_running = connection.execute(counts, {"owner": owner}).one()
    return int(active), int(jobs_running) + int(runs_running)


def _check(
    model: type[Job] | type[Study] | type[Run],
    usage: tuple[int, int],
    settings: Settings,
    samples: int,
    retry_after: int,
) -> None:
    """Whether the key's limits take a new job, study or run (``model``) of ``samples`` more
    samples, the key having ``usage`` (:func:`_usage`) active."""
    active, running = usage
    noun = {Study: "studies", Run: "runs"}.get(model, "jobs")
    if active >= settings.max_active_jobs_per_key:
        raise TooManyActive(
            f"{active} {noun} are active for this key; wait for one to finish", retry_after
        )
    budget = settings.max_active_samples_per_key
    if samples > budget:
        raise InvalidRequest(
            ("body", "samples"),
            f"{samples} samples in all is more than a key may have active on this service "
            f"({budget})",
        )
    if running + samples > budget:
        raise TooManyActive(
            f"this key's active jobs have {running} samples to go and {samples} more would "
            f"exceed its budget of {budget}; wait for one to finish",
            retry_after,
        )


def _admit(
    session: Session,
    model: type[Job] | type[Study] | type[Run],
    owner: str | None,
    settings: Settings,
    samples: int,
    retry_after: int,
) -> None:
    """Check the key's limits for ``samples`` more samples of a new job, study or run
    (``model``), holding the key's admission lock until the caller commits: concurrent
    submissions of one key are admitted one at a time, so the limits hold exactly."""
    _check(model, _usage(session, model, owner), settings, samples, retry_after)


def _shard_units(jobs: Sequence[Job]) -> list[Unit]:
    # a job's shards are numbered 0 .. n_shards - 1 (:func:`~.jobs.new_job`)
    return [Unit("shard", job.id, i) for job in jobs for i in range(job.n_shards)]


def _prepare(session: Session, dispatcher: Dispatcher, jobs: Sequence[Job]) -> dict[Unit, str]:
    """Task ids for the jobs' shards, stored in the submission's own transaction (one write
    transaction per submission: a burst of them waits less for SQLite's lock)."""
    ids = dispatcher.prepare(_shard_units(jobs))
    add_dispatch_rows(session, ids)
    return ids


def _dispatch(
    dispatcher: Dispatcher,
    ids: dict[Unit, str],
    fail: Callable[[str], None],
    what: str,
    record: dict[str, str],
) -> None:
    """Queue the committed shards. When the broker refuses, record the failure through
    ``fail`` (tasks already published find their job failed and do nothing) and raise
    :class:`QueueUnavailable`."""
    try:
        dispatcher.send(ids)
    except Exception as exc:  # broker down: say so, keep the record, run nothing
        fail(f"broker unavailable at submission, nothing ran: {type(exc).__name__}")
        raise QueueUnavailable(
            f"the job queue is unavailable; the {what} was not queued, submit again", record
        ) from None


@dataclass(eq=False)
class _Pending:
    """A job waiting for its key's admission: made (not written), its task ids chosen; its
    outcome (``done``; ``error`` when refused or not written) set by whoever admits it."""

    job: Job
    shards: list[dict[str, Any]]
    ids: dict[Unit, str]
    done: bool = False
    error: BaseException | None = None


@dataclass(eq=False)
class _Waiting:
    """One key's jobs waiting for admission (in the order they came) and whether one of
    their threads is admitting a batch; ``changed`` guards both and wakes the waiting."""

    jobs: list[_Pending] = field(default_factory=list)
    busy: bool = False
    changed: threading.Condition = field(default_factory=threading.Condition)


#: per database, key and limits (a batch is admitted by one session against one set of
#: limits), the jobs waiting
_WAITING: dict[tuple[str, str, int, int], _Waiting] = defaultdict(_Waiting)


def _own(exc: BaseException) -> BaseException:
    """A copy of the batch's failure for one more thread to raise (one exception raised in
    many threads would gather all their tracebacks)."""
    if not isinstance(exc, Exception):  # an interrupt stays with the thread it interrupted
        return RuntimeError(f"the admission was interrupted ({type(exc).__name__})")
    try:
        return copy.copy(exc)
    except Exception:
        return RuntimeError(f"the admission failed: {type(exc).__name__}: {exc}"[:500])


def _admit_jobs(
    session: Session, settings: Settings, owner: str | None, batch: list[_Pending]
) -> None:
    """Admit ``batch``, a key's waiting jobs, in one transaction: each checked in turn
    against the key's usage plus the jobs admitted before it (as many submissions one after
    another would be), the admitted ones written and committed together. Sets each job's
    ``error``: its refusal, or, when the transaction did not commit, the failure for all
    (a job refused because of jobs that were then not written would have been admitted),
    which is then raised."""
    committed = False
    try:
        active, running = _usage(session, Job, owner)
        admitted: list[_Pending] = []
        for p in batch:
            samples = int(p.job.samples or 0)
            try:
                _check(Job, (active, running), settings, samples, retry_after=10)
            except (TooManyActive, InvalidRequest) as exc:
                p.error = exc
                continue
            active, running = active + 1, running + samples
            admitted.append(p)
        insert_jobs(session, [(p.job, p.shards) for p in admitted])
        add_dispatch_rows(session, {u: t for p in admitted for u, t in p.ids.items()})
        session.commit()  # the jobs exist before any task can look for them
        committed = True
    except BaseException as exc:  # the admitting thread raises it, the others a copy each
        for p in batch:  # before the rollback, which can fail too
            p.error = _own(exc)
        raise
    finally:
        if not committed:
            try:
                session.rollback()  # and the key's lock is free again
            except Exception:  # the connection is gone: its transaction is too
                pass


def submit_job(
    session: Session, settings: Settings, owner: str | None, dispatcher: Dispatcher, job_in: JobIn
) -> Job:
    """Validate against the service's limits, store the job with its shards, queue them.

    The jobs of one key that wait to be admitted are admitted together: a job that finds no
    batch in progress takes the key's admission lock and admits every job waiting by then, in
    the order they came, in one transaction (:func:`_admit_jobs`); the others wait for their
    outcome (a burst of one key's submissions commits a few times, not once per job). The
    limits hold exactly as if they came one at a time."""
    _check_samples(job_in.samples, settings)
    job, shards = new_job(job_in, owner, settings.shard_samples)  # before the lock: no I/O
    ids = dispatcher.prepare(_shard_units([job]))
    pending = _Pending(job, shards, ids)
    key = (settings.database_url, owner or "", settings.max_active_jobs_per_key,
           settings.max_active_samples_per_key)  # fmt: skip
    waiting = _WAITING[key]
    batch: list[_Pending] = []
    try:
        with waiting.changed:
            waiting.jobs.append(pending)
            while waiting.busy and not pending.done:
                waiting.changed.wait()
            lead = not pending.done
            if lead:
                waiting.busy = True
        if lead:  # this thread admits every job waiting now, its own among them
            try:
                with _admission(settings.database_url, owner):
                    with waiting.changed:
                        batch, waiting.jobs = waiting.jobs, []
                    _admit_jobs(session, settings, owner, batch)
            finally:
                with waiting.changed:
                    waiting.busy = False
                    for p in batch:
                        p.done = True
                    if pending in waiting.jobs:  # interrupted before its batch was taken
                        waiting.jobs.remove(pending)
                    waiting.changed.notify_all()
    except BaseException:
        dispatcher.forget(ids)
        raise
    if pending.error is not None:
        dispatcher.forget(ids)
        raise pending.error
    url = settings.database_url
    _dispatch(
        dispatcher,
        ids,
        lambda why: fail_job(url, job.id, why),
        "job",
        {"job_id": job.id},
    )
    return job  # as committed (queued): a status read gives what happened since


def submit_study(
    session: Session,
    settings: Settings,
    owner: str | None,
    dispatcher: Dispatcher,
    study_in: StudyIn,
) -> Study:
    """Store the study and one design job per plant, queue the jobs' shards."""
    _check_samples(study_in.samples, settings)
    if len(study_in.plants) > settings.max_study_plants:
        raise InvalidRequest(
            ("body", "plants"),
            f"at most {settings.max_study_plants} plants per study on this service",
        )
    samples = study_in.samples * len(study_in.named_plants())
    ids: dict[Unit, str] = {}
    with _admission(settings.database_url, owner):
        try:
            _admit(session, Study, owner, settings, samples, retry_after=30)
            study, jobs = create_study(session, study_in, owner, settings.shard_samples)
            ids = _prepare(session, dispatcher, jobs)
            session.commit()  # the study and its jobs exist before any task looks for them
        except Exception:
            session.rollback()
            dispatcher.forget(ids)
            raise
    url = settings.database_url

    def fail(why: str) -> None:  # the study and every one of its jobs
        fail_study(url, study.id, why)
        for job in jobs:
            fail_job(url, job.id, why)

    _dispatch(dispatcher, ids, fail, "study", {"study_id": study.id})
    session.refresh(study)
    return study


def _submit_run(
    session: Session,
    settings: Settings,
    owner: str | None,
    dispatcher: Dispatcher,
    kind: str,
    request: dict[str, Any],
    config: dict[str, Any],
    retry_after: int,
    first: list[Any] | None = None,
) -> Run:
    """Admit a run of ``kind`` against the key's limits (``config["budget"]`` samples), store
    it with its first batch, commit, queue the batch's units."""
    ids: dict[Unit, str] = {}
    with _admission(settings.database_url, owner):
        try:
            _admit(session, Run, owner, settings, config["budget"], retry_after=retry_after)
            run = create_run(session, kind, request, config, owner, first=first)
            ids = dispatcher.prepare(first_units(run))
            add_dispatch_rows(session, ids)
            session.commit()
        except Exception:
            session.rollback()
            dispatcher.forget(ids)
            raise
    url = settings.database_url
    fail = lambda why: fail_run(url, run.id, why)  # noqa: E731
    _dispatch(dispatcher, ids, fail, kind, {f"{kind}_id": run.id})
    session.refresh(run)
    return run


def submit_certification(
    session: Session,
    settings: Settings,
    owner: str | None,
    dispatcher: Dispatcher,
    cert_in: CertificationIn,
) -> Run:
    """Store the certification with its first batch (the nominal design), queue it."""
    _check_samples(cert_in.samples, settings)
    config = certification_config(cert_in)
    request = cert_in.model_dump(mode="json")
    return _submit_run(
        session, settings, owner, dispatcher, "certification", request, config, retry_after=10
    )


def submit_fleet(
    session: Session,
    settings: Settings,
    owner: str | None,
    dispatcher: Dispatcher,
    loops: list[LoopData],
    options: FleetOptions,
    current: dict[str, list[float]] | None,
    request: dict[str, Any],
) -> Run:
    """Store the fleet with its pieces (batches of loops, with their data), queue them."""
    _check_samples(options.samples, settings)
    if len(loops) > settings.max_fleet_loops:
        raise InvalidRequest(
            ("body", "loops"), f"at most {settings.max_fleet_loops} loops per fleet on this service"
        )
    try:
        steps = fleet_steps(loops, options.options(), current=current, batch=options.batch)
        first = next(steps)
    except OptionError as exc:
        raise InvalidRequest(("body", exc.option), str(exc)) from None
    except DataError as exc:
        raise InvalidRequest(("body", exc.column), exc.problem) from None
    except ValueError as exc:
        raise InvalidRequest(("body", "loops"), str(exc)) from None
    config = {
        "options": first[0][1]["options"],
        "pieces": len(first),
        "loops": len(loops),
        "budget": options.samples * len(loops),
    }
    return _submit_run(
        session, settings, owner, dispatcher, "fleet", request, config, retry_after=30, first=first
    )
