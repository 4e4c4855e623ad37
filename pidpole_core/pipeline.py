"""The design pipeline: sample, match, test stability, cluster (method.md §6–9).

Work is split by seeded sample blocks (:mod:`pidpole_core.sampling`). A shard evaluates a
contiguous range of blocks and returns, per design (pole type x Kp expression), its stable
count and a packed bitmask of the stable samples: memory is ``N/8`` bytes per design whatever
the stable fraction. The reducer merges shards in block order, selects per pole type the
expression with the most stable samples, regenerates that design's stable points from the seed
and clusters them. Shards are independent, so the result does not depend on the split.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .centroid import robust_centroid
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
    "ShardResult",
    "design",
    "reduce_shards",
    "run_shard",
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


@dataclass
class ShardResult:
    """Stable counts and per-block packed stable masks of one contiguous range of blocks."""

    first_block: int
    last_block: int
    counts: dict[tuple[str, str], int]
    masks: dict[tuple[str, str], list[np.ndarray]]
    seconds: float = 0.0

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat arrays for storage (``numpy.savez``); inverse of :meth:`from_arrays`."""
        out = {
            "blocks": np.array([self.first_block, self.last_block]),
            "seconds": np.array([self.seconds]),
        }
        for (pt, kf), blocks in self.masks.items():
            out[f"mask/{pt}/{kf}"] = np.concatenate(blocks) if blocks else np.empty(0, np.uint8)
            out[f"count/{pt}/{kf}"] = np.array([self.counts[pt, kf]])
        return out

    @classmethod
    def from_arrays(cls, arrays, samples: int) -> ShardResult:
        first, last = (int(v) for v in arrays["blocks"])
        sizes = [(-(-np.subtract(*block_range(samples, b)[::-1]) // 8)) for b in range(first, last)]
        cuts = np.cumsum(sizes)[:-1]
        counts, masks = {}, {}
        for key in arrays:
            if key.startswith("mask/"):
                _, pt, kf = key.split("/")
                masks[pt, kf] = np.split(np.asarray(arrays[key]), cuts) if sizes else []
                counts[pt, kf] = int(arrays[f"count/{pt}/{kf}"][0])
        return cls(first, last, counts, masks, float(arrays["seconds"][0]))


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


def _stable_chunk(
    config: DesignConfig, loop: LoopPolynomial, check: LoopPolynomial, specs: np.ndarray
) -> dict[tuple[str, str], np.ndarray]:
    """Stability of every design on one chunk of samples (the hot path)."""
    out = {}
    if config.stability == "exact":
        g = config.plant
        for pt in config.pole_types:
            kps, Ki, Kd = _design_gains(config, loop, pt, specs, config.kp_from)
            for kf, Kp in kps.items():
                out[pt, kf] = exact_stable_params(g.K, g.L, g.omega, g.zeta, Kp, Ki, Kd)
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
            out[pt, kf] = _routh_columns(cols, monic=True) & finite & np.isfinite(Kp)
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
    counts = dict.fromkeys(config.designs, 0)
    masks: dict[tuple[str, str], list[np.ndarray]] = {key: [] for key in config.designs}
    for block in range(first_block, last_block):
        specs = block_samples(config.space, config.seed, block, config.samples)
        size = specs.shape[1]
        stable = {key: np.empty(size, dtype=bool) for key in config.designs}
        for lo in range(0, size, _CHUNK):
            part = _stable_chunk(config, loop, check, specs[:, lo : lo + _CHUNK])
            for key, mask in part.items():
                stable[key][lo : lo + _CHUNK] = mask
        for key, mask in stable.items():
            counts[key] += int(np.count_nonzero(mask))
            masks[key].append(np.packbits(mask))
        if progress is not None:
            progress(1)
    return ShardResult(first_block, last_block, counts, masks, time.perf_counter() - t0)


def _merge(config: DesignConfig, shards: Sequence[ShardResult]) -> ShardResult:
    shards = sorted(shards, key=lambda s: s.first_block)
    expected = 0
    for s in shards:
        if s.first_block != expected:
            raise ValueError(f"shards do not tile the blocks: gap or overlap at block {expected}")
        expected = s.last_block
    if expected != n_blocks(config.samples):
        raise ValueError(f"shards cover {expected} of {n_blocks(config.samples)} blocks")
    counts = {key: sum(s.counts[key] for s in shards) for key in config.designs}
    masks = {key: [b for s in shards for b in s.masks[key]] for key in config.designs}
    return ShardResult(0, expected, counts, masks, sum(s.seconds for s in shards))


def stable_points_many(
    config: DesignConfig, masks: dict[tuple[str, str], Sequence[np.ndarray]]
) -> dict[tuple[str, str], np.ndarray]:
    """Regenerate the stable points of several designs in one pass over the blocks.

    Returns arrays ``(n, 6)`` with columns POINT_COLUMNS, in sample order. The samples of a
    block are drawn once for all designs: drawing them is most of the cost.
    """
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    parts: dict[tuple[str, str], list[np.ndarray]] = {key: [] for key in masks}
    for block in range(n_blocks(config.samples)):
        start, stop = block_range(config.samples, block)
        unpacked = {
            key: np.unpackbits(m[block], count=stop - start).astype(bool)
            for key, m in masks.items()
        }
        if not any(u.any() for u in unpacked.values()):
            continue
        specs = block_samples(config.space, config.seed, block, config.samples)
        for (pt, kf), mask in unpacked.items():
            if mask.any():
                sel = specs[:, mask]
                kps, Ki, Kd = _design_gains(config, loop, pt, sel, (kf,))
                parts[pt, kf].append(np.vstack([sel, kps[kf], Ki, Kd]).T)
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


def reduce_shards(config: DesignConfig, shards: Sequence[ShardResult]) -> DesignResult:
    """Merge shard results, select expressions, cluster: the deterministic reduction."""
    t0 = time.perf_counter()
    merged = _merge(config, shards)
    selected: dict[str, str | None] = {}
    robust: dict[str, dict | None] = {}
    for pt in config.pole_types:
        best = max(config.kp_from, key=lambda kf: merged.counts[pt, kf])  # first wins ties
        selected[pt] = best if merged.counts[pt, best] > 0 else None
    chosen = {(pt, kf): merged.masks[pt, kf] for pt, kf in selected.items() if kf is not None}
    points = stable_points_many(config, chosen)  # one pass over the samples for all types
    for pts in points.values():
        pts.flags.writeable = False
    for pt in config.pole_types:
        if selected[pt] is None:
            robust[pt] = None
            continue
        pts = points[pt, selected[pt]]
        robust[pt] = robust_centroid(pts[:, 3:], random_state=config.random_state)
        centre = (robust[pt]["Kp"], robust[pt]["Ki"], robust[pt]["Kd"])
        ev = evaluate(config.plant, centre, pade_order=config.pade_order)
        robust[pt]["measures"] = {"stable": ev.stable, **ev.measures, "exact": ev.exact}
    clustering = time.perf_counter() - t0
    timing = {
        "sampling_s": merged.seconds,
        "clustering_s": clustering,
        "total_s": merged.seconds + clustering,
    }
    return DesignResult(config, merged.counts, selected, robust, timing, merged.masks, points)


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
