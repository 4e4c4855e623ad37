"""The service with real Celery worker processes on a real Redis broker."""

import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from pidpole.api.main import create_app
from pidpole.services.db import session_scope
from pidpole.services.models import Shard
from pidpole.services.settings import Settings
from pidpole_core import design, test_bench
from pidpole_core.serialize import jsonable

from ..helpers import Worker, service_env, wait_finished

JOB = {"plant": {"name": "G9"}, "samples": 1_000_000, "seed": 3, "preset": "published"}


def without_timing(doc):
    return {k: v for k, v in doc.items() if k != "timing"}


def wait(client, job_id, timeout=180):
    return wait_finished(client, f"/v1/jobs/{job_id}", timeout=timeout, interval=0.2)


@pytest.fixture
def celery_service(database_url, redis_server, queue_prefix):
    settings = dict(
        database_url=database_url,
        broker_url=redis_server,
        queue_prefix=queue_prefix,
        shard_samples=131072,
        visibility_timeout=5,
    )
    client = TestClient(create_app(Settings(**settings), migrate=True))
    with client:
        worker = Worker(service_env(**settings)).start()
        try:
            yield client, worker, settings
        finally:
            worker.stop()


def test_celery_result_is_identical_to_the_library_and_embedded(celery_service, tmp_path):
    client, _worker, _settings = celery_service
    r = client.post("/v1/jobs", json=JOB)
    assert r.status_code == 202 and r.json()["progress"]["total"] == 8  # several shards
    job = wait(client, r.json()["id"])
    assert job["status"] == "succeeded", job
    celery = client.get(f"/v1/jobs/{job['id']}/result").json()
    lib = jsonable(design(test_bench()["G9"], 1_000_000, 3, preset="published").to_dict())
    assert without_timing(celery) == without_timing(lib)
    embedded_settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'e.db'}", broker_url="", shard_samples=262144
    )
    with TestClient(create_app(embedded_settings, migrate=True)) as c:
        jid = c.post("/v1/jobs", json=JOB).json()["id"]
        wait(c, jid)
        embedded = c.get(f"/v1/jobs/{jid}/result").json()
    assert without_timing(embedded) == without_timing(celery)
    ready = client.get("/readyz").json()
    assert ready["status"] == "ready" and ready["mode"] == "celery"


def test_sigkill_of_a_worker_mid_job_loses_and_duplicates_nothing(celery_service):
    client, worker, settings = celery_service
    body = {**JOB, "samples": 6_000_000}
    jid = client.post("/v1/jobs", json=body).json()["id"]
    total = client.get(f"/v1/jobs/{jid}").json()["progress"]["total"]
    deadline = time.time() + 60
    while client.get(f"/v1/jobs/{jid}").json()["progress"]["done"] < total // 4:
        assert time.time() < deadline, "no progress"
        time.sleep(0.05)
    worker.kill()  # SIGKILL the whole worker (main process and children)
    # the worst moment: it died holding kombu's restore lock (its scan runs every 2 s here)
    import redis

    from pidpole.workers.celery_app import transport_options

    options = transport_options(Settings(**settings))
    held = redis.Redis.from_url(settings["broker_url"]).lock(
        options["unacked_mutex_key"], timeout=options["unacked_mutex_expire"]
    )
    assert held.acquire(blocking=False)  # never released, as by the dead worker
    killed_at = client.get(f"/v1/jobs/{jid}").json()
    assert killed_at["status"] in ("running", "queued")
    assert killed_at["progress"]["done"] < total
    back = Worker(worker.env).start()  # a worker comes back; unacknowledged tasks redelivered
    try:
        job = wait(client, jid, timeout=240)
    finally:
        back.stop()
    assert job["status"] == "succeeded", job
    result = client.get(f"/v1/jobs/{jid}/result").json()
    lib = design(test_bench()["G9"], 6_000_000, 3, preset="published")
    assert without_timing(result) == without_timing(jsonable(lib.to_dict()))
    with session_scope(settings["database_url"]) as s:
        rows = s.execute(
            select(func.count()).select_from(Shard).where(Shard.job_id == jid)
        ).scalar_one()
        done = s.execute(
            select(func.count())
            .select_from(Shard)
            .where(Shard.job_id == jid, Shard.status == "done")
        ).scalar_one()
    assert rows == done == total
    points = client.get(f"/v1/jobs/{jid}/points", params={"limit": 1}).json()
    assert points["total"] == lib.counts["real", lib.selected["real"]]  # no duplicate points


def test_broker_down_at_submit_is_a_clear_503_and_nothing_is_lost(sqlite_url):
    settings = Settings(
        database_url=sqlite_url, broker_url="redis://127.0.0.1:1/0", shard_samples=131072
    )
    with TestClient(create_app(settings, migrate=True)) as c:
        t0 = time.time()
        r = c.post("/v1/jobs", json=JOB)
        assert time.time() - t0 < 20
        assert r.status_code == 503 and "Retry-After" in r.headers
        body = r.json()
        assert "not queued" in body["detail"]
        job = c.get(f"/v1/jobs/{body['job_id']}").json()
        assert job["status"] == "failed" and "broker unavailable" in job["error"]
        ready = c.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"]["broker"] != "ok"


def test_broker_down_at_a_study_submit_fails_the_study_and_its_jobs(sqlite_url):
    settings = Settings(database_url=sqlite_url, broker_url="redis://127.0.0.1:1/0")
    with TestClient(create_app(settings, migrate=True)) as c:
        r = c.post("/v1/studies", json={"plants": [{"name": "G2"}, {"name": "G5"}]})
        assert r.status_code == 503 and "Retry-After" in r.headers
        body = r.json()
        assert "study was not queued" in body["detail"]
        study = c.get(f"/v1/studies/{body['study_id']}").json()
        assert study["status"] == "failed" and "broker unavailable" in study["error"]
        for job_id in study["jobs"].values():
            job = c.get(f"/v1/jobs/{job_id}").json()
            assert job["status"] == "failed" and "broker unavailable" in job["error"]


def test_a_worker_that_dies_on_its_own_is_started_again(tmp_path, capsys):
    # kombu can end a worker with an "unrecoverable error" when Redis drops the connection
    # while it restores messages; `pidpole worker` starts it again
    import sys

    from pidpole.workers.cli import supervise

    marker = tmp_path / "ran"
    script = (
        "import pathlib, sys\n"
        f"p = pathlib.Path({str(marker)!r})\n"
        "first = not p.exists()\n"
        "p.write_text('x')\n"
        "sys.exit(3 if first else 0)\n"
    )
    assert supervise([sys.executable, "-c", script], pause=0.01) == 0
    assert "exited with status 3; starting it again" in capsys.readouterr().err


def test_worker_processes_run_blas_on_one_thread(monkeypatch):
    # the pool's processes are the parallelism: a worker's children get one BLAS thread each
    import os

    import pidpole.workers.cli as cli
    from pidpole.services.settings import get_settings
    from pidpole_core.cli import main

    names = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    before = {k: os.environ.pop(k, None) for k in names}
    seen: dict[str, str | None] = {}
    commands: list[list[str]] = []

    def fake_supervise(command, pause=1.0):
        seen.update({k: os.environ.get(k) for k in names})
        commands.append(command)
        return 0

    monkeypatch.setenv("PIDPOLE_BROKER_URL", "redis://127.0.0.1:6379/13")
    monkeypatch.setattr(cli, "supervise", fake_supervise)
    get_settings.cache_clear()
    try:
        assert main(["worker", "--concurrency", "1"]) == 0
    finally:
        get_settings.cache_clear()
        for k, v in before.items():
            os.environ.pop(k, None)
            if v is not None:
                os.environ[k] = v
    assert all(seen[k] == "1" for k in names)
    assert "--concurrency=1" in commands[0]


def test_a_published_unit_is_the_message_celery_writes(redis_server, queue_prefix, sqlite_url):
    # the reference is Celery's own: the arguments' saferepr (what send_task writes without
    # the argsrepr the dispatcher gives it) and the body's arguments as the worker reads them
    import base64
    import json

    import redis
    from celery.utils.saferepr import saferepr

    from pidpole.services.units import Unit
    from pidpole.workers.dispatch import RUN_UNIT_TASK, CeleryDispatcher

    settings = Settings(database_url=sqlite_url, broker_url=redis_server, queue_prefix=queue_prefix)
    dispatcher = CeleryDispatcher(settings)
    unit = Unit("shard", "0123456789abcdef", 3)
    dispatcher._send(unit, "task-1")
    raw = redis.Redis.from_url(redis_server).rpop(settings.sampling_queue)
    assert isinstance(raw, bytes)
    message = json.loads(raw)
    headers = message["headers"]
    assert headers["task"] == RUN_UNIT_TASK and headers["id"] == "task-1"
    assert headers["argsrepr"] == saferepr(("shard", "0123456789abcdef", 3))
    assert headers["kwargsrepr"] == saferepr({})
    args, kwargs, _ = json.loads(base64.b64decode(message["body"]))
    assert args == ["shard", "0123456789abcdef", 3] and kwargs == {}


def test_a_batch_is_published_as_celery_publishes_each_unit(redis_server, queue_prefix, sqlite_url):
    # the dispatcher publishes a batch on one producer and declares a queue once; the
    # reference is Celery's own send_task for each unit alone (a producer of its own, the
    # queue declared; the arguments' repr given, as the first test checks it): the same
    # queues, in order, and the same messages but for the ids
    import json

    import redis

    from pidpole.services.units import Unit
    from pidpole.workers.celery_app import make_celery
    from pidpole.workers.dispatch import RUN_UNIT_TASK, CeleryDispatcher

    settings = Settings(database_url=sqlite_url, broker_url=redis_server, queue_prefix=queue_prefix)
    dispatcher = CeleryDispatcher(settings)
    units = [Unit("shard", "a" * 16, 0), Unit("reduce", "a" * 16), Unit("shard", "b" * 16, 1),
             Unit("summary", "b" * 16, 2), Unit("study", "c" * 16)]  # fmt: skip
    client = redis.Redis.from_url(redis_server)
    for round_ in range(2):  # the second after the queues were declared, and their bindings
        dispatcher.send({u: f"ours-{round_}-{i}" for i, u in enumerate(units)})
        for key in client.scan_iter(f"_kombu.binding*{queue_prefix}*"):  # lost (a restart)
            client.delete(key)
    assert dispatcher._declared == {settings.sampling_queue, settings.reduce_queue}
    reference = make_celery(settings)
    for i, u in enumerate(units):
        queue = dispatcher.queue_of(u)
        args = (u.kind, u.owner_id, u.index)
        reference.send_task(RUN_UNIT_TASK, args=args, queue=queue, routing_key=queue,
                            task_id=f"ref-{i}", argsrepr=repr(args), kwargsrepr="{}")  # fmt: skip

    def drained(queue: str) -> list[dict]:
        out = []
        while (raw := client.rpop(queue)) is not None:  # kombu LPUSHes: oldest on the right
            assert isinstance(raw, bytes)
            message = json.loads(raw)
            for key in ("id", "root_id"):
                message["headers"].pop(key)
            for key in ("correlation_id", "delivery_tag", "reply_to"):  # reply_to: the app's
                message["properties"].pop(key)
            if message["properties"].get("delivery_info"):
                message["properties"]["delivery_info"].pop("delivery_tag", None)
            out.append(message)
        return out

    for queue in (settings.sampling_queue, settings.reduce_queue):
        messages = drained(queue)
        ours, theirs = messages[: 2 * len(messages) // 3], messages[2 * len(messages) // 3 :]
        n = len([u for u in units if dispatcher.queue_of(u) == queue])
        assert len(theirs) == n and ours == theirs + theirs


def test_a_worker_stuck_after_an_unrecoverable_error_is_ended():
    # Celery's warm shutdown after an "Unrecoverable error" can wait forever on the broker
    # (seen in CI after a Redis restart): the main process ends itself, its pool processes
    # killed, with status 1 (which pidpole worker restarts), here with a pool process that
    # would sleep for a minute and a shutdown that never comes
    import logging
    import subprocess
    import sys

    from celery.signals import worker_init

    from pidpole.workers.celery_app import _EndAfterUnrecoverable

    logger = logging.getLogger("celery.worker")
    before = list(logger.handlers)
    worker_init.send(sender=None)  # what a worker's main process does before it starts
    try:
        assert any(isinstance(h, _EndAfterUnrecoverable) for h in logger.handlers)
    finally:
        logger.handlers[:] = before
    code = (
        "import logging, time, billiard\n"
        "from pidpole.workers.celery_app import _EndAfterUnrecoverable\n"
        "child = billiard.Process(target=time.sleep, args=(60,)); child.start()\n"
        "print(child.pid, flush=True)\n"
        "logger = logging.getLogger('celery.worker')\n"
        "logger.addHandler(_EndAfterUnrecoverable(1.0))\n"
        "logger.critical('Unrecoverable error: %r', AttributeError('hostname'))\n"
        "time.sleep(60)\n"
    )
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=50)  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert time.time() - t0 < 30
    child = int(proc.stdout.split()[0])
    deadline = time.time() + 10
    while time.time() < deadline:  # killed (a zombie of init at most)
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().split()[2] == "Z":
                    break
        except FileNotFoundError:
            break
        time.sleep(0.05)
    else:
        raise AssertionError(f"the pool process {child} outlived its worker")
