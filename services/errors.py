"""Typed errors of the service layer (the API maps each to its HTTP status), and how a
step's deterministic error is recorded."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar

from sqlalchemy import exc as sa_exc

log = logging.getLogger(__name__)

#: exception types a step lets through for its caller to retry (the broker's, the database's)
Transient = tuple[type[BaseException], ...]

#: the database's faults that pass (a connection refused or dropped, a lock or pool timeout):
#: never a job's failure; the step is retried, or re-dispatched by the recovery sweep
TRANSIENT: Transient = (
    sa_exc.OperationalError,
    sa_exc.InterfaceError,
    sa_exc.DisconnectionError,
    sa_exc.TimeoutError,
    ConnectionError,
    TimeoutError,
)
_T = TypeVar("_T")


class InvalidRequest(ValueError):
    """A request that cannot become a job or a study (422); ``field`` is the ``loc`` path."""

    def __init__(self, field: tuple[str | int, ...], message: str):
        super().__init__(message)
        self.field = field


class TooManyActive(Exception):
    """The caller's key has too much work queued or running (429)."""

    def __init__(self, message: str, retry_after: int):
        super().__init__(message)
        self.retry_after = retry_after


class QueueUnavailable(Exception):
    """The broker refused the work at submission; it is recorded as failed (503).

    ``record`` names what was recorded, e.g. ``{"job_id": ...}``."""

    def __init__(self, message: str, record: dict[str, Any]):
        super().__init__(message)
        self.record = record


def run_step(
    step: Callable[[], _T],
    what: str,
    of: str,
    fail: Callable[[str], None],
    transient: Transient,
) -> _T:
    """``step()``'s value. Exceptions of the ``transient`` types propagate untouched (the
    caller retries); any other error is recorded through ``fail("<what>: <error>")``, so a
    failed job or study never hangs, and re-raised. ``of`` names the job or study in the log."""
    try:
        return step()
    except transient:
        raise
    except Exception as exc:
        log.exception("%s: %s failed", of, what)
        fail(f"{what}: {type(exc).__name__}: {exc}")
        raise
