"""The recovery sweep: work lost to a broker restart, a database outage, a dead worker or a
transient fault is dispatched again, and the result is the library's, bit for bit; work that
keeps getting lost fails the job with the reason (issue 13)."""

from __future__ import annotations

import time
from datetime import timedelta
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.exc import OperationalError

from pidpole.api.main import create_app
from pidpole.services.db import session_scope
from pidpole.services.dispatch import Census
from pidpole.services.models import Job, Task, utcnow
from pidpole.services.recovery import _Due, _why_lost
from pidpole.services.settings import Settings
from pidpole.services.units import Unit
from pidpole_core import design, test_bench
from pidpole_core.serialize import jsonable

from ..helpers import Worker, private_redis, proxied_database, service_env, wait_finished

G9 = {"plant": {"name": "G9"}, "seed": 3, "preset": "published"}
FAST: dict[str, Any] = dict(sweep_interval=0.5, heartbeat_interval=0.5, heartbeat_timeout=4.0)


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


def library(samples: int) -> dict:
    """The reference: the same design in-process, through the library."""
    return without_timing(jsonable(design(test_bench()["G9"], samples, 3, preset="published")
                                   .to_dict()))  # fmt: skip


def job_row(url: str, job_id: str) -> Job:
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        assert job is not None
        s.expunge(job)
        return job


# --- the decision of one sweep -----------------------------------------------------------


def test_a_unit_is_lost_exactly_when_nothing_holds_it_or_its_holder_stopped_beating():
    now = utcnow()
    timeout = timedelta(seconds=60)
    due = _Due(Unit("shard", "j", 0), since=now - timedelta(hours=1))
    old = now - timedelta(seconds=600)

    def row(dispatched=old, beat=None):
        return Task(key="shard:j:0", task_id="t1", dispatched_at=dispatched, heartbeat_at=beat)

    broker = Census()  # empty: a Redis restarted without persistence
    assert _why_lost(row(), due, broker, now, timeout) == "not in the broker"
    assert _why_lost(row(dispatched=now - timedelta(seconds=5)), due, broker, now, timeout) is None
    assert _why_lost(row(beat=now - timedelta(seconds=5)), due, broker, now, timeout) is None
    assert _why_lost(row(), due, Census(queued=frozenset({"t1"})), now, timeout) is None
    fresh = Census(delivered={"t1": now.timestamp() - 5})
    assert _why_lost(row(), due, fresh, now, timeout) is None
    dead = Census(delivered={"t1": now.timestamp() - 600})  # a killed worker's message
    assert _why_lost(row(), due, dead, now, timeout) == "its worker stopped (no heartbeat)"
    assert _why_lost(row(beat=now - timedelta(seconds=600)), due, dead, now, timeout)
    # never dispatched: lost once the need is older than the grace
    assert _why_lost(None, due, broker, now, timeout) == "never dispatched"
    recent = _Due(due.unit, since=now - timedelta(seconds=1))
    assert _why_lost(None, recent, broker, now, timeout) is None
    # the embedded executor knows everything it runs: a heartbeat of a dead process is no sign
    own = Census(queued=frozenset({"t1"}), complete=True)
    assert _why_lost(row(), due, own, now, timeout) is None
    assert _why_lost(row(beat=now), due, Census(complete=True), now, timeout) is not None
    assert _why_lost(None, recent, Census(complete=True), now, timeout) is not None


# --- the embedded executor ---------------------------------------------------------------


def embedded(url: str, **overrides) -> TestClient:
    settings = Settings(database_url=url, broker_url="", shard_samples=65536, **FAST | overrides)
    return TestClient(create_app(settings, migrate=True))


def test_a_transient_database_fault_in_a_step_is_retried_not_fatal(sqlite_url, monkeypatch):
    import pidpole.services.steps as steps

    real, faults = steps.sample_shard, list[int]()

    def flaky(url, job_id, index, *rest):
        if index == 1 and not faults:
            faults.append(index)
            raise OperationalError("UPDATE shards", {}, ConnectionRefusedError("refused"))
        return real(url, job_id, index, *rest)

    monkeypatch.setattr(steps, "sample_shard", flaky)
    with embedded(sqlite_url) as c:
        jid = c.post("/v1/jobs", json={**G9, "samples": 200_000}).json()["id"]
        job = wait_finished(c, f"/v1/jobs/{jid}", timeout=60)
        assert job["status"] == "succeeded", job
        assert without_timing(c.get(f"/v1/jobs/{jid}/result").json()) == library(200_000)
    assert faults == [1]
    assert job_row(sqlite_url, jid).recoveries >= 1  # the sweep dispatched shard 1 again


def test_a_job_that_keeps_losing_its_work_fails_with_the_reason(sqlite_url, monkeypatch):
    import pidpole.services.steps as steps

    real = steps.sample_shard

    def lost(url, job_id, index, *rest):
        if index == 0:
            raise OperationalError("UPDATE shards", {}, ConnectionRefusedError("refused"))
        return real(url, job_id, index, *rest)

    monkeypatch.setattr(steps, "sample_shard", lost)
    with embedded(sqlite_url, stall_timeout=3.0) as c:
        jid = c.post("/v1/jobs", json={**G9, "samples": 200_000}).json()["id"]
        t0 = time.time()
        job = wait_finished(c, f"/v1/jobs/{jid}", timeout=60)
        assert job["status"] == "failed"
        assert "no progress for" in job["error"] and "shard 0 was lost again" in job["error"]
        assert "stall_timeout" in job["error"]
        assert time.time() - t0 < 30
        # the key's slot is free again: a failed job no longer counts as active
        assert c.get("/v1/jobs", params={"status": "running"}).json()["total"] == 0
    assert job_row(sqlite_url, jid).recoveries >= 2


# --- Celery workers ----------------------------------------------------------------------


def celery_settings(database_url: str, broker_url: str, prefix: str, **extra) -> dict:
    return dict(database_url=database_url, broker_url=broker_url, queue_prefix=prefix,
                shard_samples=131072, **FAST | extra)  # fmt: skip


def wait_progress(client, jid, fraction, timeout=90):
    deadline = time.time() + timeout
    while True:
        job = client.get(f"/v1/jobs/{jid}").json()
        if job["progress"]["done"] >= fraction * job["progress"]["total"]:
            return job
        assert time.time() < deadline, f"no progress: {job}"
        time.sleep(0.05)


def test_redis_restarted_without_persistence_mid_job_loses_no_job(database_url, queue_prefix):
    redis_proc = private_redis()
    settings = celery_settings(database_url, redis_proc.url, queue_prefix)
    worker = Worker(service_env(**settings))
    try:
        with TestClient(create_app(Settings(**settings), migrate=True)) as c:
            worker.start()
            running = c.post("/v1/jobs", json={**G9, "samples": 6_000_000}).json()["id"]
            queued = c.post("/v1/jobs", json={**G9, "samples": 1_000_000}).json()["id"]
            wait_progress(c, running, 0.25)
            redis_proc.kill()  # every queued and delivered message is gone
            at_kill = c.get(f"/v1/jobs/{running}").json()
            assert at_kill["status"] == "running" and at_kill["progress"]["done"] < 46
            time.sleep(1)
            t0 = time.time()
            redis_proc.start()  # back, empty
            done = wait_finished(c, f"/v1/jobs/{running}", timeout=180, interval=0.2)
            recovery_s = time.time() - t0
            other = wait_finished(c, f"/v1/jobs/{queued}", timeout=120, interval=0.2)
            assert done["status"] == other["status"] == "succeeded", (done, other)
            assert without_timing(c.get(f"/v1/jobs/{running}/result").json()) == library(6_000_000)
            assert without_timing(c.get(f"/v1/jobs/{queued}/result").json()) == library(1_000_000)
            assert job_row(database_url, running).recoveries > 0
            print(f"recovered and finished {recovery_s:.1f} s after Redis came back")
    finally:
        worker.stop()
        redis_proc.kill()


def test_a_killed_worker_is_found_by_its_heartbeat_not_the_visibility_timeout(
    database_url, redis_server, queue_prefix
):
    # the default visibility timeout (3600 s): without heartbeats the job would wait an hour
    settings = celery_settings(database_url, redis_server, queue_prefix, visibility_timeout=3600)
    with TestClient(create_app(Settings(**settings), migrate=True)) as c:
        worker = Worker(service_env(**settings)).start()
        jid = c.post("/v1/jobs", json={**G9, "samples": 6_000_000}).json()["id"]
        wait_progress(c, jid, 0.25)
        worker.kill()
        t0 = time.time()
        back = Worker(worker.env).start()
        try:
            job = wait_finished(c, f"/v1/jobs/{jid}", timeout=120, interval=0.2)
        finally:
            back.stop()
        elapsed = time.time() - t0
        assert job["status"] == "succeeded", job
        assert without_timing(c.get(f"/v1/jobs/{jid}/result").json()) == library(6_000_000)
        print(f"a killed worker's shards came back and the job finished in {elapsed:.1f} s")
        assert elapsed < 120


def test_postgresql_refusing_connections_longer_than_the_retries(
    pg_database, redis_server, queue_prefix
):
    proxy, through = proxied_database(pg_database)
    # every process of the service reaches the database through the proxy; retries give up
    # after 2 s, long before the outage ends
    settings = celery_settings(through, redis_server, queue_prefix, outage_tolerance=2.0,
                               retry_backoff_max=1.0)  # fmt: skip
    with TestClient(create_app(Settings(**settings), migrate=True)) as c:
        worker = Worker(service_env(**settings)).start()
        try:
            jid = c.post("/v1/jobs", json={**G9, "samples": 6_000_000}).json()["id"]
            wait_progress(c, jid, 0.25)
            proxy.cut()
            down = c.get(f"/v1/jobs/{jid}")
            assert down.status_code == 503, down.text
            time.sleep(12)  # several give-ups of every in-flight step
            assert "gave up" in worker.log.read_text(errors="replace")
            t0 = time.time()
            proxy.restore()
            job = wait_finished(c, f"/v1/jobs/{jid}", timeout=180, interval=0.2)
            print(f"job finished {time.time() - t0:.1f} s after PostgreSQL came back")
        finally:
            worker.stop()
            proxy.cut()
    assert job["status"] == "succeeded", job
    with TestClient(create_app(Settings(**settings | {"database_url": pg_database}))) as c:
        assert without_timing(c.get(f"/v1/jobs/{jid}/result").json()) == library(6_000_000)
        deadline = time.time() + 20  # a sweep of this process drops the finished job's rows
        while time.time() < deadline:
            with session_scope(pg_database) as s:
                if s.execute(select(Task.key).where(Task.job_id == jid)).first() is None:
                    break
            time.sleep(0.2)
        else:
            raise AssertionError("the finished job's task rows were never dropped")
