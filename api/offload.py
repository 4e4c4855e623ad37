"""Work that holds the interpreter for long, in a pool of processes: a large log's parse and
fit (``/v1/identify``) or a fleet's body (``/v1/fleets``) would otherwise hold the API
process's GIL for seconds and stall every other answer, ``/healthz`` among them.

``PIDPOLE_FIT_PROCESSES`` processes (started with ``spawn``: no copy of the server's threads
and connections), created at the first use and stopped with the app; ``0`` runs the work in
a worker thread instead. The work is the same module-level function either way, so the answer
is the same, bit for bit; an HTTP error it raises comes back as the same error.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from fastapi import HTTPException
from starlette.concurrency import run_in_threadpool

__all__ = ["Offload"]


def _warm() -> None:
    """A pool process loads the compiled kernels once, before its first fit."""
    from pidpole_core.tuning.pipeline.compiled import warm_up

    warm_up()


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[str, Any]:
    """``fn(*args)`` with an HTTP error carried back as data (an exception of FastAPI's need
    not survive pickling)."""
    try:
        return "ok", fn(*args)
    except HTTPException as exc:
        return "http", (exc.status_code, exc.detail, dict(exc.headers or {}))


class Offload:
    """The pool; :meth:`run` awaits ``fn(*args)`` in it (or in a thread with 0 processes)."""

    def __init__(self, processes: int):
        self.processes = int(processes)
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    self.processes,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_warm,
                )
            return self._pool

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        if self.processes == 0:
            kind, value = await run_in_threadpool(_call, fn, args)
        else:
            loop = asyncio.get_running_loop()
            pool = self._executor()
            try:
                kind, value = await loop.run_in_executor(pool, _call, fn, args)
            except BrokenProcessPool:  # a pool process died (killed, out of memory): anew
                with self._lock:
                    if self._pool is pool:
                        self._pool = None
                raise HTTPException(
                    503, "the fitting process stopped; try again", headers={"Retry-After": "1"}
                ) from None
        if kind == "http":
            status, detail, headers = value
            raise HTTPException(status, detail, headers=headers or None)
        return value

    def shutdown(self) -> None:
        """Stop the pool's processes and wait until they have exited. Not left to the exit
        handlers: on SIGTERM uvicorn stops the app, then raises the signal again, which ends
        the process without them, and the pool's processes outlived it (orphans)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:  # idle by now: the server answered its requests first
            pool.shutdown(wait=True, cancel_futures=True)
