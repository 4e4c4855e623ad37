"""Regenerate stable points from the seed and the stored masks (no sample is ever stored)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..._types import ByteArray, DesignKey, FloatArray
from ...analysis.loop import loop_polynomial
from ..sampling import block_range, block_samples, n_blocks
from .config import DesignConfig
from .kernel import _design_gains, _monic, resolve_kernel

__all__ = ["page_blocks", "stable_points", "stable_points_many"]


def _block_points(
    config: DesignConfig,
    masks: Mapping[DesignKey, Sequence[ByteArray]],
    first_block: int,
    last_block: int,
) -> Iterator[tuple[int, DesignKey, FloatArray]]:
    """Yield ``(block, key, rows)`` for the stable points of the designs in ``masks`` (one
    packed mask per block of ``[first_block, last_block)``), rows ``(n, 6)`` in sample order.
    The samples of a block are drawn once for all designs: drawing them is most of the cost."""
    loop = _monic(loop_polynomial(config.plant, config.pade_order))
    # the compiled gains where they pay: the same bits either way
    kernel = resolve_kernel(config, blocks=last_block - first_block)
    for i, block in enumerate(range(first_block, last_block)):
        start, stop = block_range(config.samples, block)
        unpacked = {
            key: np.unpackbits(m[i], count=stop - start).view(bool) for key, m in masks.items()
        }
        if not any(u.any() for u in unpacked.values()):
            continue
        specs = block_samples(config.box, config.seed, block, config.samples)
        for (pt, kf), mask in unpacked.items():
            if mask.any():
                sel = specs[:, mask]
                kps, Ki, Kd = _design_gains(config, loop, pt, sel, (kf,), kernel)
                yield block, (pt, kf), np.vstack([sel, kps[kf], Ki, Kd]).T


def stable_points_many(
    config: DesignConfig, masks: Mapping[DesignKey, Sequence[ByteArray]]
) -> dict[DesignKey, FloatArray]:
    """Regenerate the stable points of several designs in one pass over the blocks.

    Returns arrays ``(n, 6)`` with columns POINT_COLUMNS, in sample order.
    """
    parts: dict[DesignKey, list[FloatArray]] = {key: [] for key in masks}
    for _, key, rows in _block_points(config, masks, 0, n_blocks(config.samples)):
        parts[key].append(rows)
    return {key: np.vstack(p) if p else np.empty((0, 6)) for key, p in parts.items()}


def stable_points(
    config: DesignConfig,
    masks: Sequence[ByteArray],
    pole_type: str,
    kp_from: str,
    first_block: int = 0,
) -> FloatArray:
    """Regenerate the stable points of one design: array ``(n, 6)``, columns POINT_COLUMNS.

    ``masks`` are the packed masks of the blocks ``[first_block, first_block + len(masks))``
    (every block by default): a page of the points needs only the blocks it covers."""
    key = (pole_type, kp_from)
    rows = [
        r for _, _, r in _block_points(config, {key: masks}, first_block, first_block + len(masks))
    ]
    return np.vstack(rows) if rows else np.empty((0, 6))


def page_blocks(block_counts: ArrayLike, offset: int, limit: int) -> tuple[int, int, int]:
    """The blocks ``[first, last)`` holding the stable points ``[offset, offset + limit)`` of a
    design whose blocks hold ``block_counts`` points, and the offset of the page's first point
    among the points of those blocks.

    >>> page_blocks([3, 0, 5, 2], 4, 3)
    (2, 3, 1)
    """
    ends = np.cumsum(np.asarray(block_counts, dtype=np.int64))
    total = int(ends[-1]) if len(ends) else 0
    if limit <= 0 or offset >= total:
        return 0, 0, 0
    first = int(np.searchsorted(ends, offset, side="right"))
    last = int(np.searchsorted(ends, min(offset + limit, total) - 1, side="right")) + 1
    before = int(ends[first - 1]) if first else 0
    return first, last, offset - before
