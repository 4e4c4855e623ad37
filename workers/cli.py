"""``pidpole worker``: a supervised Celery worker, registered with the ``pidpole`` command
(:mod:`pidpole_core.cli`) through the ``pidpole.commands`` entry points."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from pidpole_core.cli import UsageError

__all__ = ["add_commands", "supervise"]


def add_commands(sub: Any) -> None:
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


def _cmd_worker(args: argparse.Namespace) -> int:
    from pidpole.services.settings import get_settings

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
        sys.executable, "-m", "celery", "-A", "pidpole.workers.celery_app", "worker",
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
