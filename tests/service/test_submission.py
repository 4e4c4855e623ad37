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


def _pile_up(settings, dispatcher, samples, monkeypatch):
    """Submit one job per entry of ``samples`` from threads while the test holds the key's
    admission lock, in that order; release it once all wait. Returns each one's outcome
    and the batches ``_admit_jobs`` was given."""
    batches: list[int] = []
    real = submission._admit_jobs

    def recording(session, settings_, owner, batch):
        batches.append(len(batch))
        return real(session, settings_, owner, batch)

    monkeypatch.setattr(submission, "_admit_jobs", recording)
    outcomes: list[object] = [None] * len(samples)

    def submit(i: int) -> None:
        with get_sessionmaker(settings.database_url)() as session:
            try:
                job_in = JobIn.model_validate({**BODY, "samples": samples[i]})
                outcomes[i] = submission.submit_job(session, settings, None, dispatcher, job_in)
            except Exception as exc:
                outcomes[i] = exc

    threads = []
    with submission._admission(None):
        for i in range(len(samples)):  # one at a time: their order in the queue is i
            threads.append(threading.Thread(target=submit, args=(i,)))
            threads[-1].start()
            deadline = time.monotonic() + 30
            while len(submission._WAITING[""]) < i + 1:
                assert time.monotonic() < deadline
                time.sleep(0.001)
    for t in threads:
        t.join(60)
    return outcomes, batches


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
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    dispatcher = Recorder(sqlite_url)

    def broken(session, jobs):
        raise OperationalError("INSERT", {}, Exception("disk I/O error"))

    monkeypatch.setattr(submission, "insert_jobs", broken)
    outcomes, batches = _pile_up(settings, dispatcher, [100_000] * 3, monkeypatch)
    assert batches == [3]
    assert all(isinstance(o, OperationalError) for o in outcomes)
    with session_scope(sqlite_url) as s:
        assert s.scalar(select(func.count()).select_from(Job)) == 0
        assert s.scalar(select(func.count()).select_from(Task)) == 0
    assert dispatcher.sent == [] and len(dispatcher.forgotten) == 3 * 2  # two shards each


@pytest.mark.parametrize("n", [1, 2])
def test_a_lone_submission_is_a_batch_of_one(sqlite_url, monkeypatch, n):
    upgrade(sqlite_url)
    settings = Settings(database_url=sqlite_url, shard_samples=65536)
    outcomes, batches = _pile_up(settings, Recorder(sqlite_url), [100_000] * n, monkeypatch)
    assert batches == [n] and all(isinstance(o, Job) for o in outcomes)
    assert submission._WAITING[""] == []
