"""Monte Carlo sampling of the design space (docs/method.md §8).

Samples of ``(m, zeta_cl, omega_cl)`` are drawn in fixed blocks of :data:`BLOCK_SIZE`, block
``b`` from its own generator ``SeedSequence(seed, spawn_key=(b,))``. A sample's value depends
only on ``(seed, its global index)``, so any split of the work into whole blocks reproduces
the same samples, in the same order.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import OptionError

__all__ = [
    "BLOCK_SIZE",
    "PRESETS",
    "DesignSpace",
    "block_range",
    "block_samples",
    "block_streams",
    "block_uniforms",
    "n_blocks",
    "split_blocks",
]

#: Samples per seeded block. Part of the reproducibility contract: changing it changes results.
#: A sample's position in its block fits in 16 bits (how sparse blocks are kept and stored).
BLOCK_SIZE = 65536


def _check_range(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise OptionError(name, f"must be a pair [lo, hi] of numbers, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise OptionError(name, f"bounds must be finite, got [{lo}, {hi}]")
    if lo < 0:
        raise OptionError(name, f"lower bound must be >= 0, got {lo}")
    if hi < lo:
        raise OptionError(name, f"range is inverted: [{lo}, {hi}]")
    return lo, hi


@dataclass(frozen=True)
class DesignSpace:
    """Box of design specifications ``m x zeta_cl x omega_cl`` (each ``[lo, hi]``, ``lo >= 0``).

    Examples
    --------
    >>> DesignSpace.preset("published").m
    (0.0, 10.0)
    """

    m: tuple[float, float] = (1.0, 10.0)
    zeta_cl: tuple[float, float] = (1.0, 5.0)
    omega_cl: tuple[float, float] = (1.0, 10.0)

    def __post_init__(self) -> None:
        for name in ("m", "zeta_cl", "omega_cl"):
            object.__setattr__(self, name, _check_range(name, getattr(self, name)))

    @classmethod
    def preset(cls, name: str) -> DesignSpace:
        try:
            return PRESETS[name]
        except KeyError:
            raise OptionError(
                "preset", f"must be one of {', '.join(PRESETS)}; got {name!r}"
            ) from None

    @property
    def lows(self) -> np.ndarray:
        return np.array([self.m[0], self.zeta_cl[0], self.omega_cl[0]])

    @property
    def widths(self) -> np.ndarray:
        highs = np.array([self.m[1], self.zeta_cl[1], self.omega_cl[1]])
        out: np.ndarray = highs - self.lows
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"m": list(self.m), "zeta_cl": list(self.zeta_cl), "omega_cl": list(self.omega_cl)}


#: "stated" is the box the paper states; "published" the one its stable counts follow (§8).
PRESETS = {
    "stated": DesignSpace((1.0, 10.0), (1.0, 5.0), (1.0, 10.0)),
    "published": DesignSpace((0.0, 10.0), (0.0, 5.0), (0.0, 10.0)),
}


def n_blocks(samples: int) -> int:
    """Number of seeded blocks covering ``samples`` samples."""
    return -(-int(samples) // BLOCK_SIZE)


def block_range(samples: int, block: int) -> tuple[int, int]:
    """Global sample indices ``[start, stop)`` of ``block``."""
    start = block * BLOCK_SIZE
    return start, min(start + BLOCK_SIZE, int(samples))


def block_samples(space: DesignSpace, seed: int, block: int, samples: int) -> np.ndarray:
    """The samples of one block: array ``(3, n)`` of rows ``m, zeta_cl, omega_cl``.

    Examples
    --------
    >>> a = block_samples(PRESETS["stated"], seed=1, block=0, samples=10)
    >>> a.shape, bool((a[0] >= 1).all() and (a[0] <= 10).all())
    ((3, 10), True)
    """
    start, stop = block_range(samples, block)
    if stop <= start:
        return np.empty((3, 0))
    return _drawn(space, int(seed), int(block), stop - start)


@functools.lru_cache(maxsize=4)
def _drawn(space: DesignSpace, seed: int, block: int, n: int) -> np.ndarray:
    # the last few blocks, read-only: a design in one process draws each block twice (to
    # sample it, then to regenerate the selected designs' points), ~1 ms each at 65536
    u = block_uniforms(seed, block, np.empty((n, 3)))
    rows = np.empty((3, n))  # C order, as the compiled kernel reads it
    for k, (low, width) in enumerate(zip(space.lows, space.widths, strict=True)):
        # low + width u, row by row: a broadcast over the short axis is 15x slower
        np.multiply(u[:, k], width, out=rows[k])
        rows[k] += low
    rows.flags.writeable = False
    return rows


def block_uniforms(seed: int, block: int, out: np.ndarray) -> np.ndarray:
    """Fill ``out`` (n, 3), C order, with the uniform draws of block ``block``'s first ``n``
    samples: row ``j`` takes draws ``3j .. 3j+2`` whatever the block's length. A sample of the
    box is ``lows + widths * out[j]`` (:func:`block_samples`).

    Examples
    --------
    >>> u = block_uniforms(1, 0, np.empty((10, 3)))
    >>> a = block_samples(DesignSpace(), seed=1, block=0, samples=10)
    >>> bool(np.array_equal(a[0], 1.0 + 9.0 * u[:, 0]))
    True
    """
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(block),)))
    rng.random(out=out)
    return out


#: numpy's PCG64: state <- MULTIPLIER state + increment (mod 2^128), then a draw of the new
#: state (XSL-RR output, the top 53 bits over 2^53); numpy/random/src/pcg64/pcg64.h
_PCG64_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
_MASK64, _MASK128 = (1 << 64) - 1, (1 << 128) - 1
_STEPS3_MULTIPLIER = _PCG64_MULTIPLIER**3 & _MASK128
_STEPS3_SUM = (_PCG64_MULTIPLIER**2 + _PCG64_MULTIPLIER + 1) & _MASK128


def block_streams(seed: int, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Block ``block``'s PCG64 generator (:func:`block_uniforms`) as three interleaved streams,
    one per coordinate: ``(states, jump)``, ``states[k]`` the (high, low) 64-bit halves of the
    generator's state that gives draw ``k`` (sample 0's coordinate ``k``), ``jump`` the
    (high, low) halves of the multiplier and increment of three steps at once. Stream ``k``
    stepped by ``jump`` gives draws ``k, k + 3, k + 6, ...``: the same numbers as the
    generator, with three independent recurrences a processor can overlap (the compiled
    stage's draws).

    Examples
    --------
    >>> states, jump = block_streams(1, 0)
    >>> s = (int(states[0, 0]) << 64) | int(states[0, 1])
    >>> (_xsl_rr(s) >> 11) / 2**53 == float(block_uniforms(1, 0, np.empty((1, 3)))[0, 0])
    True
    """
    bits = np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(block),)))
    state = bits.state["state"]
    s, inc = int(state["state"]), int(state["inc"])
    rows = []
    for _ in range(3):
        s = (_PCG64_MULTIPLIER * s + inc) & _MASK128
        rows.append((s >> 64, s & _MASK64))
    add = (_STEPS3_SUM * inc) & _MASK128  # x -> a x + c three times: a^3 x + (a^2 + a + 1) c
    jump = (_STEPS3_MULTIPLIER >> 64, _STEPS3_MULTIPLIER & _MASK64, add >> 64, add & _MASK64)
    return np.array(rows, dtype=np.uint64), np.array(jump, dtype=np.uint64)


def _xsl_rr(state: int) -> int:
    """PCG64's output of a 128-bit state: high ^ low rotated right by the top 6 bits."""
    v, r = ((state >> 64) ^ state) & _MASK64, state >> 122
    return ((v >> r) | (v << (64 - r))) & _MASK64


def split_blocks(samples: int, shards: int) -> list[tuple[int, int]]:
    """Split the blocks of a design into at most ``shards`` contiguous ``[first, last)`` ranges.

    Examples
    --------
    >>> split_blocks(5 * BLOCK_SIZE, 2)
    [(0, 2), (2, 5)]
    """
    if int(shards) < 1:
        raise OptionError("shards", f"must be >= 1, got {shards}")
    total = n_blocks(samples)
    shards = min(int(shards), max(total, 1))
    edges = [i * total // shards for i in range(shards + 1)]
    return [(edges[i], edges[i + 1]) for i in range(shards) if edges[i + 1] > edges[i]] or [(0, 0)]
