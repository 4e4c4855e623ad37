"""The reduction protocol: plan, one summary per shard, finish.

1. :func:`reduction_plan` (serial, cheap) selects per pole type the Kp expression with the
   most stable samples and takes the robust centre from the shards' block sums, added in
   block order. It needs no masks.
2. :func:`summarise_shard` (per shard, in parallel) regenerates the selected designs' stable
   points of its blocks from the seed and returns their squared distances to the centre, their
   squared deviations per block and the rows the modality check clusters.
3. :func:`finish_reduction` (serial, small) takes the exact medians, the scale, the k-means
   modality check and the measures.

Every quantity is a per-block value merged in block order, or a per-point value whose order
does not matter (medians), so no split of the work changes a result by one bit.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..._types import AnyArray, ByteArray, DesignKey, FloatArray, IntArray
from ...analysis.measures import evaluate
from ...implement.forms import standard_form
from ..centroid import centroid_from_summary, sq_norms, subsample_indices
from ..recommendation import classical_controllers, design_notes, recommend
from ..targets import within_targets
from .config import DesignConfig
from .points import _block_points, stable_points
from .result import DesignResult
from .shards import ShardResult, in_block_order, merge_shards

__all__ = [
    "ReductionPlan",
    "ShardSummary",
    "finish_reduction",
    "reduce_shards",
    "reduction_plan",
    "summarise_shard",
]


@dataclass
class ReductionPlan:
    """What every step of the reduction needs: the selected expression per pole type, its
    stable count, the robust centre, each block's first stable index and the modality
    subsample's indices (in draw order). ``to_dict``/``from_dict`` round-trip exactly (JSON).
    ``cpu_seconds`` is the planning's CPU time."""

    selected: dict[str, str | None]
    n_stable: dict[str, int]
    centre: dict[str, FloatArray]
    block_offsets: dict[str, IntArray]
    subsample: dict[str, IntArray]
    cpu_seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        live = [pt for pt, kf in self.selected.items() if kf is not None]
        return {
            "selected": dict(self.selected),
            "n_stable": {pt: int(self.n_stable[pt]) for pt in live},
            "centre": {pt: [float(v) for v in self.centre[pt]] for pt in live},
            "block_offsets": {pt: self.block_offsets[pt].tolist() for pt in live},
            "subsample": {pt: self.subsample[pt].tolist() for pt in live},
            "seconds": self.cpu_seconds,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ReductionPlan:
        return cls(
            selected=dict(d["selected"]),
            n_stable={pt: int(v) for pt, v in d["n_stable"].items()},
            centre={pt: np.array(v, dtype=float) for pt, v in d["centre"].items()},
            block_offsets={pt: np.array(v, np.int64) for pt, v in d["block_offsets"].items()},
            subsample={pt: np.array(v, np.int64) for pt, v in d["subsample"].items()},
            cpu_seconds=float(d["seconds"]),
        )

    @property
    def designs(self) -> dict[str, str]:
        """The selected design of each pole type that has one: ``{pole_type: kp_from}``."""
        return {pt: kf for pt, kf in self.selected.items() if kf is not None}


def reduction_plan(config: DesignConfig, stats: ShardResult) -> ReductionPlan:
    """Select the expressions and place the centres from merged per-block statistics (the
    shards' ``stats_arrays``; no masks needed)."""
    t0 = time.thread_time()
    selected: dict[str, str | None] = {}
    n_stable: dict[str, int] = {}
    centre: dict[str, FloatArray] = {}
    offsets: dict[str, IntArray] = {}
    subsample: dict[str, IntArray] = {}
    counts = stats.counts
    for pt in config.pole_types:
        best = max(config.kp_from, key=lambda kf: counts[pt, kf])  # first wins ties
        selected[pt] = best if counts[pt, best] > 0 else None
        if selected[pt] is None:
            continue
        block_counts = stats.block_counts[pt, best]
        n = int(block_counts.sum())
        n_stable[pt] = n
        # the block sums added in block order: the same bits whatever the split
        centre[pt] = np.sum(stats.block_sums[pt, best], axis=0) / n
        offsets[pt] = np.concatenate([[0], np.cumsum(block_counts)[:-1]]).astype(np.int64)
        subsample[pt] = subsample_indices(n, config.random_state).astype(np.int64)
    cpu = time.thread_time() - t0
    return ReductionPlan(selected, n_stable, centre, offsets, subsample, cpu)


@dataclass
class ShardSummary:
    """One shard's contribution to the reduction, per selected pole type: squared distances of
    its stable gains to the centre (sample order), per-block column sums of squared deviations
    and the modality subsample rows it holds, with their global stable indices."""

    first_block: int
    last_block: int
    d2: dict[str, FloatArray]
    sq_dev: dict[str, FloatArray]
    sub_index: dict[str, IntArray]
    sub_rows: dict[str, FloatArray]
    cpu_seconds: float = 0.0
    #: the regenerated rows ``(n, 6)`` when asked for (in-process designs keep them)
    points: dict[DesignKey, FloatArray] | None = None

    def to_arrays(self) -> dict[str, AnyArray]:
        out: dict[str, AnyArray] = {
            "blocks": np.array([self.first_block, self.last_block]),
            "seconds": np.array([self.cpu_seconds]),
        }
        for pt in self.d2:
            out[f"d2/{pt}"] = self.d2[pt]
            out[f"sq_dev/{pt}"] = self.sq_dev[pt]
            out[f"sub_index/{pt}"] = self.sub_index[pt]
            out[f"sub_rows/{pt}"] = self.sub_rows[pt]
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, AnyArray]) -> ShardSummary:
        first, last = (int(v) for v in arrays["blocks"])
        pts = [name.split("/", 1)[1] for name in arrays if name.startswith("d2/")]
        return cls(
            first,
            last,
            {pt: np.asarray(arrays[f"d2/{pt}"]) for pt in pts},
            {pt: np.asarray(arrays[f"sq_dev/{pt}"]).reshape(-1, 3) for pt in pts},
            {pt: np.asarray(arrays[f"sub_index/{pt}"]) for pt in pts},
            {pt: np.asarray(arrays[f"sub_rows/{pt}"]).reshape(-1, 3) for pt in pts},
            float(arrays["seconds"][0]),
        )


def _meets_targets(config: DesignConfig, summary: dict[str, Any]) -> bool:
    kp, ki, kd = (np.array([summary[k]], dtype=float) for k in ("Kp", "Ki", "Kd"))
    ok = within_targets(config.plant, kp, ki, kd, config.max_ms, config.min_pm)
    return bool(ok[0])


def _gains_of(rows_of: Callable[[str], FloatArray], pole_type: str) -> FloatArray:
    return rows_of(pole_type)[:, 3:]


def _cat(parts: Sequence[AnyArray], shape: tuple[int, ...], dtype: type = float) -> AnyArray:
    return np.concatenate(parts) if parts else np.empty(shape, dtype)


def summarise_shard(
    config: DesignConfig,
    plan: ReductionPlan,
    masks: Mapping[str, Sequence[ByteArray]],
    first_block: int,
    last_block: int,
    keep_points: bool = False,
) -> ShardSummary:
    """Regenerate the selected designs' stable points of blocks ``[first_block, last_block)``
    and summarise them against the plan's centres.

    ``masks[pole_type]`` holds the selected design's packed mask of each of those blocks.
    """
    t0 = time.thread_time()
    designs = plan.designs
    nb = last_block - first_block
    d2: dict[str, list[FloatArray]] = {pt: [] for pt in designs}
    sq_dev = {pt: np.zeros((nb, 3)) for pt in designs}
    sub_index: dict[str, list[IntArray]] = {pt: [] for pt in designs}
    sub_rows: dict[str, list[FloatArray]] = {pt: [] for pt in designs}
    rows_of: dict[str, list[FloatArray]] = {pt: [] for pt in designs}
    wanted = {pt: np.sort(plan.subsample[pt]) for pt in designs}
    keyed = {(pt, kf): masks[pt] for pt, kf in designs.items()}
    for block, (pt, _), rows in _block_points(config, keyed, first_block, last_block):
        gains = rows[:, 3:]
        dev = gains - plan.centre[pt]
        d2[pt].append(sq_norms(dev))
        sq_dev[pt][block - first_block] = np.sum(dev * dev, axis=0)
        offset = plan.block_offsets[pt][block]
        lo, hi = np.searchsorted(wanted[pt], [offset, offset + rows.shape[0]])
        if hi > lo:
            idx = wanted[pt][lo:hi]
            sub_index[pt].append(idx)
            sub_rows[pt].append(gains[idx - offset])
        if keep_points:
            rows_of[pt].append(rows)
    points = None
    if keep_points:
        points = {(pt, kf): _cat(rows_of[pt], (0, 6)) for pt, kf in designs.items()}
    return ShardSummary(
        first_block,
        last_block,
        {pt: _cat(d2[pt], (0,)) for pt in designs},
        sq_dev,
        {pt: _cat(sub_index[pt], (0,), np.int64) for pt in designs},
        {pt: _cat(sub_rows[pt], (0, 3)) for pt in designs},
        time.thread_time() - t0,
        points,
    )


def finish_reduction(
    config: DesignConfig,
    plan: ReductionPlan,
    stats: ShardResult,
    summaries: Sequence[ShardSummary],
    points_of: Callable[[str], FloatArray] | None = None,
    *,
    elapsed: Callable[[], float],
    stage: Callable[[str], None] | None = None,
) -> DesignResult:
    """Medians, scale, modality and measures from the shards' summaries: the design result.

    ``stats`` are the merged shard statistics (its masks may be empty); ``points_of(pt)``
    returns the selected design's stable rows ``(n, 6)`` and is called only for a multimodal
    stable set. Without it the points the summaries kept are used, else the masks in
    ``stats``. ``elapsed()`` gives the design's wall time so far (``timing["wall_s"]``);
    ``stage(name)`` is told as the modality check and the measures of each pole type start.
    """
    say = stage or (lambda _name: None)
    t0 = time.thread_time()
    ordered = in_block_order(config, summaries, "summaries")
    kept: dict[DesignKey, list[FloatArray]] = {}  # rows the summaries kept (in-process)
    for part in ordered:
        for key, rows in (part.points or {}).items():
            kept.setdefault(key, []).append(rows)
    points = {key: np.vstack(rows) for key, rows in kept.items()}
    for rows in points.values():
        rows.flags.writeable = False

    def stored_points(pt: str) -> FloatArray:
        kf = plan.designs[pt]
        if (pt, kf) in points:
            return points[pt, kf]
        return stable_points(config, stats.masks[pt, kf], pt, kf)

    rows_of = points_of or stored_points
    robust: dict[str, dict[str, Any] | None] = {}
    for pt in config.pole_types:
        if plan.selected[pt] is None:
            robust[pt] = None
            continue
        n, centre = plan.n_stable[pt], plan.centre[pt]
        d2 = np.concatenate([part.d2[pt] for part in ordered])
        if d2.shape[0] != n:
            raise ValueError(f"{pt}: summaries hold {d2.shape[0]} of {n} stable points")
        # per-block sums in block order: the same bits whatever the split
        scale = np.sqrt(np.sum(np.vstack([part.sq_dev[pt] for part in ordered]), axis=0) / n)
        index = np.concatenate([part.sub_index[pt] for part in ordered])
        sub_rows = np.vstack([part.sub_rows[pt] for part in ordered])
        if index.shape[0] != plan.subsample[pt].shape[0]:
            raise ValueError(f"{pt}: summaries hold {index.shape[0]} subsample rows")
        sub = sub_rows[np.searchsorted(index, plan.subsample[pt])]
        say(f"modality check, {pt} poles")
        summary = centroid_from_summary(
            n,
            centre,
            d2,
            scale,
            sub,
            functools.partial(_gains_of, rows_of, pt),
            random_state=config.random_state,
        )
        summary["robust_source"] = "centroid"
        if config.targets and not _meets_targets(config, summary):
            # the kept set need not be convex: the kept point nearest the centroid
            i = int(np.argmin(d2))
            kp, ki, kd = (float(v) for v in rows_of(pt)[i, 3:])
            summary["centroid"] = {"Kp": summary["Kp"], "Ki": summary["Ki"], "Kd": summary["Kd"]}
            summary.update(Kp=kp, Ki=ki, Kd=kd, robust_source="nearest_kept_point")
        gains = (summary["Kp"], summary["Ki"], summary["Kd"])
        say(f"measures, {pt} poles")
        ev = evaluate(config.plant, gains, pade_order=config.pade_order)
        summary["measures"] = {"stable": ev.stable, **ev.measures, "exact": ev.exact}
        summary["standard"] = standard_form(summary["Kp"], summary["Ki"], summary["Kd"])
        robust[pt] = summary
    say("classical rules and the recommendation")
    classical = classical_controllers(config.plant, pade_order=config.pade_order)
    advice = recommend(robust, classical, max_ms=config.max_ms, min_pm=config.min_pm)
    reduction = plan.cpu_seconds + sum(p.cpu_seconds for p in ordered) + time.thread_time() - t0
    timing = {
        "wall_s": elapsed(),
        "sampling_cpu_s": stats.cpu_seconds,
        "reduction_cpu_s": reduction,
    }
    return DesignResult(
        config,
        stats.counts,
        plan.selected,
        robust,
        timing,
        stats.masks,
        points,
        classical=classical,
        recommended=advice,
        notes=[*([config.scale_note] if config.scale_note else []), *design_notes(config.plant)],
    )


def reduce_shards(
    config: DesignConfig,
    shards: Sequence[ShardResult],
    elapsed: Callable[[], float] | None = None,
    stage: Callable[[str], None] | None = None,
) -> DesignResult:
    """The whole deterministic reduction in one process: plan, one summary per shard, finish.

    The distributed service runs the same three steps, the summaries in parallel.
    ``elapsed()`` is the design's wall time so far (default: since this call); ``stage(name)``
    is told as each step starts (see :func:`finish_reduction`).
    """
    if elapsed is None:
        start = time.perf_counter()

        def elapsed() -> float:
            return time.perf_counter() - start

    merged = merge_shards(config, shards)
    plan = reduction_plan(config, merged)
    if stage is not None:
        stage("summaries")
    summaries = []
    for shard in sorted(shards, key=lambda s: s.first_block):
        a, b = shard.first_block, shard.last_block
        masks = {pt: merged.masks[pt, kf][a:b] for pt, kf in plan.designs.items()}
        summaries.append(summarise_shard(config, plan, masks, a, b, keep_points=True))
    return finish_reduction(config, plan, merged, summaries, elapsed=elapsed, stage=stage)
