"""Admission of one key's waiting jobs together (``submit_job``): the same outcome as one at
a time, in the order they came."""

from __future__ import annotations

import threading
import time

import pytest
from sqlalchemy import func, select
from sqlalchemy.exc import OperationalError

import pidpole.services.submission as submission
from pidpole.services.db import get_sessionmaker, session_scope
from pidpole.services.dispatch import BaseDispatcher
from pidpole.services.errors import InvalidRequest, TooManyActive
from pidpole.services.migrate import upgrade
from pidpole.services.models import Job, Shard, Task
from pidpole.services.schemas import JobIn
from pidpole.services.settings import Settings

BODY = {"plant": {"name": "G5"}, "seed": 7, "preset": "published"}


class Recorder(BaseDispatcher):
    """A dispatcher that records what it is asked to send (nothing runs)."""

    def __init__(self, url: str):
        super().__init__(url)
        self.sent: list[str] = []
        self.forgotten: list[str] = []
        self.lock = threading.Lock()

    def _send(self, unit, task_id):
        with self.lock:
            self.sent.append(task_id)

    def _forget(self, task_ids):
        with self.lock:
            self.forgotten.extend(task_ids)

    def revoke(self, job_id, task_ids):
        pass

    def ready(self):
        return True, "records"

    def census(self):
        return None

    def shutdown(self):
        pass


def _sequential(samples: list[int], max_active: int, budget: int) -> list[str]:
    """The limits as the README states them, one job at a time: an independent model."""
    out, active, running = [], 0, 0
    for n in samples:
        if active >= max_active:
            out.append("too many")
        elif n > budget:
            out.append("invalid")
        elif running + n > budget:
            out.append("too many")
        else:
            out.append("admitted")
            active, running = active + 1, running + n
    return out


def _waiting(settings, owner=None):
    return submission._WAITING[(settings.database_url, owner or "",
                                settings.max_active_jobs_per_key,
                                settings.max_active_samples_per_key)].jobs  # fmt: skip


def _until(condition, what: str) -> None:
    deadline = time.monotonic() + 30
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.001)


def _pile_up(settings, dispatcher, samples, monkeypatch, owner=None, during=None):
    """Submit one job per entry of ``samples`` from threads while the test holds the key's
    admission lock, in that order; release it once all wait. ``during(batch_number)`` runs
    in the admitting thread after each batch's admission. Returns each one's outcome and the
    sizes of the batches ``_admit_jobs`` was given."""
    batches: list[int] = []
    real = submission._admit_jobs

    def recording(session, settings_, owner_, batch):
        batches.append(len(batch))
        try:
            return real(session, settings_, owner_, batch)
        finally:
            if during is not None:
                during(len(batches))

    monkeypatch.setattr(submission, "_admit_jobs", recording)
    outcomes: list[object] = [None] * len(samples)
    threads = []
    with submission._admission(settings.database_url, owner):
        for i in range(len(samples)):  # one at a time: their order in the queue is i
            threads.append(_submitter(settings, dispatcher, samples[i], owner, outcomes, i))
            _until(lambda n=i + 1: len(_waiting(settings, owner)) == n, "not queued")
    for t in threads:
        t.join(60)
        assert not t.is_alive()
    return outcomes, batches


def _submitter(settings, dispatcher, samples, owner, outcomes, i) -> threading.Thread:
    def submit() -> None:
        with get_sessionmaker(settings.database_url)() as session:
            try:
                job_in = JobIn.model_validate({**BODY, "samples": samples})
                outcomes[i] = submission.submit_job(session, settings, owner, dispatcher, job_in)
            except Exception as exc:
                outcomes[i] = exc

    thread = threading.Thread(target=submit)
    thread.start()
    return thread


def test_waiting_jobs_are_admitted_together_as_one_at_a_time(database_url, monkeypatch):
    upgrade(database_url)
    settings = Settings(database_url=database_url, max_active_jobs_per_key=6,
                        max_active_samples_per_key=10_000_000, shard_samples=65536)  # fmt: skip
    dispatcher = Recorder(database_url)
    samples = [4_000_000, 3_000_000, 5_000_000, 11_000_000, 2_000_000, 600_000, 500_000,
               100_000, 100_000, 100_000, 100_000, 100_000]  # fmt: skip
    expected = _sequential(samples, 6, 10_000_000)
    assert {"admitted", "too many", "invalid"} <= set(expected)  # every rule is exercised
    outcomes, batches = _pile_up(settings, dispatcher, samples, monkeypatch)
    assert batches == [len(samples)]  # one transaction for all of them
    names = {Job: "admitted", TooManyActive: "too many", InvalidRequest: "invalid"}
    got = [names.get(type(o), repr(o)) for o in outcomes]
    assert got == expected
    admitted = [o for o in outcomes if isinstance(o, Job)]
    with session_scope(database_url) as s:
        assert sorted(s.scalars(select(Job.id))) == sorted(j.id for j in admitted)
        for job in admitted:
            n = s.scalar(select(func.count()).select_from(Shard).where(Shard.job_id == job.id))
            assert n == job.n_shards == -(-job.samples // 65536)
        tasks = set(s.scalars(select(Task.task_id)))
    assert tasks == set(dispatcher.sent)  # every admitted shard recorded, then sent
    assert len(dispatcher.sent) == sum(j.n_shards for j in admitted)
    assert not tasks & set(dispatcher.forgotten)  # the refused ones' ids forgotten
    refused = sum(-(-n // 65536) for n, e in zip(samples, expected, strict=True) if e != "admitted")
    assert len(dispatcher.forgotten) == refused


def test_a_failed_transaction_fails_every_job_of_the_batch(sqlite_url, monkeypatch):
    # the third is refused at first (the key's budget), but the first two are then not
    # written: one at a time it would have been admitted, so it fails with them
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536,
                        max_active_samples_per_key=300_000)  # fmt: skip
    dispatcher = Recorder(sqlite_url)

    def broken(session, jobs):
        raise OperationalError("INSERT", {}, Exception("disk I/O error"))

    monkeypatch.setattr(submission, "insert_jobs", broken)
    outcomes, batches = _pile_up(settings, dispatcher, [100_000] * 3 + [200_000], monkeypatch)
    assert batches == [4]
    assert all(type(o) is OperationalError and "disk I/O error" in str(o) for o in outcomes)
    assert len({id(o) for o in outcomes}) == 4  # each thread raised an exception of its own
    with session_scope(sqlite_url) as s:
        assert s.scalar(select(func.count()).select_from(Job)) == 0
        assert s.scalar(select(func.count()).select_from(Task)) == 0
    assert dispatcher.sent == [] and len(dispatcher.forgotten) == 3 * 2 + 4  # their shards


def test_a_failed_rollback_admits_nothing_either(sqlite_url, monkeypatch):
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    dispatcher = Recorder(sqlite_url)

    def broken(session, jobs):
        def no_rollback():
            raise OperationalError("ROLLBACK", {}, Exception("connection lost"))

        session.rollback = no_rollback
        raise OperationalError("INSERT", {}, Exception("disk I/O error"))

    monkeypatch.setattr(submission, "insert_jobs", broken)
    outcomes, _ = _pile_up(settings, dispatcher, [100_000] * 3, monkeypatch)
    assert all(isinstance(o, OperationalError) for o in outcomes)
    assert dispatcher.sent == []


def test_a_job_that_comes_during_a_batch_is_in_the_next(sqlite_url, monkeypatch):
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    dispatcher = Recorder(sqlite_url)
    late: list[object] = [None]

    def during(n):
        if n == 1:  # while the first batch is being admitted, one more arrives
            _submitter(settings, dispatcher, 100_000, None, late, 0)
            _until(lambda: len(_waiting(settings)) == 1, "the late one not queued")

    outcomes, batches = _pile_up(settings, dispatcher, [100_000] * 3, monkeypatch, during=during)
    _until(lambda: late[0] is not None, "the late one not admitted")
    assert batches == [3, 1] and all(isinstance(o, Job) for o in [*outcomes, *late])


def test_a_batch_answers_without_waiting_for_the_admission_lock(sqlite_url, monkeypatch):
    # once its batch is admitted a job neither waits for the key's lock (a study taking it
    # next) nor for later batches
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    taken, release = threading.Event(), threading.Event()

    def hold() -> None:
        with submission._admission(sqlite_url, None):
            taken.set()
            release.wait(60)

    def during(n):
        threading.Thread(target=hold).start()  # takes the lock as soon as the batch frees it

    try:
        outcomes, batches = _pile_up(settings, Recorder(sqlite_url), [100_000] * 4, monkeypatch,
                                     during=during)  # fmt: skip
        assert taken.wait(10) and not release.is_set()  # all answered while it was held
    finally:
        release.set()
    assert batches == [4] and all(isinstance(o, Job) for o in outcomes)


def test_each_key_has_its_own_batches(sqlite_url, monkeypatch):
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536, max_active_jobs_per_key=2)
    dispatcher = Recorder(sqlite_url)
    for owner in ("key-a", "key-b"):
        outcomes, batches = _pile_up(settings, dispatcher, [100_000] * 3, monkeypatch, owner)
        names = [type(o).__name__ for o in outcomes]
        assert batches == [3] and names == ["Job", "Job", "TooManyActive"]
        assert all(o.owner == owner for o in outcomes[:2])


@pytest.mark.parametrize("n", [1, 2])
def test_submissions_one_after_another_are_batches_of_one(sqlite_url, n):
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    batches: list[int] = []
    real = submission._admit_jobs

    def recording(session, settings_, owner, batch):
        batches.append(len(batch))
        return real(session, settings_, owner, batch)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(submission, "_admit_jobs", recording)
        for _ in range(n):
            with get_sessionmaker(sqlite_url)() as session:
                job_in = JobIn.model_validate({**BODY, "samples": 1000})
                submission.submit_job(session, settings, None, Recorder(sqlite_url), job_in)
    assert batches == [1] * n and _waiting(settings) == []
