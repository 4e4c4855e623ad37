"""Job orchestration shared by the API, the embedded executor and the Celery workers.

A job is split into shards of whole sample blocks, so its result does not depend on the split.
Every step takes IDs and reads what it needs from the database:

* :func:`run_shard` computes one shard and stores its packed stable masks. It is idempotent:
  a shard already done is never recomputed, and the (job, index) key is unique, so a
  redelivered task never duplicates points.
* When every shard of the job is done, the caller dispatches :func:`reduce_job`. It plans the
  reduction from the shards' small statistics (selection, centres) and dispatches one
  :func:`summarise_shard` per shard: these regenerate the selected stable points of their own
  shard and summarise them, in parallel on the sampling workers. When the last summary is
  stored, :func:`reduce_job` runs again and finishes (medians, modality, measures).
* Every step is idempotent (the result's primary key is the job id), and a task that finds its
  work already done sends the next step again, so a redelivered or retried task never leaves a
  job waiting for a message that was lost.
"""

from __future__ import annotations

import functools
import io
import logging
import time
import zlib
from collections.abc import Callable

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from pidpole_core import SOPTD, DesignConfig, DesignSpace
from pidpole_core.pipeline import (
    PartSummary,
    ReductionPlan,
    ShardResult,
    _merge,
    finish_reduction,
    reduction_plan,
    stable_points,
    summarise_part,
)
from pidpole_core.pipeline import run_shard as compute_shard
from pidpole_core.sampling import BLOCK_SIZE, PRESETS, n_blocks
from pidpole_core.serialize import jsonable

from .db import session_scope
from .models import ACTIVE, FINISHED, Job, Result, Shard, Study, end_run, utcnow
from .schemas import JobIn

log = logging.getLogger("pidpole.jobs")


class JobError(ValueError):
    """A request that cannot become a job; ``field`` names the offending input."""

    def __init__(self, field: tuple[str, ...], message: str):
        super().__init__(message)
        self.field = field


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
    # no compression: sparse masks are stored as positions already (pidpole_core.pipeline),
    # and zlib cost 18 ms per 1M-sample shard to save a quarter of the bytes
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _unpack(blob: bytes, keep: Callable[[str], bool] | None = None) -> dict:
    """The arrays of a blob (those whose name ``keep`` accepts: the rest is never read)."""
    if not blob.startswith(b"PK"):  # stored before revision 0003: zlib-compressed
        blob = zlib.decompress(blob)
    with np.load(io.BytesIO(blob)) as z:
        return {k: z[k] for k in z.files if keep is None or keep(k)}


def _legacy_shard(arrays: dict, samples: int) -> ShardResult:
    """A shard stored before revision 0003 (whole packed masks, one count per design)."""
    first, last = (int(v) for v in arrays["blocks"])
    lengths = [min(BLOCK_SIZE, samples - b * BLOCK_SIZE) for b in range(first, last)]
    cuts = np.cumsum([-(-n // 8) for n in lengths])[:-1]
    counts, sums, masks = {}, {}, {}
    for name in arrays:
        if name.startswith("mask/"):
            _, pt, kf = name.split("/")
            blocks = np.split(np.asarray(arrays[name]), cuts) if lengths else []
            masks[pt, kf] = blocks
            counts[pt, kf] = np.array(
                [np.unpackbits(m, count=n).sum() for m, n in zip(blocks, lengths, strict=True)],
                np.int64,
            )
            sums[pt, kf] = np.full((len(lengths), 3), np.nan)  # not stored: never needed again
    return ShardResult(first, last, counts, sums, masks, float(arrays["seconds"][0]))


def _shard_result(
    shard: Shard, samples: int, masks: bool = True, designs: dict[str, str] | None = None
) -> ShardResult:
    """A stored shard; ``designs`` (pole type -> Kp expression): decode only their masks."""
    if shard.stats is None:  # the old format: masks and counts in one compressed blob
        return _legacy_shard(_unpack(shard.blob), samples)
    arrays = _unpack(shard.stats)
    if masks:
        wanted = None if designs is None else {f"{pt}/{kf}" for pt, kf in designs.items()}
        arrays |= _unpack(
            shard.blob, None if wanted is None else lambda k: k.split("/", 1)[1] in wanted
        )
    return ShardResult.from_arrays(arrays, samples)


def _start_job(s: Session, job: Job) -> None:
    # conditional transitions: a concurrent cancellation is never overwritten
    s.execute(
        update(Job)
        .where(Job.id == job.id, Job.status == "queued")
        .values(status="running", started_at=utcnow())
    )
    if job.study_id is not None:  # the study runs from its first shard on
        s.execute(
            update(Study)
            .where(Study.id == job.study_id, Study.status == "queued")
            .values(status="running", started_at=utcnow())
        )


def run_shard(url: str, job_id: str, index: int) -> bool:
    """Compute shard ``index`` of ``job_id`` unless it is done or the job is finished.

    Returns True when the caller should dispatch the reduction: this shard completed the job,
    or it had been done already and the job still waits for its plan (the earlier delivery
    may have died before dispatching; a duplicate reduction is harmless).
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED:
            return False
        shard = s.execute(
            select(Shard).where(Shard.job_id == job_id, Shard.index == index)
        ).scalar_one()
        already = shard.status == "done"
        if not already:
            _start_job(s, job)
            shard.attempts += 1
            cfg = config_from_dict(job.config)
            first, last = shard.first_block, shard.last_block
    if not already:
        t0 = time.perf_counter()
        result = compute_shard(cfg, first, last)
        blob, stats = _pack(result.mask_arrays(cfg.samples)), _pack(result.stats_arrays())
        with session_scope(url) as s:
            # conditional update: a concurrent duplicate of this task cannot store twice
            s.execute(
                update(Shard)
                .where(Shard.job_id == job_id, Shard.index == index, Shard.status != "done")
                .values(status="done", blob=blob, stats=stats, seconds=time.perf_counter() - t0)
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
            .where(Job.id == job_id, Job.status.in_(("queued", "running")), Job.n_shards == done)
            .values(status="reducing")
        )
        if claimed.rowcount == 1:
            return True
        job = s.get(Job, job_id)
        return already and job is not None and job.status == "reducing" and job.plan is None


def _shards(s: Session, job_id: str) -> list[Shard]:
    # the blobs load on first access: the plan and the final step never read the masks
    query = (
        select(Shard)
        .where(Shard.job_id == job_id)
        .order_by(Shard.index)
        .options(defer(Shard.blob), defer(Shard.summary))
    )
    return list(s.execute(query).scalars())


def load_shards(s: Session, job: Job, masks: bool = True):
    """The job's configuration and its shard results (without masks: statistics only)."""
    cfg = config_from_dict(job.config)
    shards = _shards(s, job.id)
    if any(sh.status != "done" for sh in shards):
        raise RuntimeError("not every shard is done")
    return cfg, [_shard_result(sh, cfg.samples, masks) for sh in shards]


def summarise_shard(url: str, job_id: str, index: int) -> bool:
    """Compute shard ``index``'s part of the reduction unless it is stored.

    Returns True when the caller should dispatch the final reduction (this summary was the
    last, or it was stored already and the final step has not stored the result).
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status in FINISHED or job.plan is None:
            return False
        shard = s.execute(
            select(Shard).where(Shard.job_id == job_id, Shard.index == index)
        ).scalar_one()
        already = shard.summary is not None
        if not already:
            cfg = config_from_dict(job.config)
            plan = ReductionPlan.from_dict(job.plan)
            result = _shard_result(shard, cfg.samples, designs=plan.designs)
    if not already:
        masks = {pt: result.masks[pt, kf] for pt, kf in plan.designs.items()}
        part = summarise_part(cfg, plan, masks, result.first_block, result.last_block)
        blob = _pack(part.to_arrays())
        with session_scope(url) as s:
            s.execute(
                update(Shard)
                .where(Shard.job_id == job_id, Shard.index == index, Shard.summary.is_(None))
                .values(summary=blob)
            )
    with session_scope(url) as s:
        done = s.execute(
            select(func.count())
            .select_from(Shard)
            .where(Shard.job_id == job_id, Shard.summary.is_not(None))
        ).scalar_one()
        claimed = s.execute(
            update(Job)
            .where(
                Job.id == job_id,
                Job.status == "reducing",
                Job.reduce_stage == "summarising",
                Job.n_shards == done,
            )
            .values(reduce_stage="final")
        )
        if claimed.rowcount == 1:
            return True
        if not already:
            return False
        stage = s.execute(select(Job.reduce_stage).where(Job.id == job_id)).scalar_one_or_none()
        stored = s.execute(select(Result.job_id).where(Result.job_id == job_id)).first()
        return stage == "final" and stored is None


def reduce_job(url: str, job_id: str, dispatch_summaries: Callable[[str, list[int]], None]) -> bool:
    """Advance the reduction of a job whose shards are done (idempotent).

    Without a plan: plan it and dispatch every shard's summary. With missing summaries:
    dispatch those. With all of them: finish, store the result and the job's success.
    Returns True when the job has its result.
    """
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        if job is None or job.result is not None:
            return job is not None
        if job.status in FINISHED:
            return False
        cfg = config_from_dict(job.config)
        if job.plan is None:
            _, parts = load_shards(s, job, masks=False)
            plan = reduction_plan(cfg, _merge(cfg, parts))
            # a concurrent duplicate computes the same plan: writing it twice is harmless
            s.execute(
                update(Job)
                .where(Job.id == job_id, Job.status.in_(ACTIVE))
                .values(
                    status="reducing", plan=jsonable(plan.to_dict()), reduce_stage="summarising"
                )
            )
            todo = list(range(job.n_shards))
        else:
            todo = (
                s.execute(
                    select(Shard.index).where(Shard.job_id == job_id, Shard.summary.is_(None))
                )
                .scalars()
                .all()
            )
    if todo:
        dispatch_summaries(job_id, todo)
        return False
    with session_scope(url) as s:
        job = s.get(Job, job_id)
        plan = ReductionPlan.from_dict(job.plan)
        shards = _shards(s, job_id)
        stats = _merge(cfg, [_shard_result(sh, cfg.samples, masks=False) for sh in shards])
        summaries = [PartSummary.from_arrays(_unpack(sh.summary)) for sh in shards]

    @functools.cache
    def masks() -> dict:  # read once, and only for a multimodal stable set
        with session_scope(url) as s:
            _, parts = load_shards(s, s.get(Job, job_id))
        return _merge(cfg, parts).masks

    def points_of(pt: str) -> np.ndarray:
        kf = plan.selected[pt]
        return stable_points(cfg, masks()[pt, kf], pt, kf)

    doc = jsonable(finish_reduction(cfg, plan, stats, summaries, points_of).to_dict())
    try:
        with session_scope(url) as s:
            job = s.get(Job, job_id)
            if job is None or job.status in FINISHED:
                return job is not None and job.result is not None
            if not end_run(s, Job, job_id, "succeeded"):  # cancelled or failed meanwhile
                return False
            s.add(Result(job_id=job_id, document=doc))
    except IntegrityError:  # a duplicate reduction got there first
        log.info("job %s: result already stored", job_id)
    return True


def _fail_study_of(s: Session, job: Job, why: str) -> None:
    # a study cannot succeed without every one of its designs
    if job.study_id is not None:
        end_run(s, Study, job.study_id, "failed", f"plant {job.study_plant}: {why}")


def fail_job(url: str, job_id: str, message: str) -> None:
    with session_scope(url) as s:
        if end_run(s, Job, job_id, "failed", message):
            _fail_study_of(s, s.get(Job, job_id), message)


def cancel_job(s: Session, job: Job) -> list[str]:
    """Mark the job cancelled; return the task ids of shards that have not run."""
    ended = end_run(s, Job, job.id, "cancelled")
    s.refresh(job)
    if not ended:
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


def run_step(
    step: Callable[[], object],
    what: str,
    of: str,
    fail: Callable[[str], None],
    transient: tuple[type[BaseException], ...],
):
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


def _execute_step(
    step: Callable[[], bool],
    what: str,
    url: str,
    job_id: str,
    dispatch_next: Callable[[str], None],
    transient: tuple[type[BaseException], ...],
) -> None:
    fail = lambda message: fail_job(url, job_id, message)  # noqa: E731
    if run_step(step, what, f"job {job_id}", fail, transient):
        # a failure to dispatch is not the job's failure: it stays active and is resumed
        dispatch_next(job_id)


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
    step = lambda: run_shard(url, job_id, index)  # noqa: E731
    _execute_step(step, f"shard {index}", url, job_id, dispatch_reduce, transient)


def execute_summary(
    url: str,
    job_id: str,
    index: int,
    dispatch_reduce: Callable[[str], None],
    transient: tuple[type[BaseException], ...] = (),
) -> None:
    """Summarise a shard and dispatch the final reduction when it was the last one."""
    step = lambda: summarise_shard(url, job_id, index)  # noqa: E731
    _execute_step(step, f"reduce (shard {index})", url, job_id, dispatch_reduce, transient)


def execute_reduce(
    url: str,
    job_id: str,
    dispatch_summaries: Callable[[str, list[int]], None],
    transient: tuple[type[BaseException], ...] = (),
    on_finished: Callable[[str], None] | None = None,
) -> None:
    """Advance the reduction; record a deterministic error on the job.

    ``on_finished(job_id)`` runs once the result is stored (also on a redelivery that finds
    it stored): the study hook that dispatches a study's reduction.
    """
    step = lambda: reduce_job(url, job_id, dispatch_summaries)  # noqa: E731
    fail = lambda message: fail_job(url, job_id, message)  # noqa: E731
    finished = run_step(step, "reduce", f"job {job_id}", fail, transient)
    if finished and on_finished is not None:
        on_finished(job_id)
