"""Alembic migrations on an empty PostgreSQL database and on SQLite."""

import subprocess
import sys

from service_fixtures import pg_url, service_env  # noqa: F401  (fixtures)
from sqlalchemy import create_engine, inspect

from services.db import normalise_url
from services.migrate import alembic_config, upgrade


def _tables(url):
    engine = create_engine(normalise_url(url))
    try:
        insp = inspect(engine)
        return {t: {c["name"] for c in insp.get_columns(t)} for t in insp.get_table_names()}
    finally:
        engine.dispose()


def test_upgrade_an_empty_postgresql_database_and_back(pg_url):  # noqa: F811
    from alembic import command

    upgrade(pg_url)
    tables = _tables(pg_url)
    assert {"jobs", "shards", "results", "alembic_version"} <= set(tables)
    assert {"id", "status", "config", "n_shards", "shards_done"} <= tables["jobs"]
    assert {"job_id", "index", "blob", "status"} <= tables["shards"]
    assert {"studies", "study_results"} <= set(tables)
    assert {"study_id", "study_plant"} <= tables["jobs"]
    assert {"study_id", "document", "report"} <= tables["study_results"]
    command.downgrade(alembic_config(pg_url), "base")
    assert set(_tables(pg_url)) == {"alembic_version"}
    upgrade(pg_url)  # and forward again
    assert {"jobs", "shards", "results"} <= set(_tables(pg_url))


def test_pidpole_migrate_creates_the_sqlite_schema(tmp_path):
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    out = subprocess.run(
        [sys.executable, "-m", "pidpole_core.cli", "migrate"],
        env=service_env(url),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert {"jobs", "shards", "results", "studies", "study_results"} <= set(_tables(url))
    # and down to the first revision and up again on SQLite (batch-mode ALTERs)
    from alembic import command

    command.downgrade(alembic_config(url), "0001")
    assert "studies" not in _tables(url) and "study_id" not in _tables(url)["jobs"]
    upgrade(url)
    assert "study_id" in _tables(url)["jobs"]


def test_models_match_the_migrations(tmp_path):
    # autogenerate against the migrated schema finds nothing to add: models and migrations agree
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from services.models import Base

    url = f"sqlite:///{tmp_path / 'm.db'}"
    upgrade(url)
    engine = create_engine(url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    assert diff == []
