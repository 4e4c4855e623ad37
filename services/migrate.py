"""Run the Alembic migrations programmatically (``pidpole migrate``, embedded start-up)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def alembic_config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at ``url`` to ``revision`` (creates the tables on an empty one)."""
    command.upgrade(alembic_config(url), revision)


def schema_state(url: str) -> str:
    """``"ok"`` when the database at ``url`` is at the newest revision, else what to do, in one
    line (raises the driver's error when the database cannot be reached)."""
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory

    from .db import get_engine

    heads = set(ScriptDirectory.from_config(alembic_config(url)).get_heads())
    with get_engine(url).connect() as conn:
        current = set(MigrationContext.configure(conn).get_current_heads())
    if not current:
        return "no pidpole schema: run `pidpole migrate`"
    if current != heads:
        return "the schema is out of date: run `pidpole migrate`"
    return "ok"
