"""Real services for the service tests: PostgreSQL, Redis, Celery worker processes.

* PostgreSQL: a throwaway database per test run on the server at ``PIDPOLE_TEST_PG``
  (default ``postgresql://postgres@127.0.0.1:5432/test``), dropped afterwards.
* Redis: the server at ``PIDPOLE_TEST_REDIS`` (default ``redis://127.0.0.1:6379/13``) with
  queue names private to the run, cleaned afterwards; when none answers, a private
  ``redis-server`` on a free port is started if the binary exists.
* Missing services skip with the reason; with ``CI=true`` they fail instead.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from contextlib import closing
from pathlib import Path

import pytest
from conftest import require
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

PIDPOLE = [sys.executable, "-m", "pidpole_core.cli"]


def free_port() -> int:
    with closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pg_admin_url() -> str:
    return os.environ.get("PIDPOLE_TEST_PG", "postgresql://postgres@127.0.0.1:5432/test")


@pytest.fixture(scope="session")
def pg_url():
    admin = make_url(_pg_admin_url()).set(drivername="postgresql+psycopg")
    try:
        engine = create_engine(admin, isolation_level="AUTOCOMMIT")
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except Exception as exc:  # no server: skip (fail in CI)
        require(False, f"PostgreSQL not reachable at {admin!r}: {type(exc).__name__}")
    name = f"pidpole_test_{uuid.uuid4().hex[:12]}"
    with engine.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    yield admin.set(database=name).render_as_string(hide_password=False)
    from services.db import get_engine

    get_engine.cache_clear()  # close pooled connections before dropping
    with engine.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    engine.dispose()


@pytest.fixture(scope="session")
def redis_server():
    import redis

    url = os.environ.get("PIDPOLE_TEST_REDIS", "redis://127.0.0.1:6379/13")
    proc = None
    try:
        redis.Redis.from_url(url, socket_connect_timeout=1).ping()
    except Exception:
        binary = shutil.which("redis-server")
        require(binary is not None, f"Redis not reachable at {url} and no redis-server binary")
        port = free_port()
        proc = subprocess.Popen(
            [
                binary,
                "--port",
                str(port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            stdout=subprocess.DEVNULL,
        )
        url = f"redis://127.0.0.1:{port}/13"
        for _ in range(50):
            try:
                redis.Redis.from_url(url).ping()
                break
            except Exception:
                time.sleep(0.1)
    yield url
    if proc is not None:
        proc.terminate()
        proc.wait(10)


@pytest.fixture
def queue_prefix(redis_server):
    import redis

    prefix = f"pidpole-test-{uuid.uuid4().hex[:8]}-"
    yield prefix
    client = redis.Redis.from_url(redis_server)
    for key in client.scan_iter(f"{prefix}*"):
        client.delete(key)
    for key in client.scan_iter(f"*{prefix}*"):
        client.delete(key)


def service_env(database_url: str, broker_url: str = "", **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PIDPOLE_")}
    env.update({"PIDPOLE_DATABASE_URL": database_url, "PIDPOLE_BROKER_URL": broker_url})
    env.update({f"PIDPOLE_{k.upper()}": str(v) for k, v in extra.items()})
    return env


#: every worker started by this process: killed at exit if a test forgot to stop one
_STARTED: list[Worker] = []


@atexit.register
def _kill_forgotten_workers() -> None:
    for worker in _STARTED:
        worker.kill()


class Worker:
    """A real ``pidpole worker`` process (its own process group, so SIGKILL takes all)."""

    def __init__(self, env: dict, concurrency: int = 2):
        self.env, self.concurrency = env, concurrency
        self.log = Path(tempfile.mkstemp(prefix="pidpole-worker-", suffix=".log")[1])
        self.proc = None

    def start(self) -> Worker:
        self.proc = subprocess.Popen(
            [*PIDPOLE, "worker", "--concurrency", str(self.concurrency), "--loglevel", "INFO"],
            env=self.env,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        _STARTED.append(self)
        deadline = time.time() + 60
        while time.time() < deadline:
            if "ready." in self.log.read_text(errors="replace"):
                return self
            if self.proc.poll() is not None:
                raise RuntimeError(f"worker exited: {self.log.read_text()[-2000:]}")
            time.sleep(0.2)
        raise RuntimeError(f"worker did not start: {self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'pidpole.db'}"


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    """Each service test runs on SQLite and on a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'pidpole.db'}"
        return
    base = request.getfixturevalue("pg_url")
    # a fresh database per test: the tests must not see each other's jobs
    admin = make_url(base)
    name = f"{admin.database}_{uuid.uuid4().hex[:6]}"
    engine = create_engine(admin, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    url = admin.set(database=name).render_as_string(hide_password=False)
    yield url
    from services.db import get_engine

    get_engine.cache_clear()
    with engine.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    engine.dispose()


def serve_live(app, timeout: float = 20.0):
    """Run ``app`` under uvicorn on a free loopback port in a thread, until /healthz answers.

    Returns ``(server, thread, base_url)``; stop with ``server.should_exit = True`` and
    ``thread.join()``.
    """
    import threading

    import httpx
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            httpx.get(f"{base}/healthz", timeout=1)
            break
        except httpx.HTTPError:
            time.sleep(0.05)
    return server, thread, base


FINISHED_STATUSES = ("succeeded", "failed", "cancelled")


def wait_finished(client, path: str, headers=None, timeout: float = 180, interval: float = 0.1):
    """Poll ``GET path`` (a job or a study) until its status is final; return the document."""
    deadline = time.time() + timeout
    doc = None
    while time.time() < deadline:
        doc = client.get(path, headers=headers).json()
        if doc["status"] in FINISHED_STATUSES:
            return doc
        time.sleep(interval)
    raise AssertionError(f"{path} did not finish: {doc}")
