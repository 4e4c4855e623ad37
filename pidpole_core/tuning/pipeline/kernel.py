"""The hot path: sample a range of blocks and test every design's stability.

Per block and chunk of samples: the desired polynomial of each pole type gives ``Ki`` and
``Kd`` (shared by the pole type's Kp expressions) and the Kp candidates; the loop polynomial
``Delta = A + Kp Bp + Ki Bi + Kd Bd`` goes through a vectorised Routh test (or the exact-delay
test). A shard keeps per design and block the stable count, the sums of the stable gains and
the packed stable mask. With the compiled kernel and the Padé test (no robustness targets) a
block runs in compiled code from its draws to those results
(:class:`~pidpole_core.tuning.pipeline.compiled.BlockStage`), the same bits.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..._types import AnyArray, BoolArray, ByteArray, DesignKey, FloatArray, IntArray
from ...analysis.delay import exact_stable_params
from ...analysis.loop import LoopPolynomial, loop_polynomial
from ...analysis.stability import _routh_columns
from ...exceptions import OptionError
from ..matching import _apply_printed, _desired_columns, _solve_columns
from ..sampling import block_range, block_samples, block_streams
from ..targets import within_targets
from . import compiled
from .config import DesignConfig
from .shards import ShardResult, _is_sparse

__all__ = ["resolve_kernel", "sample_shard"]

#: Samples evaluated together inside a block; small enough that the working set stays in cache.
_CHUNK = 16384

_ChunkResult = tuple[BoolArray, IntArray, FloatArray]


def _monic(loop: LoopPolynomial) -> LoopPolynomial:
    lead = loop.leading
    return LoopPolynomial(loop.order, loop.A / lead, loop.Bp / lead, loop.Bi / lead, loop.Bd / lead)


def _design_gains(
    config: DesignConfig,
    loop: LoopPolynomial,
    pole_type: str,
    specs: FloatArray,
    kp_from: Sequence[str],
    kernel: str = "numpy",
) -> tuple[dict[str, FloatArray], FloatArray, FloatArray]:
    if kernel == "numba":
        return compiled.block_gains(loop, config.pade_order, pole_type, specs, tuple(kp_from))
    m, zc, wc = specs
    d = _desired_columns(pole_type, m, zc, wc, config.pade_order)
    if config.formulas == "printed":
        d = _apply_printed(pole_type, d, m, zc, wc)
    return _solve_columns(loop, d, tuple(kp_from))


def _stable_sums(
    config: DesignConfig, stable: BoolArray, Kp: FloatArray, Ki: FloatArray, Kd: FloatArray
) -> _ChunkResult:
    idx = np.flatnonzero(stable)
    if config.targets and idx.size:  # robustness targets, decided per sample
        keep = within_targets(config.plant, Kp[idx], Ki[idx], Kd[idx], config.max_ms, config.min_pm)
        stable = stable.copy()
        stable[idx[~keep]] = False
        idx = idx[keep]
    return stable, idx, np.array([Kp[idx].sum(), Ki[idx].sum(), Kd[idx].sum()])


def _stable_chunk(
    config: DesignConfig,
    loop: LoopPolynomial,
    check: LoopPolynomial,
    specs: FloatArray,
    kernel: str = "numpy",
) -> dict[DesignKey, _ChunkResult]:
    """Stability of every design on one chunk of samples: ``(mask, stable indices, sums of the
    stable gains)``."""
    out = {}
    if config.stability == "exact":
        g = config.plant
        for pt in config.pole_types:
            kps, Ki, Kd = _design_gains(config, loop, pt, specs, config.kp_from, kernel)
            for kf, Kp in kps.items():
                stable = exact_stable_params(g.K, g.L, g.omega, g.zeta, Kp, Ki, Kd)
                out[pt, kf] = _stable_sums(config, stable, Kp, Ki, Kd)
        return out
    # the Padé test with the compiled kernel runs whole blocks (_sample_block), never here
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
            out[pt, kf] = _stable_sums(config, stable, Kp, Ki, Kd)
    return out


#: below this many blocks, "auto" keeps numpy unless the compiled kernel is loaded already:
#: loading it (numba and the cached code, ~0.6 s) costs more than it saves on small designs
COMPILED_MIN_BLOCKS = 8


def resolve_kernel(config: DesignConfig, kernel: str = "auto", blocks: int | None = None) -> str:
    """The kernel that runs ``config``: ``"numba"`` (compiled) or ``"numpy"``.

    ``"auto"`` takes the compiled one where it exists (numba importable, the derived formulas;
    the paper's printed formulas keep the numpy path) and pays (``blocks`` of work, at least
    :data:`COMPILED_MIN_BLOCKS`, or its code is loaded in this process already). Both give
    identical results, so the choice is never part of a design's configuration.
    ``PIDPOLE_KERNEL=numpy`` or ``=numba`` overrides "auto".
    """
    if kernel not in ("auto", "numba", "numpy"):
        raise OptionError("kernel", f"must be auto, numba or numpy, got {kernel!r}")
    if kernel == "auto":
        kernel = os.environ.get("PIDPOLE_KERNEL", "auto")
    if kernel == "numpy" or config.formulas != "derived" or not compiled.available():
        return "numpy"
    order = config.stability_pade_order or config.pade_order
    small = blocks is not None and blocks < COMPILED_MIN_BLOCKS
    if kernel == "auto" and small and not compiled.loaded(config.pade_order, order):
        return "numpy"
    return "numba"


#: one block's result per design: the stable count, the gain sums, the packed stable mask and
#: the stable positions when the block is sparse (kept for storage)
_BlockResult = dict[DesignKey, tuple[int, FloatArray, ByteArray, AnyArray | None]]


@dataclass
class _StageOut:
    """The compiled stage's results of a shard's blocks, written in place block by block
    (Python right after a kernel runs on cold caches, and every fresh array costs its page
    faults: the outputs are allocated once and read into designs at the end): per block,
    pole type and Kp candidate the stable count, gain sums and packed mask, and the stable
    positions of the block's sparse designs (a copy per block and pole type). The blocks'
    generators are seeded at once (seeding after a block's kernel runs on cold caches)."""

    stage: compiled.BlockStage
    streams: list[tuple[np.ndarray, np.ndarray]]
    sizes: list[int]
    counts: IntArray
    sums: FloatArray
    packed: ByteArray
    positions: dict[tuple[int, int], NDArray[np.uint16]]

    @classmethod
    def empty(cls, config: DesignConfig, stage: compiled.BlockStage, blocks: range) -> _StageOut:
        ranges = (block_range(config.samples, b) for b in blocks)
        sizes = [max(stop - start, 0) for start, stop in ranges]  # a block past them is empty
        shape = (len(blocks), len(config.pole_types), len(config.kp_from))
        width = (max(sizes, default=0) + 7) // 8
        return cls(stage, [block_streams(config.seed, b) for b in blocks], sizes,
                   np.empty(shape, np.int64), np.empty((*shape, 3)),
                   np.empty((*shape, width), np.uint8), {})  # fmt: skip

    def run(self, config: DesignConfig, i: int) -> None:
        """The shard's ``i``-th block through the stage: draws, stability and reduction."""
        size, stage = self.sizes[i], self.stage
        specs = stage.draw(self.streams[i], size)
        for p, pt in enumerate(config.pole_types):
            pos = stage.run(pt, specs, self.counts[i, p], self.sums[i, p], self.packed[i, p])
            keep = max((n for n in self.counts[i, p].tolist() if _is_sparse(n, size)), default=0)
            if keep:
                self.positions[i, p] = pos[:, :keep].copy()

    def designs(
        self, config: DesignConfig
    ) -> tuple[
        dict[DesignKey, IntArray],
        dict[DesignKey, FloatArray],
        dict[DesignKey, list[ByteArray]],
        dict[DesignKey, list[AnyArray | None]],
    ]:
        """Per design: the blocks' counts, gain sums, packed masks and sparse positions."""
        counts, sums, masks, positions = {}, {}, {}, {}
        widths = [(n + 7) // 8 for n in self.sizes]
        for p, pt in enumerate(config.pole_types):
            for c, kf in enumerate(config.kp_from):
                key = (pt, kf)
                counts[key] = self.counts[:, p, c].copy()
                sums[key] = self.sums[:, p, c].copy()
                masks[key] = [self.packed[i, p, c, :w] for i, w in enumerate(widths)]
                at: list[AnyArray | None] = []
                for i, (n, size) in enumerate(zip(counts[key].tolist(), self.sizes, strict=True)):
                    at.append(self.positions[i, p][c, :n] if 0 < n and _is_sparse(n, size)
                              else None)  # fmt: skip
                positions[key] = at
        return counts, sums, masks, positions


def _sample_block(
    config: DesignConfig, loop: LoopPolynomial, check: LoopPolynomial, block: int, kernel: str
) -> _BlockResult:
    """One block chunk by chunk (the numpy path, the exact-delay test, robustness targets):
    every design's stable count, gain sums (the chunks' sums added in chunk order), packed
    mask and sparse positions."""
    specs = block_samples(config.box, config.seed, block, config.samples)
    size = specs.shape[1]
    stable = {key: np.empty(size, dtype=bool) for key in config.designs}
    at: dict[DesignKey, list[IntArray]] = {key: [] for key in config.designs}
    sums = {key: np.zeros(3) for key in config.designs}
    whole = None
    if kernel == "numba" and config.stability != "exact":
        # the compiled kernel takes the whole block at once; the sums stay per chunk
        order = config.stability_pade_order or config.pade_order
        whole = {
            pt: compiled.block_stability(
                loop, check, config.pade_order, order, pt, specs, config.kp_from
            )
            for pt in config.pole_types
        }
    for lo in range(0, size, _CHUNK):
        if whole is not None:
            hi = lo + _CHUNK
            part = {
                (pt, kf): _stable_sums(config, ok[kf][lo:hi], Kp[lo:hi], Ki[lo:hi], Kd[lo:hi])
                for pt, (ok, kps, Ki, Kd) in whole.items()
                for kf, Kp in kps.items()
            }
        else:
            part = _stable_chunk(config, loop, check, specs[:, lo : lo + _CHUNK], kernel)
        for key, (mask, idx, chunk_sums) in part.items():
            stable[key][lo : lo + _CHUNK] = mask
            at[key].append(idx + lo)
            sums[key] += chunk_sums
    out: _BlockResult = {}
    for key in config.designs:
        positions = np.concatenate(at[key]) if at[key] else np.zeros(0, np.int64)
        n = len(positions)
        sparse = 0 < n and _is_sparse(n, size)
        out[key] = (n, sums[key], np.packbits(stable[key]), positions if sparse else None)
    return out


def sample_shard(
    config: DesignConfig,
    first_block: int,
    last_block: int,
    progress: Callable[[int], None] | None = None,
    kernel: str = "auto",
    threads: int = 1,
) -> ShardResult:
    """Sample blocks ``[first_block, last_block)`` of a design and test every design.

    ``progress(k)`` is called after each block with the number of blocks just finished.
    ``kernel`` (see :func:`resolve_kernel`) and ``threads`` (blocks sampled side by side; the
    compiled kernel and numpy release the GIL) change the speed, never a number: blocks are
    independent and assembled in block order. The result's ``cpu_seconds`` is the CPU time
    of the threads that sampled, so shards run side by side in threads or processes add up to
    the CPU the sampling cost.
    """
    if int(threads) < 1:
        raise OptionError("threads", f"must be >= 1, got {threads}")
    kernel = resolve_kernel(config, kernel, last_block - first_block)
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    order = config.stability_pade_order or config.pade_order
    check = loop if order == config.pade_order else _monic(loop_polynomial(config.plant, order))
    t0 = time.thread_time()
    blocks = range(first_block, last_block)
    staged = None
    if kernel == "numba" and config.stability != "exact" and not config.targets:
        box = config.box
        stage = compiled.BlockStage(loop, check, config.pade_order, order, box.lows, box.widths,
                                    config.kp_from, _CHUNK)  # fmt: skip
        staged = _StageOut.empty(config, stage, blocks)
    cpu = [time.thread_time() - t0]  # loading the compiled code is part of the sampling
    lock = threading.Lock()

    def one(i: int) -> _BlockResult | None:
        t0 = time.thread_time()
        result = None
        if staged is not None:
            staged.run(config, i)
        else:
            result = _sample_block(config, loop, check, first_block + i, kernel)
        with lock:
            cpu[0] += time.thread_time() - t0
            if progress is not None:
                progress(1)
        return result

    if int(threads) == 1 or len(blocks) < 2:
        done = [one(i) for i in range(len(blocks))]
    else:
        with ThreadPoolExecutor(max_workers=int(threads)) as pool:
            done = list(pool.map(one, range(len(blocks))))
    if staged is not None:
        counts, sums, masks, positions = staged.designs(config)
        return ShardResult(first_block, last_block, counts, sums, masks, cpu[0], positions)
    results = [r for r in done if r is not None]
    nb = len(blocks)
    counts = {key: np.zeros(nb, np.int64) for key in config.designs}
    sums = {key: np.zeros((nb, 3)) for key in config.designs}
    masks = {key: [] for key in config.designs}
    positions = {key: [] for key in config.designs}
    for i, result in enumerate(results):
        for key, (count, block_sums, packed, at) in result.items():
            counts[key][i] = count
            sums[key][i] = block_sums
            masks[key].append(packed)
            positions[key].append(at)
    return ShardResult(first_block, last_block, counts, sums, masks, cpu[0], positions)
