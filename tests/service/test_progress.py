"""A job's progress (``steps.record_progress``): the count of its done shards, never lowered."""

from __future__ import annotations

from sqlalchemy import update

from pidpole.services.db import session_scope
from pidpole.services.jobs import create_job
from pidpole.services.migrate import upgrade
from pidpole.services.models import Job, Shard
from pidpole.services.schemas import JobIn
from pidpole.services.steps import record_progress

BODY = {"plant": {"name": "G5"}, "samples": 4 * 65536, "seed": 7, "preset": "published"}


def _job(url: str) -> str:
    with session_scope(url) as s:
        return create_job(s, JobIn.model_validate(BODY), None, 65536).id


def _finish(url: str, job_id: str, indices: list[int]) -> None:
    with session_scope(url) as s:
        s.execute(update(Shard).where(Shard.job_id == job_id, Shard.index.in_(indices))
                  .values(status="done"))  # fmt: skip


def _state(url: str, job_id: str) -> tuple[int, str]:
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        assert job is not None
        return job.shards_done, job.status


def test_progress_counts_the_done_shards_and_the_last_claims_the_reduction(database_url):
    upgrade(database_url)
    job_id = _job(database_url)
    _finish(database_url, job_id, [0, 2])
    with session_scope(database_url) as s:
        assert not record_progress(s, job_id)
    assert _state(database_url, job_id) == (2, "queued")
    _finish(database_url, job_id, [1, 3])
    with session_scope(database_url) as s:
        assert record_progress(s, job_id)  # all four: this call moved it to reducing
    with session_scope(database_url) as s:
        assert not record_progress(s, job_id)  # once
    assert _state(database_url, job_id) == (4, "reducing")


def test_a_late_writer_with_an_older_count_does_not_lower_the_progress(database_url):
    # the CI failure this guards: a worker whose count (3) was taken before another shard
    # finished wrote it after the worker that counted 4; a count from an older snapshot is
    # what PostgreSQL's READ COMMITTED can still give the UPDATE's subquery
    upgrade(database_url)
    job_id = _job(database_url)
    _finish(database_url, job_id, [0, 1, 2])
    with session_scope(database_url) as s:
        s.execute(update(Job).where(Job.id == job_id).values(shards_done=4))  # the newer one
        assert not record_progress(s, job_id)
    assert _state(database_url, job_id)[0] == 4
