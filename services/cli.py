"""``pidpole migrate``: the service layer's command, registered with the ``pidpole`` command
(:mod:`pidpole_core.cli`) through the ``pidpole.commands`` entry points."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_commands", "safe_url"]


def add_commands(sub: Any) -> None:
    mg = sub.add_parser(
        "migrate",
        help="create or upgrade the database schema",
        description="Bring the database at PIDPOLE_DATABASE_URL to the newest schema (Alembic).",
    )
    mg.set_defaults(func=_cmd_migrate)


def _cmd_migrate(_args: argparse.Namespace) -> int:
    from .migrate import upgrade
    from .settings import get_settings

    url = get_settings().database_url
    shown = safe_url(url)
    try:
        upgrade(url)
    except Exception as exc:  # one line naming the database and the reason, no traceback
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()
        print(
            f"pidpole: cannot migrate the database at {shown}: "
            f"{reason[0] if reason else type(exc).__name__}",
            file=sys.stderr,
        )
        return 1
    print(f"pidpole: database at {shown} is up to date", file=sys.stderr)
    return 0


def safe_url(url: str) -> str:
    """The database URL without its password."""
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # not a URL SQLAlchemy can read: show it as given
        return url
