"""Fixtures of the service tests: real PostgreSQL, Redis and SQLite databases.

* PostgreSQL: a throwaway database per test run on the server at ``PIDPOLE_TEST_PG``
  (default ``postgresql://postgres@127.0.0.1:5432/test``), dropped afterwards; tests that
  take ``database_url`` run on SQLite and on a fresh PostgreSQL database each.
* Redis: the server at ``PIDPOLE_TEST_REDIS`` (default ``redis://127.0.0.1:6379/13``) with
  queue names private to the test, cleaned afterwards; when none answers, a private
  ``redis-server`` on a free port is started if the binary exists.
* Missing services skip with the reason; with ``CI=true`` they fail instead.

Every test in this folder carries the ``service`` marker (``pytest -m "not service"`` runs
the numerical tests alone).
"""

from __future__ import annotations

import contextlib
import os
import uuid
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from tests.helpers import require

from .helpers import RedisProcess

_HERE = Path(__file__).parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if _HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.service)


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
    from pidpole.services.db import dispose_engines

    dispose_engines()  # close pooled connections before dropping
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
        proc = RedisProcess(db=13)
        require(proc.binary is not None, f"Redis not reachable at {url} and no redis-server")
        url = proc.start().url
    yield url
    if proc is not None:
        proc.kill()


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


@pytest.fixture
def sqlite_url(tmp_path):
    return f"sqlite:///{tmp_path / 'pidpole.db'}"


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path):
    """Each service test runs on SQLite and on a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'pidpole.db'}"
        return
    with fresh_database(request.getfixturevalue("pg_url")) as url:
        yield url


@pytest.fixture
def pg_database(pg_url):
    """A fresh PostgreSQL database of its own (for tests that need PostgreSQL only)."""
    with fresh_database(pg_url) as url:
        yield url


@contextlib.contextmanager
def fresh_database(base: str):
    # a fresh database per test: the tests must not see each other's jobs
    admin = make_url(base)
    name = f"{admin.database}_{uuid.uuid4().hex[:6]}"
    engine = create_engine(admin, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield admin.set(database=name).render_as_string(hide_password=False)
    finally:
        from pidpole.services.db import dispose_engines

        dispose_engines()
        with engine.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        engine.dispose()
