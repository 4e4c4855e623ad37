"""Celery application: explicit queues ``sampling`` and ``reduce``, and one task,
``pidpole.run_unit(kind, owner id, index)``, routed to its queue when it is sent.

Delivery is at-least-once (``acks_late``, ``reject_on_worker_lost``, prefetch 1) and every step
is idempotent, so a redelivery never duplicates points or results. A step retries through a
database or broker outage with capped, jittered backoff for up to ``outage_tolerance`` seconds,
then gives up; every worker's main process runs the recovery sweep
(:mod:`pidpole.services.recovery`), which dispatches again what was given up, lost by the broker
or held by a dead worker.
"""

from __future__ import annotations

import contextlib
import logging
import os
import random
import signal
import threading
import time
from typing import Any, ClassVar

from celery import Celery, bootsteps
from celery.signals import worker_init, worker_process_init
from kombu import Exchange, Queue
from kombu.exceptions import OperationalError as BrokerError

from pidpole.services import db
from pidpole.services.errors import TRANSIENT as DATABASE_TRANSIENT
from pidpole.services.recovery import Sweeper
from pidpole.services.settings import Settings, get_settings
from pidpole.services.steps import run_unit
from pidpole.services.units import Kind, Unit

from .dispatch import RUN_UNIT_TASK, CeleryDispatcher, redis_options

log = logging.getLogger(__name__)

TRANSIENT: tuple[type[BaseException], ...] = (*DATABASE_TRANSIENT, BrokerError)


class RecoveryStep(bootsteps.StartStopStep):
    """The recovery sweep in the worker's main process, on Celery's timer (the thread that
    forks the pool processes: no lock of another thread is ever copied into a child)."""

    requires: ClassVar[set[str]] = {"celery.worker.components:Timer"}

    def __init__(self, worker: Any, **kwargs: Any) -> None:
        self.tref: Any = None
        self.sweeper: Sweeper | None = None

    def start(self, worker: Any) -> None:
        settings = get_settings_for(worker.app)
        self.sweeper = Sweeper(CeleryDispatcher(settings, worker.app), settings, lease=True)
        self.tref = worker.timer.call_repeatedly(
            settings.sweep_interval, self.sweeper.sweep_once, priority=10
        )

    def stop(self, worker: Any) -> None:
        if self.tref is not None:
            self.tref.cancel()


def get_settings_for(app: Celery) -> Settings:
    return getattr(app, "pidpole_settings", None) or get_settings()


def transport_options(settings: Settings) -> dict:
    """kombu's Redis options: redelivery of the work of a dead worker."""
    prefix = settings.queue_prefix
    return {
        "visibility_timeout": settings.visibility_timeout,
        "unacked_restore_interval": max(1, min(10, settings.visibility_timeout // 2)),
        "unacked_restore_throttle": 1,
        # kombu keeps unacknowledged messages under fixed key names: prefix them like the
        # queues, so deployments (or test runs) sharing a Redis database never share them
        "unacked_key": f"{prefix}unacked",
        "unacked_index_key": f"{prefix}unacked_index",
        "unacked_mutex_key": f"{prefix}unacked_mutex",
        # a worker killed while it held the restore lock stops every redelivery for the lock's
        # lifetime (kombu's default: 300 s); the scan it guards takes milliseconds
        "unacked_mutex_expire": min(300, max(2, settings.visibility_timeout)),
        # a frozen Redis (accepting, never answering) is an error within seconds, not a hang
        **redis_options(),
    }


def make_celery(settings: Settings) -> Celery:
    app = Celery("pidpole", broker=settings.broker_url or "memory://")
    app.pidpole_settings = settings
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_default_queue=settings.sampling_queue,
        # each queue its own exchange and key: without them kombu binds every queue to the
        # default exchange with the default key, and one message lands in both queues
        task_queues=tuple(
            Queue(q, Exchange(q, type="direct"), routing_key=q)
            for q in (settings.sampling_queue, settings.reduce_queue)
        ),
        task_default_exchange=settings.sampling_queue,
        task_default_routing_key=settings.sampling_queue,
        # no task_routes: the dispatcher routes each unit to its queue when it sends it
        # the work of a dead worker comes back after the visibility timeout: sweep for it at
        # least that often (kombu's default sweep runs every 10 s x 10 = 100 s)
        broker_transport_options=transport_options(settings),
        broker_connection_timeout=3,
        broker_connection_retry_on_startup=True,
        task_time_limit=settings.task_time_limit,
        task_soft_time_limit=max(1, settings.task_time_limit - 30),
        task_ignore_result=True,
        task_serializer="json",
        accept_content=["json"],
        worker_hijack_root_logger=False,
    )
    # steps published from inside a task use kombu's default publishing retries: a failure
    # is transient, and the task retries
    dispatcher = CeleryDispatcher(settings, app, retry_policy=None)

    @app.task(name=RUN_UNIT_TASK, bind=True, acks_late=True, max_retries=None)
    def run(
        self: Any, kind: Kind, owner_id: str, index: int | None = None, first_try: float = 0.0
    ) -> None:
        """Run one unit of work: a shard's sampling or summary, a job's or a study's reduction
        (the message carries ids only; the step reads everything else from the database)."""
        unit = Unit(kind, owner_id, None if index is None else int(index))
        first = first_try or time.time()
        try:
            run_unit(unit, dispatcher, transient=TRANSIENT)
        except TRANSIENT as exc:
            waited = time.time() - first
            if waited >= settings.outage_tolerance:
                # acknowledged and gone: the recovery sweep dispatches it again
                log.warning(
                    "%s: gave up after %.0f s of %s; left to the recovery sweep",
                    unit.key,
                    waited,
                    type(exc).__name__,
                )
                return
            delay = min(settings.retry_backoff_max, 2.0**self.request.retries)
            delay *= random.uniform(0.5, 1.0)  # jitter: the retries of an outage spread
            raise self.retry(exc=exc, countdown=delay, kwargs={"first_try": first}) from None

    app.steps["worker"].add(RecoveryStep)
    return app


#: seconds a worker may take to shut down after an unrecoverable error before it is ended
UNRECOVERABLE_GRACE = 15.0


class _EndAfterUnrecoverable(logging.Handler):
    """Ends the worker's main process :data:`UNRECOVERABLE_GRACE` seconds after Celery logs
    an "Unrecoverable error" unless it has exited by then. kombu can raise one when the broker
    drops the connection while the worker restores messages (a Redis restart); Celery then
    shuts down warmly, and that shutdown can wait forever on the broker (seen in CI: a worker
    stuck for minutes, consuming nothing). Ended with status 1, ``pidpole worker`` starts it
    again; the tasks it held come back as a killed worker's do (late acknowledgement, the
    recovery sweep)."""

    def __init__(self, grace: float) -> None:
        super().__init__(logging.CRITICAL)
        self.grace = grace
        self._armed = False

    def emit(self, record: logging.LogRecord) -> None:
        if self._armed or not record.getMessage().startswith("Unrecoverable error"):
            return
        self._armed = True
        threading.Thread(target=self._end_later, name="pidpole-end-worker", daemon=True).start()

    def _end_later(self) -> None:
        time.sleep(self.grace)
        try:
            import billiard

            log.critical("the worker did not shut down within %.0f s: ending it", self.grace)
            for child in billiard.active_children():  # the pool processes, with their tasks
                with contextlib.suppress(OSError):
                    os.kill(child.pid, signal.SIGKILL)
        finally:  # whatever failed above, the process ends
            os._exit(1)


@worker_init.connect
def _watch_for_unrecoverable(**_kwargs) -> None:
    # the worker's main process, before it starts
    logging.getLogger("celery.worker").addHandler(_EndAfterUnrecoverable(UNRECOVERABLE_GRACE))


@worker_process_init.connect
def _preload(**_kwargs) -> None:
    # the pool process was forked from the main one, which sweeps: its pooled database
    # connections belong to the parent
    db.after_fork()
    # scikit-learn takes ~1 s to import (a study's cost measurements time its KMeans): pay it
    # when a worker process starts, not inside the first study reduction
    import sklearn.cluster
    import sklearn.metrics  # noqa: F401

    # and the compiled kernels (sampling of the default orders, k-means): loaded from their
    # disk caches (compiled there by the first process after an installation)
    from pidpole_core.tuning.pipeline.compiled import warm_up

    warm_up()


app = make_celery(get_settings())
