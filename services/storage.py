"""How shard data is stored: npz blobs of the core's arrays, read back as core results."""

from __future__ import annotations

import io
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, defer

from pidpole_core.tuning.pipeline import (
    DesignConfig,
    ShardResult,
    merge_shards,
    page_blocks,
    stable_points,
)
from pidpole_core.tuning.sampling import BLOCK_SIZE

from .models import Job, Shard


def pack(arrays: dict[str, Any]) -> bytes:
    """Arrays as one uncompressed npz blob (sparse masks are positions already, and zlib
    cost 18 ms per 1M-sample shard to save a quarter of the bytes)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def unpack(blob: bytes, keep: Callable[[str], bool] | None = None) -> dict[str, Any]:
    """The arrays of a blob (those whose name ``keep`` accepts: the rest is never read)."""
    if not blob.startswith(b"PK"):  # stored before revision 0003: zlib-compressed
        blob = zlib.decompress(blob)
    with np.load(io.BytesIO(blob)) as z:
        return {k: z[k] for k in z.files if keep is None or keep(k)}


def _legacy_shard(arrays: dict[str, Any], samples: int) -> ShardResult:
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


def shard_result(
    shard: Shard, samples: int, masks: bool = True, designs: dict[str, str] | None = None
) -> ShardResult:
    """A stored shard; ``designs`` (pole type -> Kp expression): decode only their masks."""
    if shard.stats is None:  # the old format: masks and counts in one compressed blob
        assert shard.masks is not None
        return _legacy_shard(unpack(shard.masks), samples)
    arrays = unpack(shard.stats)
    if masks:
        assert shard.masks is not None
        wanted = None if designs is None else {f"{pt}/{kf}" for pt, kf in designs.items()}
        arrays |= unpack(
            shard.masks, None if wanted is None else lambda k: k.split("/", 1)[1] in wanted
        )
    return ShardResult.from_arrays(arrays, samples)


def job_shards(s: Session, job_id: str) -> list[Shard]:
    """The job's shards in order; their masks and summaries load on first access (the plan
    and the final step never read the masks)."""
    query = (
        select(Shard)
        .where(Shard.job_id == job_id)
        .order_by(Shard.index)
        .options(defer(Shard.masks), defer(Shard.summary))
    )
    return list(s.execute(query).scalars())


def load_shards(s: Session, job: Job, masks: bool = True) -> tuple[DesignConfig, list[ShardResult]]:
    """The job's configuration and its shard results (without masks: statistics only)."""
    cfg = DesignConfig.from_dict(job.config)
    shards = job_shards(s, job.id)
    if any(sh.status != "done" for sh in shards):
        raise RuntimeError("not every shard is done")
    return cfg, [shard_result(sh, cfg.samples, masks) for sh in shards]


def load_design(s: Session, job: Job) -> tuple[DesignConfig, ShardResult]:
    """The job's configuration and its shards merged, masks included."""
    cfg, parts = load_shards(s, job)
    return cfg, merge_shards(cfg, parts)


def job_points_page(
    s: Session, job: Job, pole_type: str, kp_from: str, offset: int, limit: int
) -> tuple[int, np.ndarray]:
    """``(total, rows)``: the stable points ``[offset, offset + limit)`` of one design of a
    finished job. Only the blocks holding the page are regenerated, and only their shards'
    masks read: a page costs about its own size, not the whole job's."""
    cfg = DesignConfig.from_dict(job.config)
    shards = job_shards(s, job.id)
    key = (pole_type, kp_from)
    counts = [shard_result(sh, cfg.samples, masks=False).block_counts[key] for sh in shards]
    per_block = np.concatenate(counts) if counts else np.zeros(0, np.int64)
    total = int(per_block.sum())
    first, last, skip = page_blocks(per_block, offset, limit)
    if first == last:
        return total, np.empty((0, 6))
    masks: list[Any] = []
    for sh in shards:
        if sh.last_block <= first or sh.first_block >= last:
            continue
        part = shard_result(sh, cfg.samples, designs={pole_type: kp_from})
        lo, hi = max(first, sh.first_block), min(last, sh.last_block)
        masks += part.masks[key][lo - sh.first_block : hi - sh.first_block]
    rows = stable_points(cfg, masks, pole_type, kp_from, first_block=first)
    return total, rows[skip : skip + limit]
