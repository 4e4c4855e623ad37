"""The compiled sampling kernel (numba): per sample, the desired polynomial, ``Ki``, ``Kd``, the
Kp candidates and the Routh test in one pass, with no temporaries.

Every floating-point operation is the numpy path's own, in the same order (no fastmath, no
reassociation): ``(m wc)^2`` is a product like numpy's square, the coefficient products start
from ``0.0 +`` as :func:`pidpole_core.tuning.matching._polymul` does, the least-squares numerator
adds its
terms from ``0.0`` in the same order, and the Routh recurrence is
:func:`pidpole_core.analysis.stability._routh_columns` element by element. So the gains are the
same bits and the stable masks the same booleans; ``tests/core/tuning/test_compiled.py`` checks
it against the numpy path over random plants, boxes, seeds and orders. The sums of the stable
gains are numpy's pairwise summation, replayed in compiled code (:class:`BlockStage`).

Compiled on first use and cached on disk (``cache=True``): the first process after an
installation pays the compilation (a few seconds), later ones load it. The kernel releases the
GIL, so blocks can run in threads (:func:`pidpole_core.tuning.pipeline.sample_shard`'s ``threads``).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..._types import FloatArray
from ..matching import POLE_TYPES as _POLE_TYPES
from ..sampling import block_streams
from .codegen import kernel_source

__all__ = [
    "BlockStage",
    "available",
    "block_gains",
    "block_stability",
    "cache_dir",
    "on_compile",
    "warm_up",
]


@functools.cache
def available() -> bool:
    """Whether numba imports here (the numpy path is used otherwise)."""
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - numba is a dependency; kept for odd installs
        return False
    return True


def cache_dir() -> Path:
    """Where the generated kernels and numba's compiled code are kept: ``PIDPOLE_KERNEL_CACHE``,
    else ``$XDG_CACHE_HOME/pidpole/kernels`` (``~/.cache/pidpole/kernels``)."""
    configured = os.environ.get("PIDPOLE_KERNEL_CACHE")
    if configured:
        return Path(configured)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pidpole" / "kernels"


_LOADED: set[tuple[int, int]] = set()
#: told ``(order, check_order)`` before kernels that are not on disk yet are compiled (the
#: command line says so on stderr: the first run after an installation pays a few seconds)
_ON_COMPILE: list[Any] = []


def on_compile(notice: Any) -> None:
    """Call ``notice(order, check_order)`` before kernels are compiled (not read from disk)."""
    _ON_COMPILE.append(notice)


def _on_disk(folder: Path, name: str) -> bool:
    """Whether numba's cache holds compiled code of the module ``name`` (its index files)."""
    cache = folder / "__pycache__"
    return cache.is_dir() and any(cache.glob(f"{name}*.nbi"))


def loaded(order: int, check_order: int) -> bool:
    """Whether this process has the kernels of these orders loaded."""
    return (order, check_order) in _LOADED


@functools.cache
def _module(order: int, check_order: int) -> Any:
    """The kernels of one design order and stability order: generated, written once (the file
    name carries a hash of the text, so a changed generator never reads a stale one), imported
    from there so that numba caches their compiled code beside them."""
    source = kernel_source(order, check_order)
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    name = f"pidpole_kernel_r{order}_c{check_order}_{digest}"
    for folder in (cache_dir(), Path(tempfile.gettempdir()) / "pidpole-kernels"):
        path = folder / f"{name}.py"
        try:
            if not path.exists():
                folder.mkdir(parents=True, exist_ok=True)
                tmp = folder / f".{name}.{os.getpid()}.tmp"
                tmp.write_text(source)
                os.replace(tmp, path)  # atomic: concurrent writers write the same text
            break
        except OSError:  # not writable: the next folder
            continue
    else:  # pragma: no cover - no writable folder at all
        raise OSError("no writable folder for the compiled kernels (set PIDPOLE_KERNEL_CACHE)")
    if not _on_disk(path.parent, name):
        for notice in _ON_COMPILE:
            notice(order, check_order)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache finds the module again by its name
    spec.loader.exec_module(module)
    _LOADED.add((order, check_order))
    return module


def _codes(kp_from: tuple[str, ...]) -> np.ndarray:
    return np.array([0 if k == "lsq" else int(k[1:]) for k in kp_from], dtype=np.int64)


def _stack(loop: Any) -> FloatArray:
    return np.ascontiguousarray(np.vstack([loop.A, loop.Bp, loop.Bi, loop.Bd]), dtype=float)


def _scratch(loop: Any, n: int) -> FloatArray:
    """Rows 1 .. r+1: the residuals of s^1 .. s^(r+1); row 0: the least-squares numerator."""
    return np.empty((loop.degree - 1, n))


def _lsq_scale(loop: Any) -> float:
    n = loop.degree
    return float(np.sum(loop.Bp[1 : n - 1] ** 2))  # as gains._solve_columns divides


def block_gains(
    loop: Any, order: int, pole_type: str, specs: FloatArray, kp_from: tuple[str, ...]
) -> tuple[dict[str, FloatArray], FloatArray, FloatArray]:
    """``({kp: Kp}, Ki, Kd)`` of the samples ``specs`` (3, n) for one pole type at design order
    ``order``, as ``gains._solve_columns`` gives them."""
    n = specs.shape[1]
    Kp, Ki, Kd = np.empty((len(kp_from), n)), np.empty(n), np.empty(n)
    fn = getattr(_module(order, order), f"gains_{pole_type}")
    stacked = _stack(loop)
    fn(np.ascontiguousarray(specs), 0, n, stacked, stacked, float(loop.leading),
       _codes(kp_from), _lsq_scale(loop), np.empty((0, 0), dtype=bool), Kp, Ki, Kd,
       _scratch(loop, n))  # fmt: skip
    return {k: Kp[c] for c, k in enumerate(kp_from)}, Ki, Kd


def block_stability(
    loop: Any,
    check: Any,
    order: int,
    check_order: int,
    pole_type: str,
    specs: FloatArray,
    kp_from: tuple[str, ...],
) -> tuple[dict[str, np.ndarray], dict[str, FloatArray], FloatArray, FloatArray]:
    """``({kp: stable}, {kp: Kp}, Ki, Kd)``: gains as :func:`block_gains`, and the Routh
    stability of ``check`` (the monic loop polynomial of order ``check_order``)."""
    n = specs.shape[1]
    stable = np.empty((len(kp_from), n), dtype=bool)
    Kp, Ki, Kd = np.empty((len(kp_from), n)), np.empty(n), np.empty(n)
    fn = getattr(_module(order, check_order), f"stability_{pole_type}")
    fn(np.ascontiguousarray(specs), 0, n, _stack(loop), _stack(check), float(loop.leading),
       _codes(kp_from), _lsq_scale(loop), stable, Kp, Ki, Kd, _scratch(loop, n))  # fmt: skip
    return (
        {k: stable[c] for c, k in enumerate(kp_from)},
        {k: Kp[c] for c, k in enumerate(kp_from)},
        Ki,
        Kd,
    )


class BlockStage:
    """The compiled stage of one shard, per block: the block's PCG64 draws stepped in compiled
    code and scaled to the box (:meth:`draw`), then per pole type the generated
    ``stage_<pole type>`` (:meth:`run`): the stability kernel on sub-blocks of
    :data:`SUB_BLOCK` samples, each reduced while its results are in cache (stable counts,
    positions, packed masks, numpy's pairwise sums of the stable gains per chunk; see
    :mod:`~pidpole_core.tuning.pipeline.codegen`) into the caller's arrays. The arrays it
    works in are buffers each thread keeps from one block to the next (fresh pages cost as
    much as the arithmetic); Python touches the small results only.

    ``loop`` and ``check`` are monic; ``lows`` and ``widths`` the box; ``kp_from`` the Kp
    candidates; ``chunk`` the samples whose stable gains are summed together (the numpy
    path's chunk, a multiple of :data:`SUB_BLOCK`).
    """

    def __init__(
        self,
        loop: Any,
        check: Any,
        order: int,
        check_order: int,
        lows: FloatArray,
        widths: FloatArray,
        kp_from: tuple[str, ...],
        chunk: int,
    ) -> None:
        self._module = _module(order, check_order)
        self._stages = {pt: getattr(self._module, f"stage_{pt}") for pt in _POLE_TYPES}
        self._loop, self._check = _stack(loop), _stack(check)
        self._lead, self._lsq = float(loop.leading), _lsq_scale(loop)
        self._lows = np.ascontiguousarray(lows, dtype=float)
        self._widths = np.ascontiguousarray(widths, dtype=float)
        self._codes = _codes(kp_from)
        self._rows = loop.degree - 1
        self._chunk = int(chunk)
        self._sub = min(SUB_BLOCK, self._chunk)
        if self._chunk % self._sub or self._sub % 8:
            raise ValueError(f"chunk must be a multiple of {SUB_BLOCK} or of 8 below, got {chunk}")
        # each thread's working arrays, freed with the stage (a pool's idle threads keep none)
        self._local = threading.local()

    def _buffers(self, n: int) -> _Buffers:
        held: _Buffers | None = getattr(self._local, "buffers", None)
        if held is None or held.specs.shape[1] < n:  # the first block is the largest
            c, sub = self._codes.size, self._sub
            stable = np.empty((c, sub), dtype=bool)
            held = _Buffers(
                specs=np.empty((3, n)),
                stable=stable,
                words=stable.view(np.uint64),
                Kp=np.empty((c, sub)),
                Ki=np.empty(sub),
                Kd=np.empty(sub),
                residuals=np.empty((self._rows, sub)),
                positions=np.empty((c, n), dtype=np.uint16),  # a block's: < 2^16
                gather=np.empty((c, 3, self._chunk)),
            )
            self._local.buffers = held
        return held

    def draw(self, streams: tuple[np.ndarray, np.ndarray], n: int) -> FloatArray:
        """The first ``n`` samples (3, n) of the block whose generator is ``streams``
        (:func:`~pidpole_core.tuning.sampling.block_streams`) in this thread's buffer, as
        :func:`~pidpole_core.tuning.sampling.block_samples` draws them."""
        if n < 0:
            raise ValueError(f"a block has n >= 0 samples, got {n}")
        held = self._buffers(n)
        # a C-contiguous view of the buffer (a [:, :n] slice is not: a second compilation)
        specs = held.specs.reshape(-1)[: 3 * n].reshape(3, n)
        self._module.draw_block(streams[0], streams[1], self._lows, self._widths, specs)
        return specs

    def run(
        self,
        pole_type: str,
        specs: FloatArray,
        counts: np.ndarray,
        sums: FloatArray,
        packed: np.ndarray,
    ) -> np.ndarray:
        """The samples ``specs`` (:meth:`draw`) through one pole type's stage, into the
        caller's C-contiguous arrays, per Kp candidate ``c``: ``counts[c]`` stable samples,
        ``sums[c]`` (``Kp, Ki, Kd``) of their gains, ``packed[c]`` numpy.packbits of the stable
        mask in its first ``ceil(n / 8)`` bytes. Returns the positions: the first ``counts[c]``
        of row ``c`` are the stable samples' (a view of this thread's buffer, valid until the
        thread runs a stage again)."""
        n, c = specs.shape[1], self._codes.size
        # the compiled code writes them unchecked, and another layout compiles it again
        if not (
            counts.shape == (c,) and counts.dtype == np.int64 and sums.shape == (c, 3)
            and sums.dtype == np.float64 and packed.ndim == 2 and packed.shape[0] == c
            and packed.shape[1] >= (n + 7) // 8 and packed.dtype == np.uint8
            and counts.flags.c_contiguous and sums.flags.c_contiguous
            and packed.flags.c_contiguous
        ):  # fmt: skip
            raise ValueError(f"outputs for {c} Kp candidates and {n} samples expected")
        b = self._buffers(n)
        self._stages[pole_type](
            specs, self._loop, self._check, self._lead, self._codes, self._lsq, b.stable, b.words,
            b.Kp, b.Ki, b.Kd, b.residuals, self._chunk, counts, sums, b.positions, b.gather,
            packed,
        )  # fmt: skip
        return b.positions


#: samples the stage's stability kernel runs at once: its outputs (``Kp`` of every
#: candidate, the residuals, the flags; ~150 kB) stay in cache for the reduction after it
SUB_BLOCK = 4096


@dataclass(frozen=True)
class _Buffers:
    """A thread's working arrays for blocks of up to ``specs.shape[1]`` samples."""

    specs: FloatArray
    stable: np.ndarray
    words: np.ndarray
    Kp: FloatArray
    Ki: FloatArray
    Kd: FloatArray
    residuals: FloatArray
    positions: np.ndarray
    gather: FloatArray


def warm_up(order: int = 3) -> None:
    """Load (or compile) the kernels of design and stability order ``order``, the modality
    check's k-means, the identification's and the exact-delay responses' now, so that the
    first shard, reduction, fit or response of a process does not pay it."""
    from ...analysis.compiled import warm_up as warm_responses
    from ...analysis.loop import loop_polynomial
    from ...plants.compiled import warm_up as warm_identification
    from ...plants.plant import SOPTD
    from ..clustering import warm_up as warm_kmeans
    from ..matching import POLE_TYPES

    if not available():
        return
    warm_kmeans()
    warm_identification()
    warm_responses()
    loop = loop_polynomial(SOPTD(1.0, 1.0, 1.0, 1.0), order)
    lead = float(loop.leading)
    monic = type(loop)(loop.order, loop.A / lead, loop.Bp / lead, loop.Bi / lead, loop.Bd / lead)
    specs = np.ones((3, 1))
    stage = BlockStage(monic, monic, order, order, np.zeros(3), np.ones(3), ("s1",), 8)
    counts, sums, packed = np.empty(1, np.int64), np.empty((1, 3)), np.empty((1, 1), np.uint8)
    for pt in POLE_TYPES:
        block_stability(monic, monic, order, order, pt, specs, ("s1",))
        block_gains(monic, order, pt, specs, ("s1",))
        stage.run(pt, stage.draw(block_streams(0, 0), 1), counts, sums, packed)
