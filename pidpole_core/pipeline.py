"""The design pipeline: sample, match, test stability, cluster (method.md §6–9).

Work is split by seeded sample blocks (:mod:`pidpole_core.sampling`). The reduction is itself
split into the same parts, so a distributed service runs almost all of it in parallel:

1. :func:`run_shard` evaluates a contiguous range of blocks and returns, per design (pole
   type x Kp expression) and per block, the stable count, the sums of the stable gains and a
   packed bitmask of the stable samples (``N/8`` bytes per design in memory; stored as uint16
   positions where fewer than 1/16 of a block's samples are stable).
2. :func:`reduction_plan` (serial, cheap) selects per pole type the expression with the most
   stable samples and takes the robust centre from the block sums, added in block order.
3. :func:`summarise_part` (per part, in parallel) regenerates the selected designs' stable
   points of its blocks from the seed and returns their squared distances to the centre, their
   squared deviations per block and the rows the modality check clusters.
4. :func:`finish_reduction` (serial, small) takes the exact medians, the scale, the k-means
   modality check and the measures.

Every quantity is a per-block value merged in block order, or a per-point value whose order
does not matter (medians), so no split of the work changes a result by one bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .centroid import centroid_from_summary, sq_norms, subsample_indices
from .delay import exact_stable_params
from .gains import (
    FORMULAS,
    POLE_TYPES,
    _apply_printed,
    _desired_columns,
    _solve_columns,
    kp_expressions,
)
from .loop import LoopPolynomial, loop_polynomial
from .measures import evaluate
from .plant import SOPTD
from .sampling import PRESETS, DesignSpace, block_range, block_samples, n_blocks, split_blocks
from .stability import _routh_columns

__all__ = [
    "DesignConfig",
    "DesignResult",
    "PartSummary",
    "ReductionPlan",
    "ShardResult",
    "design",
    "finish_reduction",
    "reduce_shards",
    "reduction_plan",
    "run_shard",
    "summarise_part",
]

#: Samples evaluated together inside a block; small enough that the working set stays in cache.
_CHUNK = 16384
#: Kp expressions the paper compares (``lsq`` is opt-in).
DEFAULT_KP_FROM = ("s1", "s2", "s3", "s4")
POINT_COLUMNS = ("m", "zeta_cl", "omega_cl", "Kp", "Ki", "Kd")
#: "pade": Routh on the Padé loop polynomial; "exact": the loop with e^{-Ls} (pidpole_core.delay)
STABILITY_MODES = ("pade", "exact")


@dataclass(frozen=True)
class DesignConfig:
    """Everything that determines a design's result, validated once at the public boundary."""

    plant: SOPTD
    samples: int
    seed: int
    space: DesignSpace = field(default_factory=lambda: PRESETS["stated"])
    pole_types: tuple[str, ...] = POLE_TYPES
    kp_from: tuple[str, ...] = DEFAULT_KP_FROM
    formulas: str = "derived"
    pade_order: int = 3
    eval_pade_order: int | None = None
    random_state: int = 0
    stability: str = "pade"

    def __post_init__(self) -> None:
        if not isinstance(self.plant, SOPTD):
            raise TypeError("plant must be an SOPTD")
        if self.plant.L <= 0:
            raise ValueError("dominant pole placement needs a dead time L > 0")
        for name in ("samples", "seed", "pade_order", "random_state"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.pade_order < 1:
            raise ValueError(f"pade_order must be >= 1, got {self.pade_order}")
        if self.eval_pade_order is not None:
            if isinstance(self.eval_pade_order, bool) or int(self.eval_pade_order) < 1:
                raise ValueError("eval_pade_order must be an integer >= 1")
            object.__setattr__(self, "eval_pade_order", int(self.eval_pade_order))
        if not isinstance(self.space, DesignSpace):
            raise TypeError("space must be a DesignSpace")
        pole_types = _unique_choices("pole_types", self.pole_types, POLE_TYPES)
        kp_from = _unique_choices("kp_from", self.kp_from, kp_expressions(self.pade_order))
        object.__setattr__(self, "pole_types", pole_types)
        object.__setattr__(self, "kp_from", kp_from)
        if self.formulas not in FORMULAS:
            raise ValueError(
                f"formulas must be one of {', '.join(FORMULAS)}; got {self.formulas!r}"
            )
        if self.formulas == "printed" and self.pade_order != 3:
            raise ValueError("formulas='printed' exists only for the paper's design order 3")
        if self.stability not in STABILITY_MODES:
            raise ValueError(
                f"stability must be one of {', '.join(STABILITY_MODES)}; got {self.stability!r}"
            )

    @property
    def stability_order(self) -> int:
        return self.eval_pade_order or self.pade_order

    @property
    def designs(self) -> list[tuple[str, str]]:
        return [(pt, kf) for pt in self.pole_types for kf in self.kp_from]

    def to_dict(self) -> dict:
        return {
            "plant": self.plant.to_dict(),
            "design_space": self.space.to_dict(),
            "samples": self.samples,
            "seed": self.seed,
            "pade_order": self.pade_order,
            "stability_pade_order": self.stability_order,
            "formulas": self.formulas,
            "stability": self.stability,
            "pole_types": list(self.pole_types),
            "kp_from": list(self.kp_from),
        }


def _unique_choices(name: str, values: Iterable[str], allowed: Sequence[str]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = [v.strip() for v in values.split(",") if v.strip()]
    values = tuple(values)
    if not values:
        raise ValueError(f"{name} must name at least one of {', '.join(allowed)}")
    for v in values:
        if v not in allowed:
            raise ValueError(f"{name}: unknown value {v!r}; allowed: {', '.join(allowed)}")
    return tuple(dict.fromkeys(values))


def _block_lengths(samples: int, first: int, last: int) -> list[int]:
    return [int(np.subtract(*block_range(samples, b)[::-1])) for b in range(first, last)]


def _is_sparse(count: int, length: int) -> bool:
    # a block's stable positions as uint16 take less room than its bitmask below 1/16 stable
    return 16 * count < length


@dataclass
class ShardResult:
    """Per-block stable counts, gain sums and packed stable masks of a range of blocks.

    ``block_counts[key]`` (int64) and ``block_sums[key]`` (rows ``Kp, Ki, Kd`` sums) have one
    entry per block; ``masks[key]`` one packed bitmask per block (empty when the result was
    loaded without its masks, :meth:`from_arrays` with ``stats_arrays()`` only).
    """

    first_block: int
    last_block: int
    block_counts: dict[tuple[str, str], np.ndarray]
    block_sums: dict[tuple[str, str], np.ndarray]
    masks: dict[tuple[str, str], list[np.ndarray]]
    seconds: float = 0.0
    #: stable positions of the sparse blocks, kept by :func:`run_shard` for storage
    positions: dict[tuple[str, str], list[np.ndarray | None]] = field(
        default_factory=dict, repr=False
    )

    @property
    def counts(self) -> dict[tuple[str, str], int]:
        return {key: int(c.sum()) for key, c in self.block_counts.items()}

    def stats_arrays(self) -> dict[str, np.ndarray]:
        """The small part: block range, seconds, per-block counts and gain sums."""
        out = {
            "blocks": np.array([self.first_block, self.last_block]),
            "seconds": np.array([self.seconds]),
        }
        for (pt, kf), counts in self.block_counts.items():
            out[f"count/{pt}/{kf}"] = np.asarray(counts, dtype=np.int64)
            out[f"sum/{pt}/{kf}"] = np.asarray(self.block_sums[pt, kf], dtype=float)
        return out

    def mask_arrays(self, samples: int) -> dict[str, np.ndarray]:
        """The masks: dense blocks as packed bits, sparse ones as uint16 stable positions."""
        lengths = _block_lengths(samples, self.first_block, self.last_block)
        out = {}
        for (pt, kf), blocks in self.masks.items():
            counts = self.block_counts[pt, kf]
            known = self.positions.get((pt, kf)) or [None] * len(blocks)
            bits, pos = [], []
            for packed, count, length, at in zip(blocks, counts, lengths, known, strict=True):
                if count == 0:
                    continue
                if _is_sparse(int(count), length):
                    if at is None:
                        at = np.flatnonzero(np.unpackbits(packed, count=length))
                    pos.append(at.astype(np.uint16))
                else:
                    bits.append(packed)
            out[f"bits/{pt}/{kf}"] = np.concatenate(bits) if bits else np.empty(0, np.uint8)
            out[f"pos/{pt}/{kf}"] = np.concatenate(pos) if pos else np.empty(0, np.uint16)
        return out

    def to_arrays(self, samples: int) -> dict[str, np.ndarray]:
        """Flat arrays for storage (``numpy.savez``); inverse of :meth:`from_arrays`."""
        return self.stats_arrays() | self.mask_arrays(samples)

    @classmethod
    def from_arrays(cls, arrays, samples: int) -> ShardResult:
        first, last = (int(v) for v in arrays["blocks"])
        lengths = _block_lengths(samples, first, last)
        counts, sums, masks = {}, {}, {}
        for name in arrays:
            if not name.startswith("count/"):
                continue
            _, pt, kf = name.split("/")
            counts[pt, kf] = np.asarray(arrays[name], dtype=np.int64)
            sums[pt, kf] = np.asarray(arrays[f"sum/{pt}/{kf}"], dtype=float).reshape(-1, 3)
            if f"bits/{pt}/{kf}" in arrays:
                masks[pt, kf] = _decode_masks(
                    counts[pt, kf], lengths, arrays[f"bits/{pt}/{kf}"], arrays[f"pos/{pt}/{kf}"]
                )
            else:
                masks[pt, kf] = []
        return cls(first, last, counts, sums, masks, float(arrays["seconds"][0]))


def _decode_masks(counts, lengths, bits: np.ndarray, pos: np.ndarray) -> list[np.ndarray]:
    out, b, q = [], 0, 0
    for count, length in zip(counts, lengths, strict=True):
        count, nbytes = int(count), -(-length // 8)
        if count == 0:
            out.append(np.zeros(nbytes, np.uint8))
        elif _is_sparse(count, length):
            mask = np.zeros(length, bool)
            mask[pos[q : q + count]] = True
            out.append(np.packbits(mask))
            q += count
        else:
            out.append(np.asarray(bits[b : b + nbytes]))
            b += nbytes
    if b != len(bits) or q != len(pos):
        raise ValueError("stored masks do not match the stored counts")
    return out


def _monic(loop: LoopPolynomial) -> LoopPolynomial:
    lead = loop.leading
    return LoopPolynomial(loop.order, loop.A / lead, loop.Bp / lead, loop.Bi / lead, loop.Bd / lead)


def _design_gains(
    config: DesignConfig,
    loop: LoopPolynomial,
    pole_type: str,
    specs: np.ndarray,
    kp_from: Sequence[str],
):
    m, zc, wc = specs
    d = _desired_columns(pole_type, m, zc, wc, config.pade_order)
    if config.formulas == "printed":
        d = _apply_printed(pole_type, d, m, zc, wc)
    return _solve_columns(loop, d, tuple(kp_from))


def _stable_sums(stable: np.ndarray, Kp, Ki, Kd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    idx = np.flatnonzero(stable)
    return stable, idx, np.array([Kp[idx].sum(), Ki[idx].sum(), Kd[idx].sum()])


def _stable_chunk(
    config: DesignConfig, loop: LoopPolynomial, check: LoopPolynomial, specs: np.ndarray
) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """Stability of every design on one chunk of samples: ``(mask, stable indices, sums of the
    stable gains)`` (the hot path)."""
    out = {}
    if config.stability == "exact":
        g = config.plant
        for pt in config.pole_types:
            kps, Ki, Kd = _design_gains(config, loop, pt, specs, config.kp_from)
            for kf, Kp in kps.items():
                stable = exact_stable_params(g.K, g.L, g.omega, g.zeta, Kp, Ki, Kd)
                out[pt, kf] = _stable_sums(stable, Kp, Ki, Kd)
        return out
    n = check.degree
    live = [j for j in range(n + 1) if check.Bp[j] != 0.0]
    for pt in config.pole_types:
        kps, Ki, Kd = _design_gains(config, loop, pt, specs, config.kp_from)
        # Ki, Kd are shared by the pole type's Kp expressions: build their part once.
        base = [check.A[j] + Ki * check.Bi[j] + Kd * check.Bd[j] for j in range(n + 1)]
        base[n] = np.ones_like(Ki)
        finite = np.isfinite(Ki) & np.isfinite(Kd)
        for kf, Kp in kps.items():
            cols = list(base)
            for j in live:
                col = Kp * check.Bp[j]
                col += base[j]
                cols[j] = col
            stable = _routh_columns(cols, monic=True) & finite & np.isfinite(Kp)
            out[pt, kf] = _stable_sums(stable, Kp, Ki, Kd)
    return out


def run_shard(
    config: DesignConfig,
    first_block: int,
    last_block: int,
    progress: Callable[[int], None] | None = None,
) -> ShardResult:
    """Evaluate blocks ``[first_block, last_block)`` of a design.

    ``progress(k)`` is called after each block with the number of blocks just finished.
    """
    t0 = time.perf_counter()
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    check = (
        loop
        if config.stability_order == config.pade_order
        else _monic(loop_polynomial(config.plant, config.stability_order))
    )
    nb = max(last_block - first_block, 0)
    counts = {key: np.zeros(nb, np.int64) for key in config.designs}
    sums = {key: np.zeros((nb, 3)) for key in config.designs}
    masks: dict[tuple[str, str], list[np.ndarray]] = {key: [] for key in config.designs}
    positions: dict[tuple[str, str], list] = {key: [] for key in config.designs}
    for i, block in enumerate(range(first_block, last_block)):
        specs = block_samples(config.space, config.seed, block, config.samples)
        size = specs.shape[1]
        stable = {key: np.empty(size, dtype=bool) for key in config.designs}
        at = {key: [] for key in config.designs}
        for lo in range(0, size, _CHUNK):
            part = _stable_chunk(config, loop, check, specs[:, lo : lo + _CHUNK])
            for key, (mask, idx, chunk_sums) in part.items():
                stable[key][lo : lo + _CHUNK] = mask
                at[key].append(idx + lo)
                sums[key][i] += chunk_sums  # chunks of a block in a fixed order
        for key, mask in stable.items():
            count = counts[key][i] = sum(len(idx) for idx in at[key])
            masks[key].append(np.packbits(mask))
            sparse = 0 < count and _is_sparse(int(count), size)
            positions[key].append(np.concatenate(at[key]) if sparse else None)
        if progress is not None:
            progress(1)
    seconds = time.perf_counter() - t0
    return ShardResult(first_block, last_block, counts, sums, masks, seconds, positions)


def _in_block_order(config: DesignConfig, parts: Sequence, what: str) -> list:
    """``parts`` (with ``first_block``/``last_block``) sorted; they must tile every block."""
    parts = sorted(parts, key=lambda p: p.first_block)
    expected = 0
    for part in parts:
        if part.first_block != expected:
            raise ValueError(f"{what} do not tile the blocks: gap or overlap at block {expected}")
        expected = part.last_block
    if expected != n_blocks(config.samples):
        raise ValueError(f"{what} cover {expected} of {n_blocks(config.samples)} blocks")
    return parts


def _merge(config: DesignConfig, shards: Sequence[ShardResult]) -> ShardResult:
    shards = _in_block_order(config, shards, "shards")
    expected = shards[-1].last_block
    counts = {key: np.concatenate([s.block_counts[key] for s in shards]) for key in config.designs}
    sums = {key: np.vstack([s.block_sums[key] for s in shards]) for key in config.designs}
    masks = {key: [b for s in shards for b in s.masks[key]] for key in config.designs}
    return ShardResult(0, expected, counts, sums, masks, sum(s.seconds for s in shards))


def _block_points(config: DesignConfig, masks, first_block: int, last_block: int):
    """Yield ``(block, key, rows)`` for the stable points of the designs in ``masks`` (one
    packed mask per block of ``[first_block, last_block)``), rows ``(n, 6)`` in sample order.
    The samples of a block are drawn once for all designs: drawing them is most of the cost."""
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    for i, block in enumerate(range(first_block, last_block)):
        start, stop = block_range(config.samples, block)
        unpacked = {
            key: np.unpackbits(m[i], count=stop - start).view(bool) for key, m in masks.items()
        }
        if not any(u.any() for u in unpacked.values()):
            continue
        specs = block_samples(config.space, config.seed, block, config.samples)
        for (pt, kf), mask in unpacked.items():
            if mask.any():
                sel = specs[:, mask]
                kps, Ki, Kd = _design_gains(config, loop, pt, sel, (kf,))
                yield block, (pt, kf), np.vstack([sel, kps[kf], Ki, Kd]).T


def stable_points_many(
    config: DesignConfig, masks: dict[tuple[str, str], Sequence[np.ndarray]]
) -> dict[tuple[str, str], np.ndarray]:
    """Regenerate the stable points of several designs in one pass over the blocks.

    Returns arrays ``(n, 6)`` with columns POINT_COLUMNS, in sample order.
    """
    parts: dict[tuple[str, str], list[np.ndarray]] = {key: [] for key in masks}
    for _, key, rows in _block_points(config, masks, 0, n_blocks(config.samples)):
        parts[key].append(rows)
    return {key: np.vstack(p) if p else np.empty((0, 6)) for key, p in parts.items()}


def stable_points(
    config: DesignConfig, masks: Sequence[np.ndarray], pole_type: str, kp_from: str
) -> np.ndarray:
    """Regenerate the stable points of one design: array ``(n, 6)``, columns POINT_COLUMNS."""
    return stable_points_many(config, {(pole_type, kp_from): masks})[pole_type, kp_from]


@dataclass
class DesignResult:
    """Result of :func:`design`; ``to_dict()`` gives the documented JSON document."""

    config: DesignConfig
    counts: dict[tuple[str, str], int]
    selected: dict[str, str | None]
    robust: dict[str, dict | None]
    timing: dict[str, float]
    masks: dict[tuple[str, str], list[np.ndarray]] = field(repr=False)
    #: points already regenerated (read-only arrays): redrawing the samples is the cost
    points: dict[tuple[str, str], np.ndarray] = field(default_factory=dict, repr=False)

    def volume_fraction(self, pole_type: str, kp_from: str) -> float:
        return self.counts[pole_type, kp_from] / self.config.samples

    def stable_points(self, pole_type: str, kp_from: str | None = None) -> np.ndarray:
        """Stable ``(m, zeta_cl, omega_cl, Kp, Ki, Kd)`` rows of a design, in sample order
        (a read-only array, regenerated from the seed on first use)."""
        kp_from = kp_from or self.selected[pole_type]
        if kp_from is None:
            return np.empty((0, 6))
        key = (pole_type, kp_from)
        if key not in self.points:
            pts = stable_points(self.config, self.masks[key], pole_type, kp_from)
            pts.flags.writeable = False
            self.points[key] = pts
        return self.points[key]

    def to_dict(self) -> dict:
        cfg = self.config
        doc = cfg.to_dict()
        doc["plant"] = cfg.plant.to_dict()
        doc["counts"] = {
            pt: {kf: int(self.counts[pt, kf]) for kf in cfg.kp_from} for pt in cfg.pole_types
        }
        doc["volume_fraction"] = {
            pt: {kf: self.counts[pt, kf] / cfg.samples for kf in cfg.kp_from}
            for pt in cfg.pole_types
        }
        doc["selected"] = dict(self.selected)
        doc["robust"] = {pt: self.robust[pt] for pt in cfg.pole_types}
        doc["timing"] = dict(self.timing)
        return doc


@dataclass
class ReductionPlan:
    """What every part of the reduction needs: the selected expression per pole type, its
    stable count, the robust centre, each block's first stable index and the modality
    subsample's indices (in draw order). ``to_dict``/``from_dict`` round-trip exactly (JSON)."""

    selected: dict[str, str | None]
    n_stable: dict[str, int]
    centre: dict[str, np.ndarray]
    block_offsets: dict[str, np.ndarray]
    subsample: dict[str, np.ndarray]
    seconds: float = 0.0

    def to_dict(self) -> dict:
        live = [pt for pt, kf in self.selected.items() if kf is not None]
        return {
            "selected": dict(self.selected),
            "n_stable": {pt: int(self.n_stable[pt]) for pt in live},
            "centre": {pt: [float(v) for v in self.centre[pt]] for pt in live},
            "block_offsets": {pt: self.block_offsets[pt].tolist() for pt in live},
            "subsample": {pt: self.subsample[pt].tolist() for pt in live},
            "seconds": self.seconds,
        }

    @classmethod
    def from_dict(cls, d: dict) -> ReductionPlan:
        return cls(
            selected=dict(d["selected"]),
            n_stable={pt: int(v) for pt, v in d["n_stable"].items()},
            centre={pt: np.array(v, dtype=float) for pt, v in d["centre"].items()},
            block_offsets={pt: np.array(v, np.int64) for pt, v in d["block_offsets"].items()},
            subsample={pt: np.array(v, np.int64) for pt, v in d["subsample"].items()},
            seconds=float(d["seconds"]),
        )

    @property
    def designs(self) -> dict[str, str]:
        return {pt: kf for pt, kf in self.selected.items() if kf is not None}


def reduction_plan(config: DesignConfig, stats: ShardResult) -> ReductionPlan:
    """Select the expressions and place the centres from merged per-block statistics (the
    shards' ``stats_arrays``; no masks needed)."""
    t0 = time.perf_counter()
    selected: dict[str, str | None] = {}
    n_stable, centre, offsets, subsample = {}, {}, {}, {}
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
    return ReductionPlan(selected, n_stable, centre, offsets, subsample, time.perf_counter() - t0)


@dataclass
class PartSummary:
    """One part's contribution to the reduction, per selected pole type: squared distances of
    its stable gains to the centre (sample order), per-block column sums of squared deviations
    and the modality subsample rows it holds, with their global stable indices."""

    first_block: int
    last_block: int
    d2: dict[str, np.ndarray]
    sq_dev: dict[str, np.ndarray]
    sub_index: dict[str, np.ndarray]
    sub_rows: dict[str, np.ndarray]
    seconds: float = 0.0
    #: the regenerated rows ``(n, 6)`` when asked for (in-process designs keep them)
    points: dict[tuple[str, str], np.ndarray] | None = None

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {
            "blocks": np.array([self.first_block, self.last_block]),
            "seconds": np.array([self.seconds]),
        }
        for pt in self.d2:
            out[f"d2/{pt}"] = self.d2[pt]
            out[f"sq_dev/{pt}"] = self.sq_dev[pt]
            out[f"sub_index/{pt}"] = self.sub_index[pt]
            out[f"sub_rows/{pt}"] = self.sub_rows[pt]
        return out

    @classmethod
    def from_arrays(cls, arrays) -> PartSummary:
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


def summarise_part(
    config: DesignConfig,
    plan: ReductionPlan,
    masks: dict[str, Sequence[np.ndarray]],
    first_block: int,
    last_block: int,
    keep_points: bool = False,
) -> PartSummary:
    """Regenerate the selected designs' stable points of blocks ``[first_block, last_block)``
    and summarise them against the plan's centres.

    ``masks[pole_type]`` holds the selected design's packed mask of each of those blocks.
    """
    t0 = time.perf_counter()
    designs = plan.designs
    nb = last_block - first_block
    d2 = {pt: [] for pt in designs}
    sq_dev = {pt: np.zeros((nb, 3)) for pt in designs}
    sub_index = {pt: [] for pt in designs}
    sub_rows = {pt: [] for pt in designs}
    rows_of = {pt: [] for pt in designs}
    wanted = {pt: np.sort(plan.subsample[pt]) for pt in designs}
    keyed = {(pt, kf): masks[pt] for pt, kf in designs.items()}
    for block, (pt, _), rows in _block_points(config, keyed, first_block, last_block):
        gains = rows[:, 3:]
        centre = plan.centre[pt]
        dev = gains - centre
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

    def cat(parts, shape, dtype=float):
        return np.concatenate(parts) if parts else np.empty(shape, dtype)

    points = None
    if keep_points:
        points = {(pt, kf): cat(rows_of[pt], (0, 6)) for pt, kf in designs.items()}
    return PartSummary(
        first_block,
        last_block,
        {pt: cat(d2[pt], 0) for pt in designs},
        sq_dev,
        {pt: cat(sub_index[pt], 0, np.int64) for pt in designs},
        {pt: cat(sub_rows[pt], (0, 3)) for pt in designs},
        time.perf_counter() - t0,
        points,
    )


def finish_reduction(
    config: DesignConfig,
    plan: ReductionPlan,
    stats: ShardResult,
    summaries: Sequence[PartSummary],
    points_of: Callable[[str], np.ndarray] | None = None,
) -> DesignResult:
    """Medians, scale, modality and measures from the parts' summaries: the design result.

    ``stats`` are the merged shard statistics (its masks may be empty); ``points_of(pt)``
    returns the selected design's stable rows ``(n, 6)`` and is called only for a multimodal
    stable set. Without it the points the summaries kept are used, else the masks in
    ``stats``.
    """
    t0 = time.perf_counter()
    summaries = _in_block_order(config, summaries, "summaries")
    points = {}  # the regenerated rows the summaries kept (in-process designs)
    for part in summaries:
        for key, rows in (part.points or {}).items():
            points.setdefault(key, []).append(rows)
    points = {key: np.vstack(rows) for key, rows in points.items()}
    for rows in points.values():
        rows.flags.writeable = False
    if points_of is None:

        def points_of(pt: str) -> np.ndarray:
            key = (pt, plan.selected[pt])
            if key in points:
                return points[key]
            return stable_points(config, stats.masks[key], *key)

    robust: dict[str, dict | None] = {}
    for pt in config.pole_types:
        if plan.selected[pt] is None:
            robust[pt] = None
            continue
        n, centre = plan.n_stable[pt], plan.centre[pt]
        d2 = np.concatenate([part.d2[pt] for part in summaries])
        if d2.shape[0] != n:
            raise ValueError(f"{pt}: summaries hold {d2.shape[0]} of {n} stable points")
        # per-block sums in block order: the same bits whatever the split
        scale = np.sqrt(np.sum(np.vstack([part.sq_dev[pt] for part in summaries]), axis=0) / n)
        index = np.concatenate([part.sub_index[pt] for part in summaries])
        rows = np.vstack([part.sub_rows[pt] for part in summaries])
        if index.shape[0] != plan.subsample[pt].shape[0]:
            raise ValueError(f"{pt}: summaries hold {index.shape[0]} subsample rows")
        sub = rows[np.searchsorted(index, plan.subsample[pt])]
        robust[pt] = centroid_from_summary(
            n,
            centre,
            d2,
            scale,
            sub,
            lambda pt=pt: points_of(pt)[:, 3:],
            random_state=config.random_state,
        )
        gains = (robust[pt]["Kp"], robust[pt]["Ki"], robust[pt]["Kd"])
        ev = evaluate(config.plant, gains, pade_order=config.pade_order)
        robust[pt]["measures"] = {"stable": ev.stable, **ev.measures, "exact": ev.exact}
    clustering = plan.seconds + sum(p.seconds for p in summaries) + time.perf_counter() - t0
    timing = {
        "sampling_s": stats.seconds,
        "clustering_s": clustering,
        "total_s": stats.seconds + clustering,
    }
    return DesignResult(config, stats.counts, plan.selected, robust, timing, stats.masks, points)


def reduce_shards(config: DesignConfig, shards: Sequence[ShardResult]) -> DesignResult:
    """The whole deterministic reduction in one process: plan, one summary per shard, finish.

    The distributed service runs the same three steps, the summaries in parallel.
    """
    merged = _merge(config, shards)
    plan = reduction_plan(config, merged)
    summaries = []
    for shard in sorted(shards, key=lambda s: s.first_block):
        a, b = shard.first_block, shard.last_block
        masks = {pt: merged.masks[pt, kf][a:b] for pt, kf in plan.designs.items()}
        summaries.append(summarise_part(config, plan, masks, a, b, keep_points=True))
    return finish_reduction(config, plan, merged, summaries)


def design(
    plant: SOPTD,
    samples: int,
    seed: int,
    *,
    space: DesignSpace | None = None,
    preset: str | None = None,
    pole_types: Sequence[str] = POLE_TYPES,
    kp_from: Sequence[str] = DEFAULT_KP_FROM,
    formulas: str = "derived",
    pade_order: int = 3,
    eval_pade_order: int | None = None,
    shards: int = 1,
    random_state: int = 0,
    stability: str = "pade",
    progress: Callable[[int, int], None] | None = None,
) -> DesignResult:
    """Robust PID design for ``plant`` by Monte Carlo dominant pole placement.

    Parameters
    ----------
    plant : SOPTD
        The process (``L > 0``).
    samples, seed : int
        Number of Monte Carlo samples of ``(m, zeta_cl, omega_cl)`` and their seed.
    space, preset : DesignSpace or str, optional
        The sampled box; ``preset`` is ``"stated"`` (default) or ``"published"``. Give one.
    pole_types, kp_from : sequence of str
        Designs to evaluate: pole types x Kp expressions (default 3 x 4 = 12).
    formulas : {"derived", "printed"}
        Coefficient-matching variant (method.md §6).
    pade_order, eval_pade_order : int
        Design order of the Padé model and the order used for the stability test
        (default: the design order).
    shards : int
        Evaluate the blocks in this many parts one after another; never changes the result.
    random_state : int
        Seed of the clustering (k-means restarts, silhouette subsample).
    stability : {"pade", "exact"}
        Count a sample as stable by Routh on the Padé loop (default, the paper's convention) or
        with the exact delay (argument principle, :func:`pidpole_core.delay.exact_stable`).
    progress : callable, optional
        ``progress(blocks_done, blocks_total)`` after each block.

    Returns
    -------
    DesignResult

    Examples
    --------
    >>> from pidpole_core import test_bench
    >>> res = design(test_bench()["G5"], samples=20000, seed=1, preset="published")
    >>> doc = res.to_dict()
    >>> sorted(doc["counts"]) == ["complex", "mixed", "real"]
    True
    >>> res.selected["real"] in ("s1", "s2", "s3", "s4")
    True
    """
    if space is not None and preset is not None:
        raise ValueError("give either space or preset, not both")
    if space is None:
        space = DesignSpace.preset(preset or "stated")
    config = DesignConfig(
        plant=plant,
        samples=samples,
        seed=seed,
        space=space,
        pole_types=tuple(pole_types) if not isinstance(pole_types, str) else pole_types,
        kp_from=tuple(kp_from) if not isinstance(kp_from, str) else kp_from,
        formulas=formulas,
        pade_order=pade_order,
        eval_pade_order=eval_pade_order,
        random_state=random_state,
        stability=stability,
    )
    total = n_blocks(config.samples)
    done = 0

    def tick(k: int) -> None:
        nonlocal done
        done += k
        if progress is not None:
            progress(done, total)

    results = [run_shard(config, a, b, tick) for a, b in split_blocks(config.samples, shards)]
    return reduce_shards(config, results)
