"""The database layer: SQLite's WAL checkpoints off the commits' path (``Checkpointer``)."""

from __future__ import annotations

import os
import time

import pytest
from sqlalchemy import text

from pidpole.services.db import BACKSTOP_PAGES, Checkpointer, get_engine


def _write_pages(url: str, commits: int, rows: int = 40) -> None:
    # ~1 page of 4 KiB per row: `commits` x `rows` pages into the WAL, one commit at a time
    with get_engine(url).begin() as c:
        c.execute(text("CREATE TABLE IF NOT EXISTS filler (x BLOB)"))
    for _ in range(commits):
        with get_engine(url).begin() as c:
            c.execute(text("INSERT INTO filler VALUES (randomblob(3900))"), [{}] * rows)


def _sizes(url: str) -> tuple[int, int]:
    path = url.removeprefix("sqlite:///")
    return os.path.getsize(path), os.path.getsize(path + "-wal")


def test_without_a_checkpointer_sqlite_checkpoints_in_the_commit(sqlite_url):
    # the reference behaviour (SQLite's default, 1000 pages): the database file grows during
    # the commits (a commit past 1000 pages in the WAL copies them), the WAL stays near that
    _write_pages(sqlite_url, 40)  # ~1600 pages
    with get_engine(sqlite_url).connect() as c:
        assert c.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == 1000
    database, wal = _sizes(sqlite_url)
    assert database > 800 * 4096 and wal < 1200 * 4096


def test_with_a_checkpointer_the_commits_leave_the_wal_to_its_thread(sqlite_url):
    checkpointer = Checkpointer(sqlite_url, interval=3600)  # its thread does not run here
    checkpointer.start()
    try:
        with get_engine(sqlite_url).connect() as c:
            assert c.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == BACKSTOP_PAGES
        _write_pages(sqlite_url, 40)
        database, wal = _sizes(sqlite_url)
        assert database < 100 * 4096 and wal > 1500 * 4096  # no commit copied the pages
        busy, frames, done = checkpointer.checkpoint()  # what the thread does
        assert busy == 0 and frames == done > 1500
        assert _sizes(sqlite_url)[0] > 1500 * 4096
        with get_engine(sqlite_url).connect() as c:  # and nothing was lost
            assert c.exec_driver_sql("SELECT count(*) FROM filler").scalar() == 40 * 40
    finally:
        checkpointer.stop()
    with get_engine(sqlite_url).connect() as c:  # SQLite's own checkpoints again
        assert c.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == 1000


def test_the_checkpointer_thread_checkpoints_every_interval(sqlite_url):
    checkpointer = Checkpointer(sqlite_url, interval=0.05).start()
    try:
        _write_pages(sqlite_url, 5)  # ~200 pages: below any automatic checkpoint
        deadline = time.monotonic() + 10
        while _sizes(sqlite_url)[0] < 150 * 4096:
            assert time.monotonic() < deadline, "the thread did not checkpoint"
            time.sleep(0.05)
    finally:
        checkpointer.stop()


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:", "postgresql://h/db"])
def test_the_checkpointer_does_nothing_where_there_is_no_wal_file(url):
    checkpointer = Checkpointer(url).start()
    assert not checkpointer.enabled and not checkpointer._periodic.running
    checkpointer.stop()


def test_the_service_checkpoints_its_sqlite_database_in_the_background(sqlite_url):
    from fastapi.testclient import TestClient

    from pidpole.api.main import create_app
    from pidpole.services.settings import Settings

    settings = Settings(database_url=sqlite_url, broker_url="", allowed_hosts="testserver")
    with TestClient(create_app(settings, migrate=True)) as client:
        assert client.get("/v1/jobs").status_code == 200
        with get_engine(sqlite_url).connect() as c:
            assert c.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == BACKSTOP_PAGES
    with get_engine(sqlite_url).connect() as c:  # stopped with the service
        assert c.exec_driver_sql("PRAGMA wal_autocheckpoint").scalar() == 1000
