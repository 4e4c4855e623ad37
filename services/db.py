"""Engine and session factory (SQLite by default, PostgreSQL through psycopg)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine, make_url
from sqlalchemy.orm import Session, sessionmaker

from .periodic import Periodic


def normalise_url(url: str) -> str:
    """Use the psycopg 3 driver for plain ``postgresql://`` URLs."""
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def sqlite_file(url: str) -> str | None:
    """The database file of a SQLite URL (``None``: another database, or SQLite in memory).

    >>> sqlite_file("sqlite:////var/lib/pidpole/jobs.db"), sqlite_file("sqlite://")
    ('/var/lib/pidpole/jobs.db', None)
    """
    if not url.startswith("sqlite"):
        return None
    database = make_url(url).database
    return None if database in (None, "", ":memory:") else database


_ENGINES: dict[str, Engine] = {}  # the most recently made last
_LOCK = threading.Lock()
_KEEP = 8


def get_engine(url: str) -> Engine:
    """The engine of ``url`` (one per URL and process)."""
    with _LOCK:
        engine = _ENGINES.get(url)
        if engine is None:
            engine = _ENGINES[url] = _create(url)
            while len(_ENGINES) > _KEEP:  # forgotten, closed once unused (as lru_cache did)
                del _ENGINES[next(iter(_ENGINES))]
        return engine


def dispose_engines() -> None:
    """Close every engine's connections and forget them (before dropping a database)."""
    with _LOCK:
        for engine in _ENGINES.values():
            engine.dispose()
        _ENGINES.clear()
        get_sessionmaker.cache_clear()


def _create(url: str) -> Engine:
    url = normalise_url(url)
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection, _record):  # WAL: readers never block the writer
            cur = dbapi_connection.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            if url in _CHECKPOINTED:  # a background thread checkpoints (Checkpointer)
                cur.execute(f"PRAGMA wal_autocheckpoint={BACKSTOP_PAGES}")
                cur.execute(f"PRAGMA journal_size_limit={WAL_KEEP_BYTES}")
            cur.close()

        return engine
    # a server that does not answer is an error within seconds (503), not a hang
    return create_engine(url, pool_pre_ping=True, connect_args={"connect_timeout": 5})


#: SQLite URLs (normalised) whose WAL a :class:`Checkpointer` of this process checkpoints
_CHECKPOINTED: set[str] = set()
#: the WAL's size, in pages, at which a commit checkpoints it itself even so (SQLite's default
#: is 1000): a backstop, should the background thread fall behind
BACKSTOP_PAGES = 20_000
#: the size a checkpointed WAL file is cut back to (it would stay as large as it once grew)
WAL_KEEP_BYTES = 16 * 2**20


class Checkpointer:
    """SQLite's WAL checkpoints in a background thread, every ``interval`` seconds, not in
    the commit that fills the WAL (SQLite's default: every 1000 pages, about sixty
    submissions, one of which then copied them into the database and synced it, ~10 ms, the
    service's p99). SQLite's documented alternative to its automatic checkpoints; the thread
    runs them PASSIVE (it never waits for a reader or a writer) on a pooled connection, the
    commits of this process checkpoint only past :data:`BACKSTOP_PAGES`, and a checkpointed
    WAL is truncated to :data:`WAL_KEEP_BYTES`. A no-op for other databases."""

    def __init__(self, url: str, interval: float = 0.5):
        self.url = normalise_url(url)
        self.interval = interval
        self.enabled = sqlite_file(self.url) is not None
        self._periodic = Periodic("pidpole-checkpointer", interval, self._tick)

    def checkpoint(self) -> tuple[int, int, int]:
        """One PASSIVE checkpoint: SQLite's ``(busy, WAL frames, frames checkpointed)``."""
        with get_engine(self.url).connect() as connection:
            row = connection.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)").one()
        return int(row[0]), int(row[1]), int(row[2])

    def _tick(self) -> None:
        try:
            self.checkpoint()
        except Exception:  # a locked or missing database: the next one tries again
            pass

    def start(self) -> Checkpointer:
        if self.enabled:
            _CHECKPOINTED.add(self.url)
            # connections made before know nothing of it: new ones are made with the pragma
            get_engine(self.url).dispose()
            self._periodic.start()
        return self

    def stop(self) -> None:
        if self.url in _CHECKPOINTED:
            self._periodic.stop()
            _CHECKPOINTED.discard(self.url)
            get_engine(self.url).dispose()  # back to SQLite's own checkpoints


def after_fork() -> None:
    """In a forked child: drop the parent's pooled connections without closing them (they
    are the parent's), so the child opens its own (SQLAlchemy's pooling-with-fork recipe)."""
    for engine in list(_ENGINES.values()):
        engine.dispose(close=False)


@lru_cache(maxsize=8)
def get_sessionmaker(url: str) -> sessionmaker[Session]:
    return sessionmaker(get_engine(url), expire_on_commit=False)


@contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    session = get_sessionmaker(url)()
    try:
        yield session
        session.commit()
    except Exception:
        session.rollback()
        raise
    finally:
        session.close()


def insert_for(session: Session):
    """The dialect's INSERT, which has ``ON CONFLICT`` on SQLite and PostgreSQL alike."""
    return dialect_insert(session.get_bind().dialect.name)


def dialect_insert(dialect: str):
    """:func:`insert_for` by the dialect's name (for statements built once per dialect)."""
    if dialect == "postgresql":
        from sqlalchemy.dialects.postgresql import insert as pg_insert

        return pg_insert
    from sqlalchemy.dialects.sqlite import insert as sqlite_insert

    return sqlite_insert
