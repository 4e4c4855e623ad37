"""Robustness targets with the true delay, decided for many controllers at once
(docs/method.md §19): a peak sensitivity ``Ms <= max_ms`` and a phase margin ``Pm >= min_pm``.

``Ms`` is the peak of ``|1/(1 + L(jw))|`` with ``L = C G`` and the exact ``e^{-Ls}``. Beyond the
frequency where ``|L| <= 1 - 1/max_ms`` no peak can exceed the target
(``|S| <= 1/(1 - |L|)``), and a bound on ``|L|`` gives that frequency in closed form per sample.
Below it each sample gets a grid fine enough for the delay's rotation (16 points per period
``2 pi / L``) and a log grid for the slow dynamics; the four largest local maxima are then
refined on five nested local grids. Every decision depends on its own sample only, so any split
of the samples gives the same answers. ``Pm`` comes from the closed-form gain crossovers
(:func:`pidpole_core.analysis.delay.gain_crossovers`): the crossover with the smallest ``|Pm|``.
"""

from __future__ import annotations

import math

import numpy as np

from .._types import BoolArray, FloatArray
from ..analysis.delay import exact_stable_params, gain_crossovers, loop_phase
from ..plants.plant import SOPTD

__all__ = ["peak_sensitivity", "phase_margins", "within_targets"]

#: grid points per period 2 pi / L of the delay's rotation
_PER_PERIOD = 16
#: at most this many frequencies per sample (a bucket); more fall back to a denser log grid
_MAX_POINTS = 4096
_LOG_POINTS = 400
_REFINE = 17
#: points of the coarse screen (a lower bound on Ms that rejects most samples)
_COARSE = 96
#: nested refinements: each narrows the bracket to 2/16 of itself
_LEVELS = 5
#: local maxima refined per sample
_TOP = 6
#: samples evaluated together (bounded memory: samples x frequencies complex values)
_BATCH_ELEMENTS = 1_000_000


def _loop(plant: SOPTD, P: FloatArray, Q: FloatArray, D: FloatArray, w: FloatArray) -> np.ndarray:
    """``L(jw)`` for rows of gains ``(n, 1)`` and frequencies ``(n, m)``."""
    s = 1j * w
    out: np.ndarray = (D * s + P + Q / s) * plant.frequency_response(w)
    return out


def _stop_frequency(
    plant: SOPTD, P: FloatArray, Q: FloatArray, D: FloatArray, eps: float
) -> FloatArray:
    """Per sample a frequency beyond which ``|L(jw)| <= eps``: for ``w >= 2 wn``,
    ``|P(jw)| >= 3/4 w^2``, so ``|L| <= 4|K|/3 (|Kd|/w + |Kp|/w^2 + |Ki|/w^3)``; each term is made
    at most ``eps/3``."""
    c = 4.0 * abs(plant.K) / 3.0 * 3.0 / eps
    stop: FloatArray = np.maximum.reduce(
        [
            np.full(P.shape, 2.0 * plant.omega),
            c * np.abs(D),
            np.sqrt(c * np.abs(P)),
            np.cbrt(c * np.abs(Q)),
        ]
    )
    return stop


def peak_sensitivity(
    plant: SOPTD, Kp: FloatArray, Ki: FloatArray, Kd: FloatArray, eps: float = 0.2
) -> FloatArray:
    """``Ms`` with the true delay for each gain triple, up to the frequency where
    ``|L| <= eps`` (beyond it ``|S| <= 1/(1 - eps)``: what a target above that needs). The loops
    must be stable (see :func:`within_targets`)."""
    P, Q, D = (np.asarray(v, dtype=float).ravel() for v in (Kp, Ki, Kd))
    n = P.size
    out = np.ones(n)
    if n == 0:
        return out
    w_stop = _stop_frequency(plant, P, Q, D, eps)
    w_lo = 1e-3 * min(plant.omega, 1.0 / max(plant.L, 1e-12))
    step = 2.0 * math.pi / max(plant.L, 1e-12) / _PER_PERIOD
    need = np.ceil(w_stop / step).astype(np.int64)
    # buckets of one grid size (a power of two): each sample's grid depends on itself only
    size = np.minimum(2 ** np.ceil(np.log2(np.maximum(need, 16))), _MAX_POINTS).astype(np.int64)
    for m in np.unique(size):
        idx = np.flatnonzero(size == m)
        per = max(1, _BATCH_ELEMENTS // int(m + _LOG_POINTS))
        for lo in range(0, idx.size, per):
            sel = idx[lo : lo + per]
            out[sel] = _peaks(plant, P[sel], Q[sel], D[sel], w_lo, w_stop[sel], int(m))
    return out


def _peaks(
    plant: SOPTD,
    P: FloatArray,
    Q: FloatArray,
    D: FloatArray,
    w_lo: float,
    w_stop: FloatArray,
    m: int,
) -> FloatArray:
    frac = np.linspace(0.0, 1.0, m)[None, :]
    lin = w_lo + (w_stop[:, None] - w_lo) * frac
    # log-spaced from w_lo to each sample's stop frequency: the slow dynamics and the peaks
    # near a low-frequency crossover
    log = w_lo * (w_stop[:, None] / w_lo) ** np.linspace(0.0, 1.0, _LOG_POINTS)[None, :]
    w = np.sort(np.concatenate([lin, log], axis=1), axis=1)
    p, q, d = P[:, None], Q[:, None], D[:, None]
    mag = np.abs(1.0 / (1.0 + _loop(plant, p, q, d, w)))
    best = mag.max(axis=1)
    # the four largest local maxima, refined on nested local grids of 17 points
    inner = (mag[:, 1:-1] >= mag[:, :-2]) & (mag[:, 1:-1] >= mag[:, 2:])
    score = np.where(inner, mag[:, 1:-1], -np.inf)
    top = np.argsort(score, axis=1)[:, -_TOP:] + 1
    rows = np.arange(w.shape[0])[:, None]
    a, b = w[rows, top - 1], w[rows, top + 1]
    t = np.linspace(0.0, 1.0, _REFINE)
    for _ in range(_LEVELS):
        grid = a[..., None] + (b - a)[..., None] * t
        vals = np.abs(1.0 / (1.0 + _loop(plant, p[..., None], q[..., None], d[..., None], grid)))
        k = np.argmax(vals, axis=2)
        best = np.maximum(best, np.take_along_axis(vals, k[..., None], axis=2)[..., 0].max(axis=1))
        centre = np.take_along_axis(grid, k[..., None], axis=2)[..., 0]
        half = (b - a) / (_REFINE - 1)
        a, b = np.maximum(centre - half, w_lo), centre + half
    result: FloatArray = np.maximum(best, 1.0)  # |S| -> 1 as w -> inf
    return result


def _coarse_peaks(
    plant: SOPTD, P: FloatArray, Q: FloatArray, D: FloatArray, eps: float
) -> FloatArray:
    """The largest ``|S|`` on a coarse log grid per sample: a lower bound on ``Ms``."""
    out = np.zeros(P.size)
    w_stop = _stop_frequency(plant, P, Q, D, eps)
    w_lo = 1e-3 * min(plant.omega, 1.0 / max(plant.L, 1e-12))
    frac = np.linspace(0.0, 1.0, _COARSE)[None, :]
    per = max(1, _BATCH_ELEMENTS // _COARSE)
    for lo in range(0, P.size, per):
        sl = slice(lo, lo + per)
        w = w_lo * (w_stop[sl, None] / w_lo) ** frac
        p, q, d = P[sl, None], Q[sl, None], D[sl, None]
        out[sl] = np.abs(1.0 / (1.0 + _loop(plant, p, q, d, w))).max(axis=1)
    return out


def phase_margins(plant: SOPTD, Kp: FloatArray, Ki: FloatArray, Kd: FloatArray) -> FloatArray:
    """The phase margin (degrees, true delay) of the gain crossover with the smallest ``|Pm|``,
    per gain triple; ``inf`` without a crossover."""
    P, Q, D = (np.asarray(v, dtype=float).ravel() for v in (Kp, Ki, Kd))
    wc = gain_crossovers(plant, P, Q, D)  # (3, n), NaN where absent
    K, L, wn, z = plant.K, plant.L, plant.omega, plant.zeta
    with np.errstate(invalid="ignore"):
        phase = loop_phase(np.nan_to_num(wc, nan=1.0), K, L, wn, z, P, Q, D)
    margin = (np.degrees(phase) + 180.0 + 180.0) % 360.0 - 180.0
    margin = np.where(margin == -180.0, 180.0, margin)
    margin = np.where(np.isfinite(wc), margin, np.inf)
    pick = np.argmin(np.abs(margin), axis=0)
    result: FloatArray = np.take_along_axis(margin, pick[None, :], axis=0)[0]
    return result


def within_targets(
    plant: SOPTD,
    Kp: FloatArray,
    Ki: FloatArray,
    Kd: FloatArray,
    max_ms: float | None = None,
    min_pm: float | None = None,
) -> BoolArray:
    """Whether each loop is stable with the true delay and meets the targets given."""
    P, Q, D = (np.asarray(v, dtype=float).ravel() for v in (Kp, Ki, Kd))
    ok = exact_stable_params(plant.K, plant.L, plant.omega, plant.zeta, P, Q, D)
    if max_ms is not None and ok.any():
        idx = np.flatnonzero(ok)
        eps = min(0.5, 1.0 - 1.0 / max_ms) if max_ms > 1.0 else 0.5
        # any sampled |S| above the target proves Ms above it: a coarse grid rejects most
        # samples at a fraction of the fine search's cost
        idx = idx[_coarse_peaks(plant, P[idx], Q[idx], D[idx], eps) <= max_ms]
        ok[:] = False
        ok[idx] = peak_sensitivity(plant, P[idx], Q[idx], D[idx], eps) <= max_ms
    if min_pm is not None and ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = phase_margins(plant, P[idx], Q[idx], D[idx]) >= min_pm
    return ok
