"""The embedded executor: the same shard and reduce functions as the Celery workers, run by
a pool of threads in the API process (numpy releases the GIL in the kernels)."""

from __future__ import annotations

import logging
from concurrent.futures import Future, ThreadPoolExecutor

from .jobs import execute_reduce, execute_shard, execute_summary, pending
from .studies import execute_study_reduce, job_finished_hook, pending_studies

log = logging.getLogger("pidpole.dispatch")


class EmbeddedDispatcher:
    """Runs jobs in-process with ``workers`` threads."""

    kind = "embedded"

    def __init__(self, url: str, workers: int = 2):
        self.url = url
        self.pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="pidpole-job")
        self._futures: dict[tuple[str, int], Future] = {}
        self._study_hook = job_finished_hook(url, self.submit_study_reduce)

    def _shard(self, job_id: str, index: int) -> None:
        try:
            execute_shard(self.url, job_id, index, self.submit_reduce)
        except Exception:  # computation errors are recorded on the job
            log.debug("job %s shard %s raised", job_id, index, exc_info=True)
        finally:
            self._futures.pop((job_id, index), None)

    def _summary(self, job_id: str, index: int) -> None:
        try:
            execute_summary(self.url, job_id, index, self.submit_reduce)
        except Exception:  # recorded on the job
            log.debug("job %s summary %s raised", job_id, index, exc_info=True)

    def _reduce(self, job_id: str) -> None:
        try:
            execute_reduce(self.url, job_id, self.submit_summaries, on_finished=self._study_hook)
        except Exception:  # recorded on the job
            log.debug("job %s reduction raised", job_id, exc_info=True)

    def _study(self, study_id: str) -> None:
        try:
            execute_study_reduce(self.url, study_id)
        except Exception:  # recorded on the study
            log.debug("study %s reduction raised", study_id, exc_info=True)

    def submit_study_reduce(self, study_id: str) -> None:
        try:
            self.pool.submit(self._study, study_id)
        except RuntimeError:  # shutting down: resumed at the next start
            log.info("study %s: reduction deferred to the next start", study_id)

    def submit_shards(self, job_id: str, indices: list[int]) -> dict[int, str | None]:
        for i in indices:
            self._futures[job_id, i] = self.pool.submit(self._shard, job_id, i)
        return dict.fromkeys(indices)

    def submit_summaries(self, job_id: str, indices: list[int]) -> None:
        try:
            for i in indices:
                self.pool.submit(self._summary, job_id, i)
        except RuntimeError:  # shutting down: the job stays 'reducing' and resumes at start-up
            log.info("job %s: reduction deferred to the next start", job_id)

    def submit_reduce(self, job_id: str) -> None:
        try:
            self.pool.submit(self._reduce, job_id)
        except RuntimeError:  # shutting down: the job stays 'reducing' and resumes at start-up
            log.info("job %s: reduction deferred to the next start", job_id)

    def revoke(self, job_id: str, task_ids: list[str]) -> None:
        for (jid, _), fut in list(self._futures.items()):
            if jid == job_id:
                fut.cancel()  # not started yet; running shards see the cancelled status

    def ready(self) -> tuple[bool, str]:
        return True, "embedded"

    def resume(self) -> int:
        """Re-dispatch the unfinished work of jobs left by a previous process."""
        count = 0
        for job_id, todo, all_done in pending(self.url):
            if all_done:
                self.submit_reduce(job_id)
            else:
                self.submit_shards(job_id, todo)
            count += 1
        for study_id in pending_studies(self.url):
            self.submit_study_reduce(study_id)
            count += 1
        if count:
            log.info("resumed %d unfinished job(s)", count)
        return count

    def shutdown(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
