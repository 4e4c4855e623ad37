"""Dispatch of job steps to Celery workers through the broker (a :class:`Dispatcher`), and the
broker's census for the recovery sweep."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, cast

from pidpole.services.dispatch import BaseDispatcher, Census
from pidpole.services.settings import Settings
from pidpole.services.units import Unit

if TYPE_CHECKING:
    from celery import Celery

#: the one task: it runs any unit of work, ``(kind, owner id, index)``
RUN_UNIT_TASK = "pidpole.run_unit"
#: the units that are parallel work (a shard's sampling and its summary, a run's piece) go to
#: the sampling queue, the rest (a job's reduction, a study's, a run's driver) to the reduce
#: queue
PARALLEL_KINDS = frozenset({"shard", "summary", "piece"})

#: publishing from the API fails fast when the broker is down: it answers 503, never hangs
FAST_RETRY = {"max_retries": 1, "interval_start": 0, "interval_step": 0.2, "interval_max": 0.2}

#: seconds any one Redis command may take (a frozen broker is an error, not a hang)
SOCKET_TIMEOUT = 5.0


def redis_options() -> dict[str, Any]:
    """Socket timeouts of every connection to Redis (kombu's, and the census's)."""
    return {"socket_timeout": SOCKET_TIMEOUT, "socket_connect_timeout": 3.0}


class CeleryDispatcher(BaseDispatcher):
    """Sends units of work as the one Celery task (:data:`RUN_UNIT_TASK`), routed when sent:
    shards and summaries to the sampling queue, reductions to the reduce queue.
    ``retry_policy`` is kombu's for publishing (``None``: its default, as the workers use)."""

    kind = "celery"

    def __init__(
        self,
        settings: Settings,
        app: Celery | None = None,
        retry_policy: dict[str, Any] | None = FAST_RETRY,
    ):
        super().__init__(settings.database_url, settings.heartbeat_interval)
        if app is None:
            from .celery_app import make_celery

            app = make_celery(settings)
        self.settings = settings
        self.app = app
        self._declared: set[str] = set()
        self._declare_once = settings.broker_url.startswith(("redis://", "rediss://", "unix://"))
        self._publish: dict[str, Any] = (
            {"retry": True, "retry_policy": retry_policy} if retry_policy else {}
        )

    def queue_of(self, unit: Unit) -> str:
        """The queue a unit is routed to when it is sent."""
        if unit.kind in PARALLEL_KINDS:
            return self.settings.sampling_queue
        return self.settings.reduce_queue

    def send(self, ids: dict[Unit, str]) -> None:
        # one pooled producer for the batch, not one acquired and released per message
        with self.app.producer_or_acquire() as producer:
            for unit, task_id in ids.items():
                self._send(unit, task_id, producer)

    def _send(self, unit: Unit, task_id: str, producer: Any = None) -> None:
        queue = self.queue_of(unit)
        args = (unit.kind, unit.owner_id, unit.index)
        self.app.send_task(
            RUN_UNIT_TASK,
            args=args,
            queue=queue,
            routing_key=queue,
            task_id=task_id,
            # what Celery's saferepr writes for these short arguments, without its cost (a
            # sixth of a publish)
            argsrepr=repr(args),
            kwargsrepr="{}",
            producer=producer,
            # on Redis a queue is declared by its first message (kombu copied and bound it
            # again for every one): a declaration writes only a binding, and the messages go
            # by the default exchange, which reads none (a lost queue is made by the push)
            declare=[] if self._declare_once and queue in self._declared else None,
            **self._publish,
        )
        self._declared.add(queue)

    def revoke(self, job_id: str, task_ids: list[str]) -> None:
        if task_ids:
            self.app.control.revoke(task_ids)

    def ready(self) -> tuple[bool, str]:
        try:
            with self.app.connection_for_write() as conn:
                conn.ensure_connection(max_retries=1, timeout=2)
            return True, "broker reachable"
        except Exception:  # any failure to connect means not ready
            return False, "unreachable"

    def census(self) -> Census | None:
        """The task ids in the Redis queues and in kombu's unacknowledged set (delivered to a
        worker, with the time of delivery); ``None`` when Redis does not answer or the broker
        is not Redis."""
        url = self.settings.broker_url
        if not url.startswith(("redis://", "rediss://", "unix://")):
            return None
        import redis

        from .celery_app import transport_options

        options = transport_options(self.settings)
        client = redis.Redis.from_url(url, **redis_options())
        try:
            queued: set[str] = set()
            queues = (self.settings.sampling_queue, self.settings.reduce_queue)
            # kombu keeps priorities 3, 6, 9 in lists of their own ("<queue>\x06\x16<n>")
            for key in [q for q in queues] + [f"{q}\x06\x16{p}" for q in queues for p in (3, 6, 9)]:
                for start in range(0, 10**9, 1000):
                    chunk = client.lrange(key, start, start + 999)
                    queued.update(filter(None, map(_message_id, chunk)))
                    if len(chunk) < 1000:
                        break
            index = client.zrange(options["unacked_index_key"], 0, -1, withscores=True)
            scores = {tag: float(score) for tag, score in cast(list[tuple[Any, Any]], index)}
            delivered: dict[str, float] = {}
            for tag, raw in client.hscan_iter(options["unacked_key"], count=1000):
                try:
                    tid = _message_id(json.loads(raw)[0])
                except (ValueError, TypeError, IndexError):
                    continue
                if tid:
                    delivered[tid] = float(scores.get(tag, 0.0))
        except redis.RedisError:
            return None
        finally:
            client.close()
        return Census(frozenset(queued), delivered)

    def shutdown(self) -> None:
        pass


def _message_id(message: bytes | str | dict[str, Any]) -> str | None:
    """The task id in a kombu message (JSON text, or the decoded dictionary)."""
    try:
        doc = json.loads(message) if isinstance(message, (bytes, str)) else message
        return str(doc["headers"]["id"])
    except (ValueError, TypeError, KeyError):
        return None
