"""``pidpole serve``: the HTTP service's command, registered with the ``pidpole`` command
(:mod:`pidpole_core.cli`) through the ``pidpole.commands`` entry points."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from pidpole_core.cli import UsageError

__all__ = ["add_commands"]


def add_commands(sub: Any) -> None:
    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (embedded jobs without a broker)",
        description="Serve the REST API. Configuration from PIDPOLE_* variables; "
        "with PIDPOLE_BROKER_URL unset jobs run in this process.",
    )
    sv.add_argument("--host", default="127.0.0.1", help="bind address (127.0.0.1)")
    sv.add_argument("--port", type=int, default=8000, help="port (8000)")
    sv.add_argument(
        "--workers",
        type=int,
        default=1,
        help="server processes on the one port (1); more than one needs PIDPOLE_BROKER_URL "
        "(concurrent clients: a process runs its Python on one core at a time)",
    )
    sv.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from pidpole.services.cli import safe_url
    from pidpole.services.settings import get_settings

    from .main import create_app

    settings = get_settings()
    if args.workers < 1:
        raise UsageError("--workers must be >= 1")
    if args.workers > 1 and settings.embedded:
        # each process would run the jobs it took and resume, at its start, every job left
        # unfinished: the others' too
        raise UsageError("--workers above 1 needs PIDPOLE_BROKER_URL (in-process jobs run in one "
                         "process)")  # fmt: skip
    hosts = settings.hosts
    if hosts is not None and args.host not in ("0.0.0.0", "::") and args.host not in hosts:
        # the address it is asked to serve on is a name clients use
        settings = settings.model_copy(
            update={"allowed_hosts": f"{settings.allowed_hosts},{args.host}"}
        )
    elif hosts is not None and args.host in ("0.0.0.0", "::"):
        print(
            f"pidpole: note: serving on every interface, answering the Host names "
            f"{', '.join(sorted(hosts))} only; set PIDPOLE_ALLOWED_HOSTS to the names your "
            "clients use",
            file=sys.stderr,
        )
    mode = "embedded (in-process jobs)" if settings.embedded else "Celery workers"
    if args.workers > 1:
        mode += f", {args.workers} server processes"
    print(
        f"pidpole: serving on http://{args.host}:{args.port} with {mode}, "
        f"database {safe_url(settings.database_url)}",
        file=sys.stderr,
    )
    if args.workers == 1:
        uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info")
        return 0
    return _serve_processes(args, settings.allowed_hosts)


def _serve_processes(args: argparse.Namespace, allowed_hosts: str) -> int:
    """``--workers`` processes under uvicorn's supervisor (what ``uvicorn.run`` does with
    workers, but with its outcome): 3 when a process failed to start, as one process says."""
    from uvicorn import Config
    from uvicorn.config import STARTUP_FAILURE
    from uvicorn.supervisors import Multiprocess

    # each process is started from an import string and reads its settings from the
    # environment, the host added above with them
    os.environ["PIDPOLE_ALLOWED_HOSTS"] = allowed_hosts
    config = Config("pidpole.api.main:app_from_environment", factory=True, host=args.host,
                    port=args.port, workers=args.workers, log_level="info")  # fmt: skip
    supervisor = Multiprocess(config, sockets=[config.bind_socket()])
    supervisor.run()
    failed = any(p.exitcode == STARTUP_FAILURE for p in supervisor.processes)
    return STARTUP_FAILURE if failed else 0
