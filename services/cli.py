"""The ``pidpole`` command: the numerics' commands plus ``serve``, ``worker`` and ``migrate``.

The core's parser (:func:`pidpole_core.cli.build_parser`) is extended here, so the numerical
core never imports the service layers.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from pidpole_core.cli import UsageError, build_parser, run

__all__ = ["main"]


def _add_service_commands(sub: Any) -> None:
    sv = sub.add_parser(
        "serve",
        help="run the HTTP service (embedded jobs without a broker)",
        description="Serve the REST API. Configuration from PIDPOLE_* variables; "
        "with PIDPOLE_BROKER_URL unset jobs run in this process.",
    )
    sv.add_argument("--host", default="127.0.0.1", help="bind address (127.0.0.1)")
    sv.add_argument("--port", type=int, default=8000, help="port (8000)")
    sv.set_defaults(func=_cmd_serve)

    wk = sub.add_parser(
        "worker",
        help="run a Celery worker (needs PIDPOLE_BROKER_URL)",
        description="Run a Celery worker that takes sampling and/or reduction tasks from the "
        "broker at PIDPOLE_BROKER_URL and stores results in PIDPOLE_DATABASE_URL.",
    )
    wk.add_argument("--concurrency", type=int, default=2, help="worker processes (2)")
    wk.add_argument(
        "--queues",
        default="sampling,reduce",
        help="comma-separated queues among sampling,reduce (both)",
    )
    wk.add_argument("--loglevel", default="INFO", help="Celery log level (INFO)")
    wk.set_defaults(func=_cmd_worker)

    mg = sub.add_parser(
        "migrate",
        help="create or upgrade the database schema",
        description="Bring the database at PIDPOLE_DATABASE_URL to the newest schema (Alembic).",
    )
    mg.set_defaults(func=_cmd_migrate)


def _cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from api.main import create_app

    from .settings import get_settings

    settings = get_settings()
    mode = "embedded (in-process jobs)" if settings.embedded else "Celery workers"
    print(
        f"pidpole: serving on http://{args.host}:{args.port} with {mode}, "
        f"database {safe_url(settings.database_url)}",
        file=sys.stderr,
    )
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info")
    return 0


def _cmd_worker(args: argparse.Namespace) -> int:
    from .settings import get_settings

    settings = get_settings()
    if settings.embedded:
        raise UsageError("a worker needs PIDPOLE_BROKER_URL (e.g. redis://127.0.0.1:6379/0)")
    if args.concurrency < 1:
        raise UsageError("--concurrency must be >= 1")
    names = {"sampling": settings.sampling_queue, "reduce": settings.reduce_queue}
    queues = [q.strip() for q in args.queues.split(",") if q.strip()]
    if not queues or any(q not in names for q in queues):
        raise UsageError("--queues must name sampling and/or reduce")
    celery = [
        sys.executable, "-m", "celery", "-A", "workers.celery_app", "worker",
        f"--concurrency={args.concurrency}", "--pool=prefork",
        f"--queues={','.join(names[q] for q in queues)}", f"--loglevel={args.loglevel}",
        "--without-gossip", "--without-mingle",
    ]  # fmt: skip
    # one thread per pool process: the processes are the parallelism, and idle BLAS threads
    # spinning after each small LAPACK call take the other processes' cores
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    return supervise(celery)


def supervise(command: list[str], pause: float = 1.0) -> int:
    """Run ``command`` (the Celery worker) and start it again whenever it dies on its own:
    kombu can end a worker with an "unrecoverable error" when the broker drops the connection
    while it restores messages (seen with a Redis restart). SIGTERM and SIGINT go to the worker,
    which shuts down warmly, and then this returns its status."""
    import signal
    import subprocess
    import time

    stopping = False
    child: subprocess.Popen[bytes] | None = None

    def forward(signum: int, _frame: object) -> None:
        nonlocal stopping
        stopping = True
        if child is not None and child.poll() is None:
            child.send_signal(signum)

    previous = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        while True:
            child = subprocess.Popen(command)
            status = child.wait()
            if stopping or status == 0:
                return status
            print(
                f"pidpole: the worker exited with status {status}; starting it again",
                file=sys.stderr,
                flush=True,
            )
            time.sleep(pause)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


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


def main(argv: Sequence[str] | None = None) -> int:
    parser, sub = build_parser()
    _add_service_commands(sub)
    return run(parser, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
