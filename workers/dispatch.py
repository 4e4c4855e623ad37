"""Dispatch of job steps to Celery workers through the broker."""

from __future__ import annotations

from .celery_app import REDUCE_TASK, SHARD_TASK, make_celery

# publishing fails fast when the broker is down: the API answers 503 instead of hanging
_FAST = {"max_retries": 1, "interval_start": 0, "interval_step": 0.2, "interval_max": 0.2}


class CeleryDispatcher:
    kind = "celery"

    def __init__(self, settings):
        self.settings = settings
        self.app = make_celery(settings)

    def submit_shards(self, job_id: str, indices: list[int]) -> dict[int, str | None]:
        ids = {}
        for i in indices:
            res = self.app.send_task(
                SHARD_TASK,
                args=(job_id, i),
                queue=self.settings.sampling_queue,
                retry=True,
                retry_policy=_FAST,
            )
            ids[i] = res.id
        return ids

    def submit_reduce(self, job_id: str) -> None:
        self.app.send_task(
            REDUCE_TASK,
            args=(job_id,),
            queue=self.settings.reduce_queue,
            retry=True,
            retry_policy=_FAST,
        )

    def revoke(self, job_id: str, task_ids: list[str]) -> None:
        if task_ids:
            self.app.control.revoke(task_ids)

    def ready(self) -> tuple[bool, str]:
        try:
            with self.app.connection_for_write() as conn:
                conn.ensure_connection(max_retries=1, timeout=2)
            return True, "broker reachable"
        except Exception as exc:  # any failure to connect means not ready
            return False, f"broker unreachable: {type(exc).__name__}"

    def resume(self) -> int:
        return 0  # the broker keeps unacknowledged work; workers redeliver it

    def shutdown(self) -> None:
        pass
