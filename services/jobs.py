"""Job orchestration shared by the API, the embedded executor and the Celery workers.

A job is split into shards of whole sample blocks, so its result does not depend on the split.
Every step takes IDs and reads what it needs from the database:

* :func:`run_shard` computes one shard and stores its packed stable masks. It is idempotent:
  a shard already done is never recomputed, and the (job, index) key is unique, so a
  redelivered task never duplicates points.
* When a shard completes and every shard of the job is done, the caller dispatches
  :func:`reduce_job`, which is idempotent too (the result's primary key is the job id).
"""

from __future__ import annotations

import io
import logging
import time
import zlib
from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from pidpole_core import SOPTD, DesignConfig, DesignSpace
from pidpole_core.pipeline import _merge, reduce_shards, stable_points
from pidpole_core.pipeline import run_shard as compute_shard
from pidpole_core.sampling import BLOCK_SIZE, PRESETS, n_blocks
from pidpole_core.serialize import jsonable

from .db import session_scope
from .models import ACTIVE, FINISHED, Job, Result, Shard, Study
from .schemas import JobIn

log = logging.getLogger("pidpole.jobs")


class JobError(ValueError):
    """A request that cannot become a job; ``field`` names the offending input."""

    def __init__(self, field: tuple[str, ...], message: str):
        super().__init__(message)
        self.field = field


def _now() -> datetime:
    return datetime.now(UTC)


# -- configuration ---------------------------------------------------------------------------


def plant_to_dict(plant: SOPTD) -> dict:
    """A plant as stored (parameters, name and label); inverse of :func:`plant_from_dict`."""
    return plant.to_dict() | {"label": plant.label}


def plant_from_dict(p: dict) -> SOPTD:
    return SOPTD(p["K"], p["L"], p["T"], p["zeta"], name=p.get("name"), label=p.get("label"))


def config_to_dict(cfg: DesignConfig) -> dict:
    return {
        "plant": plant_to_dict(cfg.plant),
        "samples": cfg.samples,
        "seed": cfg.seed,
        "space": cfg.space.to_dict(),
        "pole_types": list(cfg.pole_types),
        "kp_from": list(cfg.kp_from),
        "formulas": cfg.formulas,
        "pade_order": cfg.pade_order,
        "stability": cfg.stability,
        "random_state": cfg.random_state,
    }


def config_from_dict(d: dict) -> DesignConfig:
    return DesignConfig(
        plant=plant_from_dict(d["plant"]),
        samples=d["samples"],
        seed=d["seed"],
        space=DesignSpace(**d["space"]),
        pole_types=tuple(d["pole_types"]),
        kp_from=tuple(d["kp_from"]),
        formulas=d["formulas"],
        pade_order=d["pade_order"],
        stability=d["stability"],
        random_state=d["random_state"],
    )


def build_config(job_in: JobIn) -> DesignConfig:
    """The design configuration of a request (raises :class:`JobError` naming the field)."""
    base = PRESETS[job_in.preset]
    overrides = job_in.design_space
    ranges = {}
    for name in ("m", "zeta_cl", "omega_cl"):
        value = getattr(overrides, name) if overrides is not None else None
        ranges[name] = tuple(value) if value is not None else getattr(base, name)
    try:
        plant = job_in.plant.to_plant()
    except ValueError as exc:
        raise JobError(("body", "plant"), str(exc)) from None
    try:
        return DesignConfig(
            plant=plant,
            samples=job_in.samples,
            seed=job_in.seed,
            space=DesignSpace(**ranges),
            pole_types=tuple(job_in.pole_types),
            kp_from=tuple(job_in.kp_from),
            formulas=job_in.formulas,
            pade_order=job_in.pade_order,
            stability=job_in.stability,
        )
    except ValueError as exc:
        raise JobError(("body",), str(exc)) from None


def shard_plan(samples: int, shard_samples: int) -> list[tuple[int, int]]:
    """Contiguous block ranges of about ``shard_samples`` samples each."""
    per = max(1, int(shard_samples) // BLOCK_SIZE)
    total = n_blocks(samples)
    return [(a, min(a + per, total)) for a in range(0, total, per)]


def create_job(session: Session, job_in: JobIn, owner: str | None, shard_samples: int) -> Job:
    """Insert a queued job and its shards (the caller commits, then dispatches)."""
    cfg = build_config(job_in)
    plan = shard_plan(cfg.samples, shard_samples)
    job = Job(
        owner=owner,
        status="queued",
        request=job_in.model_dump(mode="json"),
        config=config_to_dict(cfg),
        n_shards=len(plan),
        shards_done=0,
    )
    job.shards = [Shard(index=i, first_block=a, last_block=b) for i, (a, b) in enumerate(plan)]
    session.add(job)
    session.flush()
    return job


# -- execution -------------------------------------------------------------------------------


def _pack(arrays: dict) -> bytes:
    # zlib level 1: the masks are mostly zeros; level 6 (savez_compressed) took 100 ms per
    # 1M-sample shard for 20 % fewer bytes, level 1 takes 18 ms
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return zlib.compress(buf.getvalue(), 1)


def _unpack(blob: bytes) -> dict:
    with np.load(io.BytesIO(zlib.decompress(blob))) as z:
        return {k: z[k] for k in z.files}


def run_shard(url: str, job_id: str, index: int) -> bool:
    """Compute shard ``index`` of ``job_id`` unless it is done or the job is finished.

    Returns True when every shard of the job is done (the caller then dispatches the
    reduction; doing so more than once is harmless).
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED:
            return False
        shard = s.execute(
            select(Shard).where(Shard.job_id == job_id, Shard.index == index)
        ).scalar_one()
        if shard.status != "done":
            # conditional transitions: a concurrent cancellation is never overwritten
            s.execute(
                update(Job)
                .where(Job.id == job_id, Job.status == "queued")
                .values(status="running", started_at=_now())
            )
            if job.study_id is not None:  # the study runs from its first shard on
                s.execute(
                    update(Study)
                    .where(Study.id == job.study_id, Study.status == "queued")
                    .values(status="running", started_at=_now())
                )
            shard.attempts += 1
            cfg = config_from_dict(job.config)
            first, last = shard.first_block, shard.last_block
    if shard.status != "done":
        t0 = time.perf_counter()
        result = compute_shard(cfg, first, last)
        blob = _pack(result.to_arrays())
        with session_scope(url) as s:
            # conditional update: a concurrent duplicate of this task cannot store twice
            s.execute(
                update(Shard)
                .where(Shard.job_id == job_id, Shard.index == index, Shard.status != "done")
                .values(status="done", blob=blob, seconds=time.perf_counter() - t0)
            )
    with session_scope(url) as s:
        done = s.execute(
            select(func.count())
            .select_from(Shard)
            .where(Shard.job_id == job_id, Shard.status == "done")
        ).scalar_one()
        s.execute(update(Job).where(Job.id == job_id).values(shards_done=done))
        claimed = s.execute(
            update(Job)
            .where(Job.id == job_id, Job.status.in_(ACTIVE), Job.n_shards == done)
            .values(status="reducing")
        )
        complete = claimed.rowcount == 1
    return complete


def load_shards(s: Session, job: Job):
    from pidpole_core import ShardResult

    cfg = config_from_dict(job.config)
    shards = (
        s.execute(select(Shard).where(Shard.job_id == job.id).order_by(Shard.index)).scalars().all()
    )
    if any(sh.blob is None for sh in shards):
        raise RuntimeError("not every shard is done")
    return cfg, [ShardResult.from_arrays(_unpack(sh.blob), cfg.samples) for sh in shards]


def reduce_job(url: str, job_id: str) -> None:
    """Merge the shards, cluster, evaluate; store the result and finish the job (idempotent)."""
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED or job.result is not None:
            return
        cfg, parts = load_shards(s, job)
    doc = jsonable(reduce_shards(cfg, parts).to_dict())
    try:
        with session_scope(url) as s:
            job = s.get(Job, job_id)
            if job is None or job.status in FINISHED:
                return
            finished = s.execute(
                update(Job)
                .where(Job.id == job_id, Job.status.in_(ACTIVE))
                .values(status="succeeded", finished_at=_now())
            )
            if finished.rowcount != 1:  # cancelled or failed meanwhile: keep that outcome
                return
            s.add(Result(job_id=job_id, document=doc))
    except IntegrityError:  # a duplicate reduction got there first
        log.info("job %s: result already stored", job_id)


def _fail_study_of(s: Session, job: Job, why: str) -> None:
    # a study cannot succeed without every one of its designs
    if job.study_id is not None:
        s.execute(
            update(Study)
            .where(Study.id == job.study_id, Study.status.in_(ACTIVE))
            .values(
                status="failed", error=f"plant {job.study_plant}: {why}"[:2000], finished_at=_now()
            )
        )


def fail_job(url: str, job_id: str, message: str) -> None:
    with session_scope(url) as s:
        failed = s.execute(
            update(Job)
            .where(Job.id == job_id, Job.status.in_(ACTIVE))
            .values(status="failed", error=message[:2000], finished_at=_now())
        )
        job = s.get(Job, job_id)
        if failed.rowcount == 1 and job is not None:
            _fail_study_of(s, job, message)


def cancel_job(s: Session, job: Job) -> list[str]:
    """Mark the job cancelled; return the task ids of shards that have not run."""
    done = s.execute(
        update(Job)
        .where(Job.id == job.id, Job.status.in_(ACTIVE))
        .values(status="cancelled", finished_at=_now())
    )
    s.refresh(job)
    if done.rowcount != 1:
        return []
    _fail_study_of(s, job, "its design job was cancelled")
    return [sh.task_id for sh in job.shards if sh.status != "done" and sh.task_id]


def job_points(s: Session, job: Job, pole_type: str, kp_from: str | None) -> np.ndarray:
    cfg, parts = load_shards(s, job)
    merged = _merge(cfg, parts)
    return stable_points(cfg, merged.masks[pole_type, kp_from], pole_type, kp_from)


def pending(url: str) -> list[tuple[str, list[int], bool]]:
    """Unfinished jobs: ``(id, indices of shards not done, all shards done)`` (for resuming)."""
    with session_scope(url) as s:
        jobs = (
            s.execute(select(Job).where(Job.status.in_(("queued", "running", "reducing"))))
            .scalars()
            .all()
        )
        return [
            (
                j.id,
                [sh.index for sh in j.shards if sh.status != "done"],
                all(sh.status == "done" for sh in j.shards),
            )
            for j in jobs
        ]


def execute_shard(
    url: str,
    job_id: str,
    index: int,
    dispatch_reduce: Callable[[str], None],
    transient: tuple[type[BaseException], ...] = (),
) -> None:
    """Run a shard and dispatch the reduction when it was the last one.

    Exceptions of the ``transient`` types propagate untouched (the caller retries); any other
    error is recorded on the job, which fails with the reason, and re-raised.
    """
    try:
        complete = run_shard(url, job_id, index)
    except transient:
        raise
    except Exception as exc:  # record why: a failed job never hangs
        log.exception("job %s shard %s failed", job_id, index)
        fail_job(url, job_id, f"shard {index}: {type(exc).__name__}: {exc}")
        raise
    if complete:
        # a failure to dispatch is not the job's failure: it stays 'reducing' and is resumed
        dispatch_reduce(job_id)


def execute_reduce(
    url: str,
    job_id: str,
    transient: tuple[type[BaseException], ...] = (),
    on_finished: Callable[[str], None] | None = None,
) -> None:
    """Run the reduction; record a deterministic error on the job.

    ``on_finished(job_id)`` runs after the result is stored (also on a redelivery that finds
    it stored): the study hook that dispatches a study's reduction.
    """
    try:
        reduce_job(url, job_id)
    except transient:
        raise
    except Exception as exc:
        log.exception("job %s reduction failed", job_id)
        fail_job(url, job_id, f"reduce: {type(exc).__name__}: {exc}")
        raise
    if on_finished is not None:
        on_finished(job_id)
