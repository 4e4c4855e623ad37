"""A shard's result and how it is stored: per-block counts, gain sums and stable masks.

A block's mask is kept as a packed bitmask in memory. For storage a block where fewer than
1/16 of the samples are stable is written as uint16 stable positions (never larger than its
bitmask, or than 2 bytes per stable sample), the others as packed bits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np

from ..._types import AnyArray, ByteArray, DesignKey, FloatArray, IntArray
from ..sampling import block_range, n_blocks
from .config import DesignConfig

__all__ = ["ShardResult", "in_block_order", "merge_shards"]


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
    ``cpu_seconds`` is the sampling's CPU time (summed over the shards of a merged result).
    """

    first_block: int
    last_block: int
    block_counts: dict[DesignKey, IntArray]
    block_sums: dict[DesignKey, FloatArray]
    masks: dict[DesignKey, list[ByteArray]]
    cpu_seconds: float = 0.0
    #: stable positions in their block of the sparse blocks (any integer type), kept by
    #: :func:`sample_shard` for storage
    positions: dict[DesignKey, list[AnyArray | None]] = field(default_factory=dict, repr=False)

    @property
    def counts(self) -> dict[DesignKey, int]:
        return {key: int(c.sum()) for key, c in self.block_counts.items()}

    def stats_arrays(self) -> dict[str, AnyArray]:
        """The small part: block range, CPU seconds, per-block counts and gain sums."""
        out: dict[str, AnyArray] = {
            "blocks": np.array([self.first_block, self.last_block]),
            "seconds": np.array([self.cpu_seconds]),
        }
        for (pt, kf), counts in self.block_counts.items():
            out[f"count/{pt}/{kf}"] = np.asarray(counts, dtype=np.int64)
            out[f"sum/{pt}/{kf}"] = np.asarray(self.block_sums[pt, kf], dtype=float)
        return out

    def mask_arrays(self, samples: int) -> dict[str, AnyArray]:
        """The masks: dense blocks as packed bits, sparse ones as uint16 stable positions."""
        lengths = _block_lengths(samples, self.first_block, self.last_block)
        out: dict[str, AnyArray] = {}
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

    def to_arrays(self, samples: int) -> dict[str, AnyArray]:
        """Flat arrays for storage (``numpy.savez``); inverse of :meth:`from_arrays`."""
        return self.stats_arrays() | self.mask_arrays(samples)

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, AnyArray], samples: int) -> ShardResult:
        first, last = (int(v) for v in arrays["blocks"])
        lengths = _block_lengths(samples, first, last)
        counts: dict[DesignKey, IntArray] = {}
        sums: dict[DesignKey, FloatArray] = {}
        masks: dict[DesignKey, list[ByteArray]] = {}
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


def _decode_masks(
    counts: IntArray, lengths: Sequence[int], bits: AnyArray, pos: AnyArray
) -> list[ByteArray]:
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
            out.append(np.asarray(bits[b : b + nbytes], dtype=np.uint8))
            b += nbytes
    if b != len(bits) or q != len(pos):
        raise ValueError("stored masks do not match the stored counts")
    return out


class _Blocks(Protocol):
    @property
    def first_block(self) -> int: ...

    @property
    def last_block(self) -> int: ...


_B = TypeVar("_B", bound=_Blocks)


def in_block_order(config: DesignConfig, parts: Sequence[_B], what: str) -> list[_B]:
    """``parts`` (with ``first_block``/``last_block``) sorted; they must tile every block."""
    ordered = sorted(parts, key=lambda p: p.first_block)
    expected = 0
    for part in ordered:
        if part.first_block != expected:
            raise ValueError(f"{what} do not tile the blocks: gap or overlap at block {expected}")
        expected = part.last_block
    if expected != n_blocks(config.samples):
        raise ValueError(f"{what} cover {expected} of {n_blocks(config.samples)} blocks")
    return ordered


def merge_shards(config: DesignConfig, shards: Sequence[ShardResult]) -> ShardResult:
    """The shards of a whole design as one result (they must tile every block)."""
    ordered = in_block_order(config, shards, "shards")
    expected = ordered[-1].last_block
    keys = config.designs
    counts = {key: np.concatenate([s.block_counts[key] for s in ordered]) for key in keys}
    sums = {key: np.vstack([s.block_sums[key] for s in ordered]) for key in keys}
    masks = {key: [b for s in ordered for b in s.masks[key]] for key in keys}
    return ShardResult(0, expected, counts, sums, masks, sum(s.cpu_seconds for s in ordered))
